"""
Property-based robustness of the planner over random robot, human and goal states.

Whatever the scene (agents on top of each other or far apart, speeds at and beyond the
limits, headings many turns outside [-pi, pi], goals behind the robot or on top of it, up to
six humans, peripheral agents, walls on either side, map coordinates far from the origin),
the planner never raises and every command it returns is finite and within the limits. The
planner node publishes only commands within the limits, too, whatever its policy answers.

Hypothesis runs derandomized (the same examples on every run, so CI is reproducible). The
default suite runs a few hundred examples; ``LEGIBLE_NAV_STRESS=1`` runs >= 10,000 (the
examples per property below are scaled so their sum passes 10,000).
"""

import math
import os

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
from legible_nav.core import dynamics
from legible_nav.core.conditioning import InvalidObservation
from legible_nav.core.conditioning import MAX_AGENT_RANGE, MAX_GOAL_RANGE, MAX_SPEED
from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.params import Limits, method_preset, with_overrides
from legible_nav.core.planner import Planner
import numpy as np
import pytest


STRESS = os.environ.get('LEGIBLE_NAV_STRESS', '') not in ('', '0')
LIM = Limits()
N = 25
MODES = ('planning', 'fallback_shifted', 'fallback_brake')


def examples(default: int, stress: int) -> settings:
    """Derandomized settings: ``default`` examples, ``stress`` under LEGIBLE_NAV_STRESS."""
    return settings(max_examples=stress if STRESS else default, derandomize=True,
                    deadline=None, database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


finite = {'allow_nan': False, 'allow_infinity': False}
# Speeds at, inside and beyond the limits [0, 1.5] (a noisy odometry reports any of these).
speeds = st.one_of(st.sampled_from([0.0, LIM.v_max, -0.01, LIM.v_max + 0.01]),
                   st.floats(-3.0, 4.0, **finite))
# Headings far outside [-pi, pi]: odometry integrates yaw without wrapping.
headings = st.one_of(st.floats(-math.pi, math.pi, **finite),
                     st.floats(-1e4, 1e4, **finite),
                     st.sampled_from([2 * math.pi * 1e5, -math.pi, math.pi]))
near = st.floats(-12.0, 12.0, **finite)
# Where another agent is, relative to the robot: on top of it, overlapping, near, far.
offsets = st.one_of(
    st.just((0.0, 0.0)),
    st.tuples(st.floats(-1.0, 1.0, **finite), st.floats(-1.0, 1.0, **finite)),
    st.tuples(near, near),
    st.tuples(st.floats(-0.7, 0.7, **finite), st.floats(-0.7, 0.7, **finite)).map(
        lambda p: (p[0] * MAX_AGENT_RANGE, p[1] * MAX_AGENT_RANGE)))
# The map frame's origin: the robot may be anywhere (UTM-sized coordinates included).
origins = st.sampled_from([(0.0, 0.0), (-37.5, 12.25), (1.0e3, -2.0e3), (4.5e5, 5.2e6)])


@st.composite
def robot_goals(draw, x0):
    """Ahead, behind, on top of the robot (exactly or nearly), far, with or without heading."""
    kind = draw(st.sampled_from(['on_top', 'nearly_on_top', 'behind', 'anywhere', 'far']))
    th = x0[2]
    if kind == 'on_top':
        xy = x0[:2].copy()
    elif kind == 'nearly_on_top':
        xy = x0[:2] + np.array(draw(st.tuples(st.floats(-1e-3, 1e-3, **finite),
                                              st.floats(-1e-3, 1e-3, **finite))))
    elif kind == 'behind':
        dist = draw(st.floats(0.5, 15.0, **finite))
        xy = x0[:2] - dist * np.array([math.cos(th), math.sin(th)])
    elif kind == 'far':
        xy = x0[:2] + 0.7 * MAX_GOAL_RANGE * np.array([math.cos(th + 1.0), math.sin(th + 1.0)])
    else:
        xy = x0[:2] + np.array(draw(st.tuples(near, near)))
    if draw(st.booleans()):
        return np.append(xy, draw(headings))
    return xy


@st.composite
def walls_near(draw, centre):
    """0-3 straight walls within a few metres; the robot may be on either side."""
    walls = []
    for _ in range(draw(st.integers(0, 3))):
        p1 = centre + np.array(draw(st.tuples(st.floats(-6.0, 6.0, **finite),
                                              st.floats(-6.0, 6.0, **finite))))
        angle = draw(st.floats(-math.pi, math.pi, **finite))
        length = draw(st.floats(1.0, 20.0, **finite))
        d = np.array([math.cos(angle), math.sin(angle)])
        p2 = p1 + length * d
        side = draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(0.5, 5.0, **finite))
        free = p1 + side * np.array([-d[1], d[0]])
        walls.append(Wall(tuple(p1), tuple(p2), tuple(free)))
    return tuple(walls)


