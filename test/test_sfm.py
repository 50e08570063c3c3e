"""The social-force baseline: Helbing & Molnar forces, clipped DEU controls, a plan."""

import dataclasses
import math

from legible_nav.baselines.sfm import (ellipse_semi_minor, force_to_control, fov_weight, repulsion,
                                       SFMParams, social_force, SocialForcePolicy)
from legible_nav.core import dynamics
from legible_nav.core.conditioning import InvalidObservation
from legible_nav.core.datatypes import Observation, Wall
from legible_nav.sim.data_files import config_path
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import load_scenario_file
from legible_nav.sim.world import run_episode
import numpy as np
import pytest


DT = 0.1


def _alone(state, goal):
    return Observation(robot_state=state, robot_goal=goal, human_states=np.zeros((0, 4)))


def test_repulsion_points_away_from_the_other_agent():
    rng = np.random.default_rng(11)
    params = SFMParams()
    for _ in range(500):
        robot = rng.uniform(-4, 4, 2)
        other = np.array([*rng.uniform(-4, 4, 2), rng.uniform(-math.pi, math.pi),
                          rng.uniform(0, 1.5)])
        r = robot - other[:2]
        if np.hypot(*r) < 0.05:
            continue
        f = repulsion(robot, other, params)
        assert np.all(np.isfinite(f))
        # Away from the other's position and from the point its next step reaches.
        step = other[3] * params.step_time * np.array([math.cos(other[2]), math.sin(other[2])])
        assert f @ r > 0
        assert f @ (r - step) >= -1e-12


def test_repulsion_uses_the_other_agents_heading():
    """A walker heading at the robot pushes harder than one at the same place walking away."""
    params = SFMParams()
    robot = np.array([0.0, 0.0])
    toward = repulsion(robot, np.array([3.0, 0.0, math.pi, 1.5]), params)
    away = repulsion(robot, np.array([3.0, 0.0, 0.0, 1.5]), params)
    standing = repulsion(robot, np.array([3.0, 0.0, 0.0, 0.0]), params)
    assert np.hypot(*toward) > np.hypot(*standing) > np.hypot(*away) > 0
    # Standing still, the ellipse is a circle: b = distance, V = A exp(-d/B).
    assert ellipse_semi_minor(np.array([3.0, 0.0]), 0.0, np.array([1.0, 0.0])) == 3.0
    slope = params.strength / params.interaction_range * math.exp(-3.0 / 2.0)
    assert np.allclose(standing, [-slope, 0.0])


def test_field_of_view_weights_agents_outside_the_cone_by_c():
    params = SFMParams()
    desired = np.array([1.0, 0.0])
    ahead = repulsion(np.zeros(2), np.array([3.0, 0.5, math.pi, 1.0]), params)
    behind = repulsion(np.zeros(2), np.array([-3.0, 0.5, 0.0, 1.0]), params)
    aside = repulsion(np.zeros(2), np.array([1.0, 1.0, 0.0, 0.0]), params)   # 45 deg > 30
    assert fov_weight(desired, ahead, params) == 1.0
    assert fov_weight(desired, behind, params) == params.outside_weight
    assert fov_weight(desired, aside, params) == params.outside_weight


def test_commands_stay_within_the_limits_under_random_states():
    rng = np.random.default_rng(5)
    policy = SocialForcePolicy()
    lim = policy.params.limits
    wall = Wall((-20.0, 2.0), (20.0, 2.0), (0.0, 0.0))
    for k in range(400):
        robot = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi),
                          rng.uniform(0, 1.5)])
        humans = np.column_stack([rng.uniform(-4, 4, (3, 2)),
                                  rng.uniform(-math.pi, math.pi, 3), rng.uniform(0, 1.5, 3)])
        obs = Observation(robot_state=robot, robot_goal=rng.uniform(-10, 10, 2),
                          human_states=humans[:2], peripheral_states=humans[2:],
                          walls=(wall,) if k % 2 else ())
        res = policy.plan(obs)
        omega, accel = res.control
        assert np.all(np.isfinite(res.control))
        assert abs(omega) <= lim.omega_max and abs(accel) <= lim.accel_max
        assert lim.v_min - 1e-12 <= robot[3] + accel * DT <= lim.v_max + 1e-12
        assert np.all(np.abs(res.robot_controls[:, 0]) <= lim.omega_max)
        assert np.all(np.abs(res.robot_controls[:, 1]) <= lim.accel_max)
        speeds = res.robot_states[:, 3]
        assert np.all((speeds >= lim.v_min - 1e-9) & (speeds <= lim.v_max + 1e-9))


