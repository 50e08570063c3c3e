"""
Solver faults and deadlines: the planner falls back, says why, and recovers.

The fallback is the previous plan shifted, else braking, within the limits; the diagnostics
give the mode and the failed statuses; the next step after the fault plans again.

Every fault is real: OSQP itself stopping at a tiny iteration limit, walls that no position
satisfies, NaN in the data handed to OSQP. The NaN is injected where it would arise, in the
linearisation (``dynamics.linearize_mixed``, which ``qp.TrajectoryQP`` calls each
solve): a regression in the Jacobians, an overflow on extreme iterates, or a NaN carried
over from an earlier iterate all surface there. Without the guard in ``qp.py`` OSQP takes
such data, rejects the update ("KKT matrix is not quasidefinite") and keeps a broken
factorisation, so every later solve of that problem fails: one bad step would disable the
planner for good.
"""

import math

from legible_nav.core import deadline, dynamics, ibr
from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.deadline import Deadline
from legible_nav.core.osqp_session import TIME_LIMIT_STATUS
from legible_nav.core.params import Limits, method_preset, with_overrides
from legible_nav.core.planner import Planner
import numpy as np
import pytest


LIM = Limits()
N, DT = 25, 0.1


def head_on_obs(robot_v=0.8, human_v=0.8, gap=4.0, walls=()):
    return Observation(robot_state=[0.0, 0.0, 0.0, robot_v], robot_goal=[10.0, 0.0],
                       human_states=[[gap, 0.1, math.pi, human_v]], human_goals=[[-6.0, 0.0]],
                       walls=walls)


def crowd_obs():
    """Four humans around the robot, each with a goal across its path."""
    humans = [[6.0, 0.3, math.pi, 1.0], [5.0, 2.5, -2.5, 0.8], [5.0, -2.5, 2.5, 0.8],
              [8.0, 1.0, math.pi, 1.2]]
    goals = [[-4.0, 0.3], [0.0, -3.0], [0.0, 3.0], [-2.0, 1.0]]
    return Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[10.0, 0.0],
                       human_states=humans, human_goals=goals)


def assert_within_limits(result):
    assert np.all(np.isfinite(result.control))
    assert abs(result.control[0]) <= LIM.omega_max
    assert abs(result.control[1]) <= LIM.accel_max
    assert np.all(np.isfinite(result.robot_states))


def failing(method='ours'):
    """Make a planner whose OSQP stops after 10 iterations: none of its solves finishes."""
    return Planner(with_overrides(method_preset(method), {'solver.max_iter': 10}))


# ------------------------------------------------------------------ OSQP iteration limit
@pytest.mark.parametrize('method', ['ours', 'oc', 'vibr'])
def test_iteration_limit_without_a_previous_plan_brakes_and_says_why(method):
    result = failing(method).plan(head_on_obs(robot_v=1.2))
    diag = result.diagnostics
    assert diag.mode == 'fallback_brake'
    assert 'maximum iterations reached' in diag.message and 'fallback_brake' in diag.message
    assert diag.qp_failures > 0
    assert result.control[0] == 0.0 and result.control[1] == pytest.approx(-LIM.accel_max)
    assert_within_limits(result)
    # the plan is the braking rollout from the measured state: it comes to rest
    assert result.robot_states[-1, 3] == pytest.approx(0.0, abs=1e-9)


def test_braking_from_slow_speed_stops_exactly_without_reversing():
    result = failing().plan(head_on_obs(robot_v=0.05))
    assert result.diagnostics.mode == 'fallback_brake'
    assert result.control[1] == pytest.approx(-0.05 / DT)
    assert np.all(result.robot_states[:, 3] >= -1e-12)


def test_iteration_limit_shifts_the_previous_plan_for_a_horizon_then_brakes():
    planner = Planner(method_preset('ours'))
    good = planner.plan(head_on_obs())
    assert good.diagnostics.mode == 'planning'
    planner.ibr = failing().ibr          # same planner memory, a solver that cannot finish
    obs = head_on_obs()
    for shift in range(1, N):
        result = planner.plan(obs)
        assert result.diagnostics.mode == 'fallback_shifted', shift
        assert np.allclose(result.control, np.clip(good.robot_controls[shift],
                                                   [-1.0, -1.5], [1.0, 1.5]))
        # the shifted plan is rolled out from the measured state, not the old plan's states
        assert np.allclose(result.robot_states,
                           dynamics.rollout(obs.robot_state, result.robot_controls, DT))
        assert_within_limits(result)
        obs = Observation(robot_state=dynamics.step_scalar(obs.robot_state, result.control, DT),
                          robot_goal=obs.robot_goal, human_states=obs.human_states,
                          human_goals=obs.human_goals)
    last = planner.plan(obs)
    assert last.diagnostics.mode == 'fallback_brake'
    assert 'QP failed (maximum iterations reached)' in last.diagnostics.message