@st.composite
def scenes(draw, max_humans: int = 6):
    """Draw an observation anywhere in the planner's accepted input range (<= 6 humans)."""
    origin = np.array(draw(origins))
    x0 = np.array([*(origin + np.array(draw(st.tuples(near, near)))), draw(headings),
                   draw(speeds)])
    # Mostly few humans (each one costs solves), sometimes a crowd of up to max_humans.
    n_h = draw(st.sampled_from([0, 1, 1, 2, 2, 2, 3, 3, 4, max_humans]))
    humans = np.array([[*(x0[:2] + np.array(draw(offsets))), draw(headings), draw(speeds)]
                       for _ in range(n_h)]).reshape(-1, 4)
    goals = None
    if n_h and draw(st.booleans()):
        goals = np.array([h[:2] + np.array(draw(st.tuples(near, near))) for h in humans])
        if draw(st.booleans()):
            goals = np.hstack([goals, np.array([[draw(headings)] for _ in range(n_h)])])
    n_p = draw(st.integers(0, 3))
    peripheral = np.array([[*(x0[:2] + np.array(draw(offsets))), draw(headings),
                            draw(speeds)] for _ in range(n_p)]).reshape(-1, 4)
    return Observation(robot_state=x0, robot_goal=draw(robot_goals(x0)), human_states=humans,
                       human_goals=goals, peripheral_states=peripheral,
                       walls=draw(walls_near(x0[:2])))


planners = st.tuples(st.sampled_from(['ours', 'oc', 'vibr']), st.booleans(),
                     st.sampled_from([0.0, 0.0, 30.0]))


def make_planner(method: str, safety: bool, deadline_ms: float) -> Planner:
    return Planner(with_overrides(method_preset(method), {'safety.enabled': safety,
                                                          'max_planning_ms': deadline_ms}))


def assert_sound(result, obs: Observation) -> None:
    """Finite, within the limits, consistent shapes, and a diagnosis when it fell back."""
    omega, accel = result.control
    assert math.isfinite(omega) and math.isfinite(accel)
    assert abs(omega) <= LIM.omega_max and abs(accel) <= LIM.accel_max
    v, w = result.unicycle_command()
    assert math.isfinite(v) and w == omega
    assert result.robot_states.shape == (N + 1, 4)
    assert result.robot_controls.shape == (N, 2)
    assert np.all(np.isfinite(result.robot_states))
    assert np.all(np.abs(result.robot_controls) <= [LIM.omega_max, LIM.accel_max])
    assert np.array_equal(result.robot_states[0], obs.robot_state)
    assert len(result.human_states) == len(obs.human_states)
    for human in result.human_states:
        assert human.shape == (N + 1, 4) and np.all(np.isfinite(human))
    diag = result.diagnostics
    assert diag.mode in MODES
    if diag.mode != 'planning':
        assert 'QP failed' in diag.message


@examples(default=150, stress=8000)
@given(obs=scenes(), planner=planners)
def test_any_scene_gives_a_finite_command_within_the_limits(obs, planner):
    result = make_planner(*planner).plan(obs)
    assert_sound(result, obs)


@examples(default=30, stress=1500)
@given(obs=scenes(max_humans=3), planner=planners, steps=st.integers(2, 4))
def test_consecutive_steps_with_warm_starts_stay_within_the_limits(obs, planner, steps):
    """The same planner over a few steps: warm starts and the previous plan carry over."""
    pl = make_planner(*planner)
    for _ in range(steps):
        result = pl.plan(obs)
        assert_sound(result, obs)
        x = np.array(dynamics.step_scalar(obs.robot_state, result.control, 0.1))
        humans = np.array([dynamics.step_scalar(h, (0.0, 0.0), 0.1)
                           for h in obs.human_states]).reshape(-1, 4)
        obs = Observation(robot_state=x, robot_goal=obs.robot_goal, human_states=humans,
                          human_goals=obs.human_goals,
                          peripheral_states=obs.peripheral_states, walls=obs.walls)


@examples(default=40, stress=600)
@given(obs=scenes(max_humans=2), factor=st.floats(1.01, 1e6, **finite))
def test_an_agent_beyond_the_accepted_range_is_left_out_not_refused(obs, factor):
    """A person hundreds of metres away cannot interact: planned without, and said so."""
    x0 = obs.robot_state
    far = [x0[0], x0[1] - MAX_AGENT_RANGE * factor, 0.0, 1.0]
    humans = np.vstack([obs.human_states, [far]])
    result = Planner().plan(Observation(robot_state=x0, robot_goal=obs.robot_goal,
                                        human_states=humans))
    assert f'human_{len(humans) - 1}' in result.diagnostics.left_out
    assert len(result.human_states) == len(humans)
    assert np.all(np.isfinite(result.control))


@examples(default=40, stress=600)
@given(obs=scenes(max_humans=2), field=st.sampled_from(['robot_goal', 'speed']),
       factor=st.floats(1.01, 1e6, **finite))