def test_force_is_clipped_per_component_not_scaled():
    params = SFMParams()
    state = np.array([0.0, 0.0, 0.0, 1.0])
    # Lateral 5 m/s^2 -> omega 5 rad/s, clipped to 1; the along-heading part stays 0.4.
    assert np.allclose(force_to_control(state, np.array([0.4, 5.0]), params), [1.0, 0.4])
    assert np.allclose(force_to_control(state, np.array([-9.0, -0.3]), params), [-0.3, -1.5])
    # At rest omega = F_lat / speed_epsilon; no braking below v = 0.
    rest = np.array([0.0, 0.0, 0.0, 0.0])
    assert np.allclose(force_to_control(rest, np.array([-1.0, 0.05]), params), [0.5, 0.0])


def test_alone_it_reaches_its_goal_from_rest():
    policy = SocialForcePolicy()
    state = np.array([0.0, 0.0, 0.3, 0.0])
    goal = 10.0 * np.array([math.cos(0.3), math.sin(0.3)])
    for _ in range(150):                                 # 15 s
        state = dynamics.step(state, policy.plan(_alone(state, goal)).control, DT)
    assert np.hypot(*(state[:2] - goal)) < 0.5           # measured 0.027 m
    assert abs(state[3]) < 0.1


def test_it_steps_aside_from_a_walker_approaching_head_on():
    """Against a constant-velocity walker slightly left of its path, it passes on the right."""
    policy = SocialForcePolicy()
    robot = np.array([0.0, 0.0, 0.0, 0.0])
    human = np.array([10.0, 0.05, math.pi, 1.0])
    min_dist = np.inf
    for _ in range(50):
        res = policy.plan(Observation(robot, np.array([10.0, 0.0]), human[None]))
        robot = dynamics.step(robot, res.control, DT)
        human = dynamics.step(human, np.zeros(2), DT)
        min_dist = min(min_dist, float(np.hypot(*(robot[:2] - human[:2]))))
    assert robot[1] < -0.05                              # measured -0.10 m
    assert min_dist > 0.9                                # measured 1.03 m


def test_walls_push_the_robot_away():
    params = SFMParams()
    wall = Wall((-5.0, 1.0), (5.0, 1.0), (0.0, 0.0))
    state = np.array([0.0, 0.0, 0.0, 1.0])
    obs = Observation(robot_state=state, robot_goal=[10.0, 0.0], human_states=np.zeros((0, 4)),
                      walls=(wall,))
    without = social_force(_alone(state, [10.0, 0.0]), params)
    with_wall = social_force(obs, params)
    assert with_wall[1] < without[1] - 1.0
    ignored = social_force(obs, SFMParams(wall_strength=0.0))
    assert np.allclose(ignored, without)


def test_plan_holds_the_control_and_predicts_humans_at_constant_velocity():
    policy = SocialForcePolicy()
    human = np.array([4.0, 1.0, math.pi, 1.2])
    res = policy.plan(Observation([0.0, 0.0, 0.0, 1.4], [10.0, 0.0], human[None]))
    assert res.robot_states.shape == (26, 4) and res.robot_controls.shape == (25, 2)
    assert np.allclose(res.robot_controls[:, 0], res.control[0])
    assert np.allclose(res.robot_states, dynamics.rollout(res.robot_states[0],
                                                          res.robot_controls, DT))
    assert res.robot_states[:, 3].max() <= 1.5 + 1e-12
    pred = res.human_states[0]
    assert pred.shape == (26, 4)
    assert np.allclose(pred[-1], [4.0 - 1.2 * 2.5, 1.0, math.pi, 1.2])


@pytest.mark.parametrize('name, value', [('relaxation_time', 0.0), ('interaction_range', -1.0),
                                         ('fov_half_angle', 4.0), ('outside_weight', 1.5),
                                         ('speed_epsilon', 0.0), ('horizon', 0)])
def test_bad_parameters_raise_naming_the_parameter(name, value):
    with pytest.raises(ValueError, match=name):
        SFMParams(**{name: value})