def test_planner_recovers_as_soon_as_the_solver_finishes_again():
    planner = Planner(method_preset('ours'))
    healthy = planner.ibr
    planner.ibr = failing().ibr
    assert planner.plan(head_on_obs()).diagnostics.mode == 'fallback_brake'
    planner.ibr = healthy
    result = planner.plan(head_on_obs())
    assert result.diagnostics.mode == 'planning'
    assert result.diagnostics.qp_failures == 0


# ------------------------------------------------------------------ walls nobody satisfies
CONTRADICTORY = (Wall((0.0, 1.0), (10.0, 1.0), (0.0, 5.0)),       # stay above y = 1 ...
                 Wall((0.0, -1.0), (10.0, -1.0), (0.0, -5.0)))    # ... and below y = -1
BOX = (Wall((0.0, 0.3), (10.0, 0.3), (0.0, -5.0)), Wall((0.0, -0.3), (10.0, -0.3), (0.0, 5.0)),
       Wall((0.4, -5.0), (0.4, 5.0), (-5.0, 0.0)), Wall((-0.4, -5.0), (-0.4, 5.0), (5.0, 0.0)))


@pytest.mark.parametrize('method', ['ours', 'oc', 'vibr'])
def test_contradictory_walls_keep_the_qp_feasible_and_report_the_violation(method):
    """
    Wall rows carry a heavily weighted slack, so no wall set makes the QP infeasible.

    The plan splits the violation between the walls and max_slack reports it.
    """
    result = Planner(method_preset(method)).plan(head_on_obs(walls=CONTRADICTORY))
    diag = result.diagnostics
    assert diag.mode == 'planning' and diag.qp_failures == 0
    assert_within_limits(result)
    # y >= 1.5 and y <= -1.5 (walls inflated by the 0.5 m agent radius): 1.5 m each at y = 0
    assert diag.max_slack == pytest.approx(1.5, abs=0.05)
    assert np.all(np.abs(result.robot_states[:, 1]) < 0.05)


def test_robot_boxed_in_by_walls_comes_to_rest_inside():
    planner = Planner(method_preset('ours'))
    x = np.array([0.0, 0.0, 0.0, 0.5])
    for _ in range(15):
        result = planner.plan(Observation(robot_state=x, robot_goal=[8.0, 0.0],
                                          human_states=np.zeros((0, 4)), walls=BOX))
        assert result.diagnostics.mode == 'planning'
        # inflated by the 0.5 m radius, the walls ask y <= -0.2, y >= 0.2 (x: +-0.1)
        assert result.diagnostics.max_slack == pytest.approx(0.2, abs=0.02)
        x = np.array(dynamics.step_scalar(x, result.control, DT))
    assert abs(x[0]) < 0.3 and abs(x[1]) < 0.1 and x[3] < 0.05


