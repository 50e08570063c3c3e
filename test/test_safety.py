"""
The safety behaviour beyond the paper (legible_nav/core/safety.py, core/planner.py).

Off in the paper's presets, on in ``ours_safe`` and the planner node. The re-solve goes round
a person the IBR plan runs through (rows beside the person, an exact penalty on the slack);
the command guard never lets the robot close in on a person within ``stop_radius`` and
brakes before it would; far agents are left out; commands stay within the limits.
"""

from dataclasses import replace
import math

from legible_nav.core import dynamics
from legible_nav.core.conditioning import nearer_far_agents
from legible_nav.core.datatypes import Observation
from legible_nav.core.ibr import IBRProblem
from legible_nav.core.params import method_preset, robot_facing, SafetyParams, with_overrides
from legible_nav.core.planner import Planner
from legible_nav.core.prediction import constant_velocity_positions
from legible_nav.core.safety import (Bodies, braking_controls, clearance, CommandGuard,
                                     SafetyLayer)
from legible_nav.core.scp import AgentOptimizer, Trajectory
from legible_nav.evaluation.metrics import episode_metrics
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import head_on
from legible_nav.sim.world import run_episode
import numpy as np
import pytest


N, DT = 25, 0.1
# The head-on runs that come closest to the unaware human without the layer (MinDist
# 0.895-0.898, rotations |k| = 94..99; docs/reliability.md), and run 0 (k = 0).
HARD_RUNS = [100, 99, 98, 94, 101, 0]
GOAL = np.array([10.0, 0.0, 0.0])
NO_WALLS = np.zeros((0, 3))


def with_safety(method='ours', **safety):
    overrides = {'safety.enabled': True}
    overrides.update({f'safety.{k}': v for k, v in safety.items()})
    return with_overrides(method_preset(method), overrides)


def problem_with(x0, humans, obstacles=np.zeros((0, 3))):
    """Return the IBR problem of a robot at x0 going to GOAL among humans (H, 4)."""
    humans = np.asarray(humans, float).reshape(-1, 4)
    goals = np.column_stack([np.full(len(humans), -6.0), humans[:, 1], humans[:, 2]])
    return IBRProblem(np.asarray(x0, float), GOAL, humans, goals, np.zeros((0, N + 1, 2)),
                      NO_WALLS, NO_WALLS, np.asarray(obstacles, float).reshape(-1, 3))


def straight(x0, controls=None):
    controls = np.zeros((N, 2)) if controls is None else controls
    return Trajectory(dynamics.rollout(np.asarray(x0, float), controls, DT), controls)


def test_safety_is_off_in_the_paper_presets_and_on_for_a_robot():
    for method in ('ours', 'oc', 'vibr'):
        assert method_preset(method).safety.enabled is False
        assert robot_facing(method_preset(method)).safety.enabled is True
    assert method_preset('ours_safe') == robot_facing(method_preset('ours'))
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[10.0, 0.0],
                      human_states=[[2.0, 0.0, math.pi, 0.8]], human_goals=[[-6.0, 0.0]])
    result = Planner(method_preset('ours')).plan(obs)
    assert result.diagnostics.safety == '' and result.diagnostics.guard == ''
    assert 'safety' not in result.diagnostics.message
    safe = Planner(method_preset('ours_safe')).plan(obs).diagnostics
    assert safe.safety in ('clear', 'replanned', 'kept')
    assert safe.guard in ('clear', 'kept', 'brake', 'evade', 'stopped')


@pytest.mark.parametrize('field,value', [('trigger_radius', 0.0), ('radius', -1.0),
                                         ('check_time', 0.0), ('slack_weight', 0.0),
                                         ('iterations', 0), ('stop_radius', 2.0),
                                         ('slack_penalty', -1.0), ('enabled', 'yes')])
def test_bad_safety_parameters_are_refused_with_their_name(field, value):
    with pytest.raises(ValueError, match=field):
        SafetyParams(**{field: value})
    with pytest.raises(ValueError, match=field):
        with_overrides(method_preset('ours'), {f'safety.{field}': value})