def test_non_finite_observation_is_refused():
    with pytest.raises(InvalidObservation, match='human_states'):
        SocialForcePolicy().plan(Observation([0, 0, 0, 0], [1, 0], [[np.nan, 0, 0, 0]]))


def _walk(data, steps):
    from legible_nav.sim.scenarios import scenario_from_dict
    from legible_nav.sim.world import World
    world = World(scenario_from_dict(data), 'sfm', seed=0)
    for _ in range(steps):
        world.advance(np.zeros(2), world.human_controls())
    return np.array(world.human_log)


FAR_ROBOT = {'start': [-40, -40, 0, 0], 'goal': [-40, -40]}


def test_an_sfm_person_keeps_off_a_table_beside_its_way():
    # a table whose edge is 0.1 m from the straight line to the goal: the person keeps off
    table = [[4.0, -0.7], [5.0, -0.7], [5.0, 0.3], [4.0, 0.3]]
    data = {'robot': FAR_ROBOT, 'humans': [{'start': [0.0, 0.4, 0.0, 0.0], 'goal': [9.0, 0.4]}],
            'obstacles': [{'polygon': table}], 'duration': 9.0}
    from legible_nav.core.obstacles import StaticObstacles
    states = _walk(data, 90)
    clearance = StaticObstacles(polygons=(np.array(table),)).distance(states[:, 0, :2])
    assert clearance.min() >= 0.2


def test_a_group_of_three_closes_up_and_walks_together():
    # three friends in single file 2 m apart, all walking to the same place
    humans = [{'start': [-2.0 * k, 0.0, 0.0, 0.0], 'goal': [20.0, 0.0], 'group': 'friends'}
              for k in range(3)]
    data = {'robot': FAR_ROBOT, 'humans': humans, 'duration': 12.0}
    states = _walk(data, 120)
    spread = np.hypot(*(states[:, :, :2] - states[:, :, :2].mean(axis=1, keepdims=True)).T
                      ).max(axis=0)                     # (T,) the farthest from the centre
    assert spread[0] == pytest.approx(2.0)
    assert spread[60:].max() < 1.4                      # closed up after 6 s, and stays so
    assert states[-1, :, 0].min() > 6.0                 # while walking on


def test_keeping_right_turns_the_push_of_someone_ahead_to_the_right():
    # someone 3 m straight ahead walking at the agent: the plain model pushes straight back
    obs = Observation(robot_state=np.array([0.0, 0.0, 0.0, 1.0]), robot_goal=np.array([9.0, 0.0]),
                      human_states=np.array([[3.0, 0.0, math.pi, 1.0]]))
    plain = social_force(obs, SFMParams())
    keeping_right = social_force(obs, SFMParams(passing_turn=0.3))
    assert abs(plain[1]) < 1e-12
    assert keeping_right[1] < -0.05                     # to the right of the way (-y)
    assert SFMParams().passing_turn == 0.0              # the robot baseline: the reference's


def test_twenty_sfm_people_crossing_a_circle_all_reach_the_far_side():
    """
    The shipped 20-person circle crossing, every person SFM, the robot SFM: they keep right.

    Without the passing side (#104) they stop in a ring round the centre facing each other:
    4 of 20 arrived in 40 s (seed 0), the closest two 0.47 m apart; with it all 20 by 39.2 s,
    never closer than 0.735 m.
    """
    shipped = load_scenario_file(config_path('scenarios/circle_crossing_20.yaml'))
    scenario = dataclasses.replace(
        shipped, duration=40.0,
        humans=tuple(dataclasses.replace(h, model='sfm') for h in shipped.humans))
    result = run_episode(scenario, make_robot_policy('sfm'), 'sfm', seed=0, method='sfm')
    people = result.human_states[:, :, :2]                           # (20, T, 2)
    to_goal = np.hypot(*(people[:, -1] - result.human_goals[:, :2]).T)
    assert np.all(to_goal <= scenario.goal_tolerance + 0.05), to_goal.round(2)
    pairs = np.hypot(*(people[:, None] - people[None]).transpose(3, 0, 1, 2))
    pairs[np.arange(20), np.arange(20)] = np.inf
    assert pairs.min() >= 0.65                           # no two people touch (0.6 m)