# ------------------------------------------------------------------ NaN in the QP data
class NaNLinearisation:
    """dynamics.linearize_mixed that returns NaN in the displacement on chosen calls."""

    def __init__(self, monkeypatch, calls=None):
        self.real = dynamics.linearize_mixed
        self.calls = calls          # None: every call
        self.count = 0
        monkeypatch.setattr(dynamics, 'linearize_mixed', self)

    def __call__(self, *args, **kwargs):
        self.count += 1
        mixed = self.real(*args, **kwargs)       # per step: row coefficients, derivatives, dz
        if self.calls is None or self.count in self.calls:
            mixed = mixed.copy()
            mixed[len(mixed) // 2, -1] = complex(math.nan, 0.0)
        return mixed


def test_nan_in_the_linearisation_never_reaches_osqp_and_falls_back(monkeypatch):
    planner = Planner(method_preset('ours'))
    good = planner.plan(head_on_obs())
    NaNLinearisation(monkeypatch)
    result = planner.plan(head_on_obs())
    diag = result.diagnostics
    assert diag.mode == 'fallback_shifted'
    assert 'non-finite problem data' in diag.message
    assert all(s.status == 'non-finite problem data' and s.iterations == 0
               for s in diag.qp_stats)
    assert np.allclose(result.control, good.robot_controls[1], atol=1e-6)
    assert_within_limits(result)
    fresh = Planner(method_preset('ours')).plan(head_on_obs())
    assert fresh.diagnostics.mode == 'fallback_brake'
    assert_within_limits(fresh)


# the ideals side by side (first and second SCP iteration), the robot's and the human's
# first follower solve
@pytest.mark.parametrize('bad_call', [1, 2, 4, 5])
def test_one_nan_solve_does_not_poison_the_later_ones(monkeypatch, bad_call):
    planner = Planner(method_preset('ours'))
    planner.plan(head_on_obs())
    nan = NaNLinearisation(monkeypatch, calls={bad_call})
    faulty = planner.plan(head_on_obs())
    assert nan.count >= bad_call
    statuses = [s.status for s in faulty.diagnostics.qp_stats]
    assert statuses[bad_call - 1] == 'non-finite problem data'
    assert_within_limits(faulty)
    monkeypatch.setattr(dynamics, 'linearize_mixed', nan.real)
    for _ in range(3):
        after = planner.plan(head_on_obs())
        assert after.diagnostics.mode == 'planning'
        assert after.diagnostics.qp_failures == 0, [s.status for s in after.diagnostics.qp_stats]


# ------------------------------------------------------------------ deadline
def test_past_deadline_runs_only_the_robots_own_solves():
    """
    A deadline that has passed leaves the robot's ideal and one follower solve.

    The humans keep their straight-line guesses (every human solve is skipped) and the
    message says so.
    """
    params = with_overrides(method_preset('ours'), {'max_planning_ms': 1e-6})
    result = Planner(params).plan(crowd_obs())
    diag = result.diagnostics
    assert diag.mode == 'planning'
    assert diag.ibr_rounds == 1
    assert {s.agent for s in diag.qp_stats} == {'robot'}
    assert [s.kind for s in diag.qp_stats][:3] == ['ideal'] * 3
    assert 'deadline: returned IBR round 1 of 3' in diag.message
    assert '4 human ideal(s) left as straight-line guesses' in diag.message
    assert 'over the 1e-06 ms deadline' in diag.message
    assert_within_limits(result)
    # the guesses walk straight to the goals at the measured speed
    guess = result.human_states[0]
    assert np.allclose(guess[:, 1], 0.3, atol=1e-9)
    assert np.allclose(guess[:, 0], 6.0 - 1.0 * DT * np.arange(N + 1), atol=1e-9)


def test_without_a_limit_no_deadline_decision_reads_the_clock(monkeypatch):
    def no_clock():
        raise AssertionError('the clock was read')

    monkeypatch.setattr(deadline.time, 'perf_counter', no_clock)
    unlimited = Deadline(0.0)
    unlimited.start(5.0)
    assert unlimited.end is None
    assert unlimited.fits(1e9, 1e9) and unlimited.fits_before_ego_follower(1e9)
    assert unlimited.response_fits(3) and unlimited.fits_again(0.0)


def test_a_solve_fits_when_clock_plus_expected_plus_reserve_is_at_most_the_deadline(
        monkeypatch):
    monkeypatch.setattr(deadline.time, 'perf_counter', lambda: 8.0)
    monkeypatch.setattr(deadline, 'STOP_MARGIN_S', 0.0)     # (its own test below)
    timed = Deadline(1000.0)
    timed.after_ibr_s = 0.5
    timed.start(8.0)
    assert timed.end == 8.5          # the step's limit less the last step's work after IBR
    assert timed.fits(0.25, 0.25) and not timed.fits(0.25, 0.5)
    timed.ego_follower_s = 0.25      # kept in reserve for the ego's first follower solve
    assert timed.fits_before_ego_follower(0.25) and not timed.fits_before_ego_follower(0.5)
    # a response is expected to take the longer of its last and the ego's last solve
    timed.other_follower_s = {0: 0.5, 1: 0.75}
    assert timed.response_fits(0) and not timed.response_fits(1) and timed.response_fits(2)
    timed.ego_follower_s = 0.75
    assert not timed.response_fits(0)
    # another IBR round fits when one more of the last round's length does
    assert timed.fits_again(7.5) and not timed.fits_again(7.25)


def test_planner_keeps_each_kind_of_solve_duration_and_reset_forgets_the_solves():
    planner = Planner(with_overrides(method_preset('ours'), {'max_planning_ms': 1e6}))
    planner.plan(crowd_obs())
    timed = planner.deadline
    assert timed.ideals_s > 0 and timed.ego_follower_s > 0 and timed.after_ibr_s > 0
    assert sorted(timed.other_follower_s) == [0, 1, 2, 3]
    after_ibr = timed.after_ibr_s
    planner.reset()
    assert (timed.ideals_s, timed.ego_follower_s, timed.other_follower_s) == (0.0, 0.0, {})
    assert timed.after_ibr_s == after_ibr


def test_generous_deadline_changes_nothing(monkeypatch):
    # (a planner with a deadline also screens rows closer: the same answers to OSQP's
    # tolerance, test_planner.py; here it screens as the offline one does)
    monkeypatch.setattr(ibr, 'REAL_TIME_SCREEN_DISTANCE', ibr.SCREEN_DISTANCE)
    free = Planner(method_preset('ours')).plan(crowd_obs())
    timed = Planner(with_overrides(method_preset('ours'),
                                   {'max_planning_ms': 1e6})).plan(crowd_obs())
    assert timed.diagnostics.message == ''
    assert len(timed.diagnostics.qp_stats) == len(free.diagnostics.qp_stats)
    assert np.allclose(timed.control, free.control)


def min_gap(result):
    return float(np.min(np.hypot(*(result.robot_states[:, :2]
                                   - result.human_states[0][:, :2]).T)))


@pytest.mark.parametrize('safety', [False, True])
def test_robot_plan_under_a_past_deadline_still_answers_the_guessed_human(safety):
    """
    The one follower solve the deadline leaves still avoids (the ideal plan would not).

    Within the budget only partly (the guess does not yield). With the safety layer, its
    re-solve stops at the deadline before an answer ('late': the step keeps its time) and
    the command guard, which runs whatever the deadline, turns the robot away.
    """
    params = with_overrides(method_preset('ours'), {'max_planning_ms': 1e-6,
                                                    'safety.enabled': safety})
    result = Planner(params).plan(head_on_obs(gap=2.5))
    alone = Planner(params).plan(Observation(robot_state=[0.0, 0.0, 0.0, 0.8],
                                             robot_goal=[10.0, 0.0],
                                             human_states=np.zeros((0, 4))))
    alone.human_states = result.human_states
    assert min_gap(alone) < 0.3
    assert min_gap(result) > 0.4
    if safety:
        diag = result.diagnostics
        assert diag.safety == 'late' and 'the re-solve ran out of time' in diag.message
        assert diag.guard not in ('', 'clear')
        assert min_gap(result) > 0.95


def test_the_work_after_ibr_is_reserved_at_the_longest_of_the_recent_steps():
    # the safety re-solve runs in some steps only: one long step stays reserved for a while
    timed = Deadline(80.0)
    timed.record_after_ibr(0.03)
    for _ in range(deadline.AFTER_IBR_MEMORY - 1):
        timed.record_after_ibr(0.001)
    assert timed.after_ibr_s == 0.03
    timed.record_after_ibr(0.001)
    assert timed.after_ibr_s == 0.001


def test_a_round_the_deadline_stops_keeps_the_robots_plan_of_the_round_before(monkeypatch):
    """
    A round that starts as the deadline passes stops at once and changes no plan.

    Its robot solve keeps the last round's answer (rather than failing to a fallback).
    """
    params = with_overrides(method_preset('ours'), {'max_planning_ms': 1e-6})
    first_round_only = Planner(params).plan(head_on_obs())
    assert first_round_only.diagnostics.ibr_rounds == 1
    # a second round is let start although the deadline has passed
    monkeypatch.setattr(Deadline, 'fits_again', lambda self, since: True)
    result = Planner(params).plan(head_on_obs())
    diag = result.diagnostics
    assert diag.mode == 'planning' and diag.ibr_rounds == 2
    robot = [s.status for s in diag.qp_stats if s.agent == 'robot' and s.kind == 'follower']
    assert robot == ['solved', TIME_LIMIT_STATUS]
    assert '; 1 solve(s) stopped at the deadline;' in diag.message
    assert np.array_equal(result.robot_states, first_round_only.robot_states)


def test_solves_stop_a_margin_before_the_step_ends_less_the_work_after_them():
    timed = Deadline(100.0)
    timed.record_after_ibr(0.030, after_safety=0.002)
    timed.start(5.0)
    assert timed.end == pytest.approx(5.1 - deadline.STOP_MARGIN_S - 0.030)
    assert timed.safety_end == pytest.approx(5.1 - deadline.STOP_MARGIN_S - 0.002)
    unlimited = Deadline(0.0)
    unlimited.start(5.0)
    assert unlimited.end is None and unlimited.safety_end is None