def test_a_plan_clear_of_the_predictions_is_returned_untouched():
    layer = SafetyLayer(with_safety())
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    plan = straight(x0)
    problem = problem_with(x0, [[5.0, 3.0, math.pi, 1.0]])        # passes 3 m to the side
    out, report = layer.apply(problem, plan, [straight(problem.other_states[0]).states])
    assert out is plan
    assert report.action == 'clear' and report.clearance_before > 2.9


@pytest.mark.parametrize('method', ['ours', 'oc', 'vibr'])
def test_a_plan_through_a_constant_velocity_human_is_resolved_to_clear_it(method):
    params = with_safety(method)
    layer = SafetyLayer(params)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    plan = straight(x0)
    problem = problem_with(x0, [[2.2, 0.1, math.pi, 1.0]])        # walks straight at it
    # The model believed the human would step aside: its plan passes 1.5 m to the left.
    believed = straight(problem.other_states[0]).states.copy()
    believed[:, 1] += 1.5
    out, report = layer.apply(problem, plan, [believed])
    assert report.action == 'replanned'
    assert report.clearance_before < 0.3
    assert report.clearance_after > report.clearance_before + 0.4
    cv = constant_velocity_positions(problem.other_states, N, DT)
    steps = int(round(params.safety.check_time / DT))
    assert clearance(out.states[:, :2], cv, steps) == pytest.approx(report.clearance_after)
    assert np.all(np.abs(out.controls) <= [1.0, 1.5 + 1e-5])


def resolve_through_standing_person(distance, **cost_changes):
    """Re-solve a plan at 1 m/s straight through a person ``distance`` ahead; (plan, closest)."""
    layer = SafetyLayer(with_safety())
    optimizer = layer.optimizer
    if cost_changes:
        cost = replace(optimizer.cost, **cost_changes)
        optimizer = AgentOptimizer('robot_safety', cost, optimizer.limits, N, DT,
                                   optimizer.settings, optimizer.wall_slack_weight)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    person = np.tile([distance, 0.0], (1, N + 1, 1))
    out = optimizer.solve_follower(x0, GOAL, NO_WALLS, person, straight(x0), None)
    gap = out.states[:, :2] - [distance, 0.0]
    return out, float(np.hypot(gap[:, 0], gap[:, 1]).min())


def test_rows_beside_a_person_the_plan_runs_through_take_it_round_on_the_right():
    out, closest = resolve_through_standing_person(3.0)
    assert closest >= 1.05 - 0.01
    assert out.states[:, 1].min() < -0.9 and out.states[:, 1].max() <= 1e-9   # keep right
    assert out.states[-1, 3] > 1.4                                            # not stopping
    # switched off, the rows ahead of and behind the person hold no way round
    in_line, _ = resolve_through_standing_person(3.0, tangent_overlaps=False)
    assert np.abs(in_line.states[:, 1]).max() < 0.05
    assert in_line.states[-1, 3] < 1.0


def test_the_exact_penalty_makes_passing_through_a_person_cost_more_than_going_round():
    """With the squared slack alone, a goal 8 m beyond the person pays for going through."""
    _, through = resolve_through_standing_person(1.8, tangent_overlaps=False,
                                                 slack_weight=150.0, slack_penalty=0.0)
    _, exact = resolve_through_standing_person(1.8, tangent_overlaps=False,
                                               slack_weight=150.0)
    assert through < 0.2
    assert exact >= 1.0


def test_braking_profile_comes_to_rest_and_never_reverses():
    params = method_preset('ours')
    for v0 in (1.5, 0.73, 0.05, 0.0, -0.4):
        controls = braking_controls(np.array([0.0, 0.0, 0.0, v0]), params, np.full(N, 3.0))
        speeds = v0 + np.cumsum(controls[:, 1]) * DT
        assert np.all(np.abs(controls[:, 1]) <= 1.5) and np.all(controls[:, 0] == 1.0)
        assert speeds[-1] == pytest.approx(0.0, abs=1e-12)
        assert np.all(speeds * np.sign(v0 or 1.0) >= -1e-12)