def test_absurd_but_finite_input_is_refused_with_its_name(obs, field, factor):
    """Beyond the accepted range: a clear InvalidObservation naming the input, no solve."""
    x0 = obs.robot_state
    if field == 'robot_goal':
        goal = x0[:2] + np.array([MAX_GOAL_RANGE * factor, 0.0])
        obs = Observation(robot_state=x0, robot_goal=goal, human_states=obs.human_states)
        name = 'robot_goal'
    else:
        fast = x0.copy()
        fast[3] = -MAX_SPEED * factor if factor > 10 else MAX_SPEED * factor
        obs = Observation(robot_state=fast, robot_goal=obs.robot_goal,
                          human_states=obs.human_states)
        name = 'robot_state'
    with pytest.raises(InvalidObservation, match=name):
        Planner().plan(obs)


@pytest.mark.parametrize('shift,turns', [(1.0e3, 0), (5.2e6, 0), (0.0, 1000), (4.5e5, -3)])
def test_plan_is_the_same_in_any_map_frame_and_after_whole_turns(shift, turns):
    """
    Translation and whole turns leave the problem, so the command, unchanged.

    OSQP's tolerances are absolute, hence the robot-centred planning frame.
    """
    def plan(c, k):
        th = 2 * math.pi * k
        obs = Observation(robot_state=[c, c, th, 0.5], robot_goal=[c + 5, c],
                          human_states=[[c + 3, c + 0.2, math.pi + th, 0.5]],
                          human_goals=[[c - 3, c]])
        return Planner(method_preset('ours')).plan(obs)
    base = plan(0.0, 0)
    moved = plan(shift, turns)
    assert np.allclose(moved.control, base.control, atol=1e-3)
    assert np.allclose(moved.robot_states[:, :2] - shift, base.robot_states[:, :2], atol=1e-3)
    assert np.allclose(moved.robot_states[:, 2] - 2 * math.pi * turns, base.robot_states[:, 2],
                       atol=1e-3)


# ------------------------------------------------------------------ the planner node

# Ages (s) of a track under the node's default ageing (human_timeout 1, human_drop_timeout 3,
# hold_time 10): modelled, constant velocity, held, forgotten with a careful period, gone.
TRACK_AGES = (0.0, 2.0, 8.0, 18.0, 1e5)
NODE_AGENTS = ('human', 'other', 'cart')         # two humans and a peripheral agent
node_speeds = st.floats(-60.0, 60.0, **finite)
# Beyond MAX_AGENT_RANGE too: the planner leaves those out, the node reports them.
node_offsets = st.one_of(offsets, st.tuples(st.floats(-1e3, 1e3, **finite),
                                            st.floats(-1e3, 1e3, **finite)))
# What a policy may answer: anything, NaN and inf included.
any_command = st.tuples(st.floats(allow_nan=True, allow_infinity=True),
                        st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def node_inputs(draw):
    """Odometry, a goal, each agent's state and track age, and a policy's answer or None."""
    robot = [draw(st.floats(-1e4, 1e4, **finite)), draw(st.floats(-1e4, 1e4, **finite)),
             draw(headings), draw(node_speeds)]
    goal_offset = draw(st.one_of(st.tuples(near, near),
                                 st.tuples(st.floats(-2e3, 2e3, **finite),
                                           st.floats(-2e3, 2e3, **finite))))
    goal = [robot[0] + goal_offset[0], robot[1] + goal_offset[1]]
    agents = {}
    for name in NODE_AGENTS:
        dx, dy = draw(node_offsets)
        agents[name] = ([robot[0] + dx, robot[1] + dy, draw(headings), draw(node_speeds)],
                        draw(st.sampled_from(TRACK_AGES)))
    return robot, goal, agents, draw(st.one_of(st.none(), any_command))


@pytest.fixture(params=['ours', 'sfm'])
def node_and_policy(request, ros_env):
    """Give a planner node of the method (in process, not spun) and its own policy."""
    from ros_harness import in_process_planner
    with in_process_planner(ros_env, '-p', f'method:={request.param}',
                            '-p', 'humans:=[human, other]', '-p', 'peripheral:=[cart]') as node:
        yield node, node.policy


@pytest.mark.ros
@settings(max_examples=600 if STRESS else 60, derandomize=True, deadline=None, database=None,
          print_blob=True, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                  HealthCheck.too_slow,
                                                  HealthCheck.data_too_large])
@given(inputs=node_inputs())
def test_every_command_the_planner_node_publishes_is_within_the_limits(
        node_and_policy, inputs):
    """Whatever the robot's state, the people's and the policy's answer (NaN included)."""
    from test_planner_node import command_of, feed, FixedAnswer
    node, own_policy = node_and_policy
    robot, goal, agents, answer = inputs
    node.policy = own_policy if answer is None else FixedAnswer(*answer)
    stamp = feed(node, robot, goal, agents)
    v, omega = command_of(node.plan_and_publish(stamp))
    lim = node.core_params.limits
    assert math.isfinite(v) and math.isfinite(omega)
    assert lim.v_min <= v <= lim.v_max and abs(omega) <= lim.omega_max
    values = node.diagnostic_values()
    if values['careful_period']:
        assert v <= node.settings.careful_speed
    assert set(node.stats.left_out) <= set(NODE_AGENTS), node.stats.left_out