def test_far_agents_move_nearer_along_the_same_line_only_when_far():
    own = np.zeros((N + 1, 2))
    others = np.stack([np.tile([3.0, 4.0], (N + 1, 1)), np.tile([600.0, -800.0], (N + 1, 1))])
    out = nearer_far_agents(others, own, 50.0)
    assert np.allclose(out[0], others[0])
    assert np.allclose(out[1], [30.0, -40.0])
    near_only = others[:1]
    assert nearer_far_agents(near_only, own, 50.0) is near_only


# ------------------------------------------------------------------ the command guard
def guarded(x0, accel, person_xy, omega=0.0, velocity=(0.0, 0.0)):
    """Return the guard's answer to a plan accelerating at ``accel``, a person at person_xy."""
    guard = CommandGuard(with_safety())
    controls = np.tile([omega, accel], (N, 1))
    plan = straight(x0, controls)
    return guard.check(np.asarray(x0, float), plan,
                       Bodies.of(['human_0'], [person_xy], velocity=[velocity]))


@pytest.mark.parametrize('distance,action', [(2.1, 'clear'), (1.6, 'brake'),
                                             (1.0, 'stopped'), (0.3, 'stopped')])
def test_the_guard_brakes_where_going_on_would_leave_no_room_to_stop(distance, action):
    """
    At 1.5 m/s going on must end 0.8 m short of the person.

    A step (0.15 m), the command held until a late next one (command_hold 0.3 s: 0.3 m
    more) and braking (0.75 m).
    """
    out, report = guarded([0.0, 0.0, 0.0, 1.5], 0.0, [distance, 0.0])
    assert report.action == action
    if action != 'clear':
        assert report.body == 'human_0' and report.distance == pytest.approx(distance)
        assert out.controls[0, 1] == pytest.approx(-1.5)       # at the limit
        assert out.states[-1, 3] == pytest.approx(0.0, abs=1e-12)
        assert 'guard' in report.message()


@pytest.mark.parametrize('distance,velocity,action', [
    (1.6, (0.0, 0.0), 'brake'), (1.6, (1.5, 0.0), 'clear'), (1.6, (0.0, 1.5), 'clear'),
    (1.6, (-1.0, 0.0), 'stopped'), (1.0, (-1.0, 0.0), 'stopped'), (1.0, (1.5, 0.0), 'clear')])
def test_the_guard_lets_the_robot_on_toward_where_a_person_is_leaving(
        distance, velocity, action):
    """
    A person walking out of the way does not stop the robot; one standing there does.

    One walking at it reaches it wherever it stops (braking to rest, said so).
    """
    _, report = guarded([0.0, 0.0, 0.0, 1.5], 0.0, [distance, 0.0], velocity=velocity)
    assert report.action == action


def test_the_guard_never_lets_the_robot_close_in_on_a_person_inside_the_stop_radius():
    for xy in ([0.1, 0.0], [0.5, 0.3], [0.0, -0.7]):
        out, report = guarded([0.0, 0.0, 0.0, 0.0], 1.5, xy)
        path = out.states[:, :2] - xy
        distances = np.hypot(path[:, 0], path[:, 1])
        assert np.all(distances >= distances[0] - 1e-9), (xy, report)
    # moving away from one is allowed
    _, report = guarded([0.0, 0.0, 0.0, 0.0], 1.5, [-0.5, 0.0])
    assert report.action == 'clear'


LANE_X = 2.0          # a person walks across the robot's way along x = 2


def lane_guard(x, speed, person_y, accel=0.0, guard=None):
    """Return the guard's answer to a plan at ``speed`` toward a person walking +y at 1 m/s."""
    guard = CommandGuard(with_safety()) if guard is None else guard
    x0 = np.array([x, 0.0, 0.0, speed])
    plan = straight(x0, np.tile([0.0, accel], (N, 1)))
    return guard.check(x0, plan, Bodies.of(['human_0'], [[LANE_X, person_y]],
                                           velocity=[[0.0, 1.0]]))


@pytest.mark.parametrize('person_y,action', [(-1.5, 'brake'), (0.9, 'clear'), (-4.5, 'clear')])
def test_the_guard_waits_outside_a_crossing_persons_way_rather_than_stop_in_it(
        person_y, action):
    """
    The robot brakes about 1 m short of a person's line rather than stop 0.77 m from it.

    The person is there 1.5 s later (before, against where the person is now, the robot
    went on and waited in the way). A person past the robot's way, or 4.5 s off, does not
    stop it.
    """
    out, report = lane_guard(0.6, 1.0, person_y)
    assert report.action == action
    if action == 'brake':
        stop = braking_controls(np.array([0.6, 0.0, 0.0, 1.0]), with_safety())
        assert np.allclose(out.controls[:, 1], stop[:, 1])
        assert LANE_X - out.states[-1, 0] >= with_safety().safety.stop_radius


def test_a_robot_in_a_crossing_persons_way_goes_on_across_rather_than_stop_in_it():
    """Braking would stop it 0.37 m from the line the person reaches 2.2 s later."""
    out, report = lane_guard(1.7, 1.0, -2.2)
    assert report.action == 'clear' and out.controls[0, 1] == 0.0
    # the next plan brakes in the way: the rest of the last one is kept instead
    guard = CommandGuard(with_safety())
    lane_guard(1.7, 1.0, -2.2, guard=guard)
    out, report = lane_guard(1.8, 1.0, -2.1, accel=-1.5, guard=guard)
    assert report.action == 'kept' and 'kept the last plan' in report.message()
    assert out.controls[0, 1] == 0.0 and out.states[-1, 0] > LANE_X + 0.8


def test_a_person_walking_into_the_robot_at_rest_is_evaded_turning_away_within_limits():
    """At rest in the way of a person 1.5 m off, braking cannot keep anything: it leaves."""
    out, report = lane_guard(LANE_X, 0.0, -1.5)
    assert report.action == 'evade' and 'turning away' in report.message()
    lim = with_safety().limits
    assert np.all(np.abs(out.controls[:, 0]) <= lim.omega_max)
    assert np.all(np.abs(out.controls[:, 1]) <= lim.accel_max + 1e-12)
    assert np.all((out.states[:, 3] >= lim.v_min - 1e-12) & (out.states[:, 3] <= lim.v_max))
    walking = np.column_stack([np.full(N + 1, LANE_X), -1.5 + DT * np.arange(N + 1)])
    gap = out.states[:, :2] - walking
    assert np.hypot(gap[:, 0], gap[:, 1]).min() > 0.5


def test_the_guard_keeps_the_plans_turn_while_braking_so_the_robot_turns_away_at_rest():
    out, report = guarded([0.0, 0.0, 0.0, 0.0], 1.5, [0.3, 0.0], omega=-1.0)
    assert report.action == 'brake'
    assert out.controls[0].tolist() == [-1.0, 0.0]
    assert np.allclose(out.states[:, :2], 0.0)


# ------------------------------------------------------------------ the planner facade
def test_a_person_far_away_is_left_out_and_said_so_never_a_reason_to_brake():
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 1.0], robot_goal=[10.0, 0.0],
                      human_states=[[300.0, 0.0, math.pi, 1.0], [4.0, 3.0, 0.0, 0.0]],
                      peripheral_states=[[-900.0, 5.0, 0.0, 1.5]])
    for method in ('ours', 'ours_safe'):
        result = Planner(method_preset(method)).plan(obs)
        diag = result.diagnostics
        assert diag.left_out == ['human_0', 'peripheral_0']
        assert 'too far to interact: human_0, peripheral_0' in diag.message
        assert diag.mode == 'planning' and result.unicycle_command()[0] > 1.0
        assert len(result.human_states) == 2
        assert np.allclose(result.human_states[0][:, 0], 300.0 - np.arange(N + 1) * 0.1)


@pytest.mark.parametrize('method', ['ours', 'ours_safe', 'vibr'])
@pytest.mark.parametrize('speed', [-1.0, 3.0, 49.0, 1.5 + 1e-4])
def test_a_measured_speed_outside_the_limits_still_gets_a_command_within_them(method, speed):
    obs = Observation(robot_state=[0.0, 0.0, 0.0, speed], robot_goal=[10.0, 0.0],
                      human_states=[[6.0, 0.5, math.pi, 1.0]])
    result = Planner(method_preset(method)).plan(obs)
    v, omega = result.unicycle_command()
    assert 0.0 <= v <= 1.5 and abs(omega) <= 1.0
    if abs(speed - 1.5) > 1e-3:
        assert 'outside the limits' in result.diagnostics.message


def test_a_disc_obstacle_on_the_path_is_kept_its_radius_plus_the_robots_away():
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 0.0], robot_goal=[8.0, 0.0],
                      human_states=np.zeros((0, 4)), obstacles=[[3.0, 0.05, 0.9]])
    planner = Planner(method_preset('ours_safe'))
    x = obs.robot_state.copy()
    closest = math.inf
    for _ in range(120):
        result = planner.plan(Observation(robot_state=x, robot_goal=obs.robot_goal,
                                          human_states=obs.human_states,
                                          obstacles=obs.obstacles))
        x = np.array(dynamics.step_scalar(x, result.control, DT))
        closest = min(closest, math.hypot(x[0] - 3.0, x[1] - 0.05))
    assert closest >= 0.9 + 0.5 - 0.05
    assert math.hypot(x[0] - 8.0, x[1]) < 0.5


def episode_with_actions(run, human, safety):
    """run_episode, also recording what the safety layer did each step."""
    planner = make_robot_policy('ours', {'safety.enabled': safety})
    actions = []

    class Recording:
        def reset(self):
            planner.reset()

        def plan(self, obs):
            result = planner.plan(obs)
            actions.append(result.diagnostics.safety)
            return result
    result = run_episode(head_on(run), Recording(), human, seed=run, method='ours')
    return episode_metrics(result), actions


@pytest.mark.slow
def test_safety_keeps_09m_from_the_unaware_human_on_the_hardest_head_on_runs():
    without = {run: episode_with_actions(run, 'unaware', False)[0]['min_dist']
               for run in HARD_RUNS[:2]}
    assert min(without.values()) < 0.92      # the paper's budget alone: 0.895, 0.896
    for run in HARD_RUNS:
        metrics, actions = episode_with_actions(run, 'unaware', True)
        assert metrics['min_dist'] >= 0.9, (run, metrics['min_dist'])
        if run in without:
            assert metrics['min_dist'] >= without[run] + 0.03
        assert 'replanned' in actions
        assert metrics['fallback_steps'] == 0
        assert metrics['robot']['d2g'] <= 4.0           # still makes progress


@pytest.mark.slow
def test_safety_never_acts_against_the_cooperative_human():
    """Every step clear: the executed plans are IBR's, so the episode is the paper's own."""
    for run in (99, 150):
        metrics, actions = episode_with_actions(run, 'ibr', True)
        assert set(actions) == {'clear'}, run
        assert metrics['min_dist'] >= 0.95


def test_people_walking_away_within_reach_may_stop_and_no_one_else():
    from legible_nav.core.safety import people_who_may_stop
    humans = [[1.5, 0.0, 0.0, 1.0],             # walking away, near: may stop
              [0.0, 1.5, -math.pi / 2, 1.0],    # walking at the robot
              [4.0, 0.0, 0.0, 1.0],             # walking away, beyond reach
              [1.0, 1.0, 0.0, 0.0]]             # standing already
    problem = problem_with([0.0, 0.0, 0.0, 1.0], humans)
    walking_off = dynamics.rollout(np.array([0.0, -2.0, -math.pi / 2, 0.8]), np.zeros((N, 2)),
                                   DT)[:, :2]
    problem = replace(problem, peripheral=walking_off[None])
    params = robot_facing(method_preset('ours'))
    assert params.safety.may_stop_within == 2.5
    assert people_who_may_stop(problem, params).tolist() == [0, 4]   # peripheral after humans
    off = with_overrides(params, {'safety.may_stop_within': 0.0})
    assert people_who_may_stop(problem, off).tolist() == []
    assert method_preset('ours').safety.may_stop_within == 0.0


@pytest.mark.parametrize('may_stop', [2.5, 0.0])
def test_a_person_walking_off_the_robots_way_is_given_room_where_they_are_in_case_they_stop(
        may_stop):
    """
    Someone just off the robot's line, walking away from it, may stop or turn round there.

    Walking on, they leave the way, and the robot without the hypothesis drives on past
    where they are now, within the guard's stop radius of it; the robot with it keeps clear
    of that point (here the re-solve takes it round).
    """
    person = np.array([1.6, 0.45, math.pi / 2, 1.0])
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 1.0], robot_goal=[10.0, 0.0],
                      human_states=[person], human_goals=[[1.6, 10.0]])
    params = with_overrides(method_preset('ours_safe'), {'safety.may_stop_within': may_stop})
    result = Planner(params).plan(obs)
    passing = float(np.hypot(*(result.robot_states[:, :2] - person[:2]).T).min())
    stop_radius = params.safety.stop_radius
    if may_stop:
        assert passing >= stop_radius, (passing, result.diagnostics.message)
        assert result.diagnostics.safety == 'replanned'
    else:
        assert passing < stop_radius and result.diagnostics.guard == 'clear', passing
        assert result.diagnostics.safety == 'clear'


def test_people_walking_away_close_by_may_turn_back_and_no_one_else():
    from legible_nav.core.safety import people_who_may_turn_back
    humans = [[1.0, 0.5, 0.0, 1.0],             # walking away, close: may turn back
              [2.0, 0.0, 0.0, 1.0],             # walking away, beyond 1.5 m (may stop)
              [0.0, 1.0, -math.pi / 2, 1.0],    # walking at the robot
              [1.0, 0.0, 0.0, 0.0],             # standing
              [-1.0, 0.5, math.pi, 1.0],        # passed head-on, walking on: would follow
              [0.3, -1.0, -math.pi / 2, 1.0]]   # walking away across the robot's line
    problem = problem_with([0.0, 0.0, 0.0, 1.0], humans)
    params = robot_facing(method_preset('ours'))
    assert params.safety.may_turn_within == 1.5
    assert people_who_may_turn_back(problem, params).tolist() == [0, 5]
    off = with_overrides(params, {'safety.may_turn_within': 0.0})
    assert people_who_may_turn_back(problem, off).tolist() == []
    assert method_preset('ours').safety.may_turn_within == 0.0


@pytest.mark.parametrize('may_turn', [1.5, 0.0])
def test_the_guard_keeps_room_for_a_person_walking_away_close_by_to_turn_back(may_turn):
    """
    Someone 1.4 m off, walking away across the robot's line, leaves it walking on.

    Standing there they are 1 m from it, outside the stop radius; turned back, they walk
    across the robot's way just as it gets there: with the hypothesis the guard does not let
    the robot on at speed.
    """
    person = np.array([1.0, 1.0, math.pi / 2, 1.0])
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 1.2], robot_goal=[10.0, 0.0],
                      human_states=[person], human_goals=[[1.0, 10.0]])
    params = with_overrides(method_preset('ours_safe'), {'safety.may_turn_within': may_turn})
    result = Planner(params).plan(obs)
    diag = result.diagnostics
    if may_turn:
        assert diag.guard in ('brake', 'evade', 'stopped'), diag.message
        assert 'human_0 (if they turn back)' in diag.message
        assert result.robot_states[1, 3] < 1.2
    else:
        assert diag.guard == 'clear', diag.message
