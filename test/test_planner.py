"""
The planner facade.

Plans within the limits, exact linearised dynamics, a kept budget, and robustness to
awkward input.
"""

import dataclasses
import math

from legible_nav.core import dynamics
from legible_nav.core.conditioning import InvalidObservation
from legible_nav.core.datatypes import Observation, Wall
from legible_nav.core.ibr import IBRProblem
from legible_nav.core.inconvenience import convenience
from legible_nav.core.params import (AgentCost, human_preset, Limits, method_preset,
                                     robot_facing, ROBOT_IBR_TOLERANCE, SolverSettings,
                                     with_overrides)
from legible_nav.core.planner import Planner
from legible_nav.core.scp import (AgentOptimizer, shifted_guess, SideBySideIdeals, SolveLog,
                                  straight_line_guess, Trajectory)
import numpy as np
import pytest


LIM = Limits()
N, DT = 25, 0.1


def head_on_obs(robot_v=0.8, human_v=0.8, gap=4.0):
    return Observation(robot_state=[0.0, 0.0, 0.0, robot_v], robot_goal=[10.0, 0.0],
                       human_states=[[gap, 0.1, math.pi, human_v]], human_goals=[[-6.0, 0.0]])


def assert_within_limits(controls, states, tol=1e-4):
    assert np.all(np.abs(controls[:, 0]) <= LIM.omega_max + 1e-9)
    assert np.all(np.abs(controls[:, 1]) <= LIM.accel_max + 1e-9)
    assert np.all(states[1:, 3] >= LIM.v_min - tol)
    assert np.all(states[1:, 3] <= LIM.v_max + tol)


@pytest.mark.parametrize('method', ['ours', 'oc', 'vibr'])
def test_plans_respect_control_and_speed_bounds(method):
    planner = Planner(method_preset(method))
    result = planner.plan(head_on_obs())
    assert result.diagnostics.mode == 'planning'
    assert_within_limits(result.robot_controls, result.robot_states)
    for human in result.human_states:
        assert np.all(np.isfinite(human))
    v, omega = result.unicycle_command()
    assert v == pytest.approx(0.8 + result.control[1] * DT)
    assert omega == result.control[0]


def test_follower_plan_meets_linearised_dynamics_and_budget():
    opt = AgentOptimizer('robot', AgentCost(), LIM, N, DT, SolverSettings(), 1e4)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    goal = np.array([10.0, 0.0, 0.0])
    ideal = opt.solve_ideal(x0, goal, np.zeros((0, 3)), straight_line_guess(x0, goal, N, DT))
    other = dynamics.rollout(np.array([4.0, 0.05, math.pi, 1.0]), np.zeros((N, 2)), DT)
    g4 = np.array([10.0, 0.0, 0.0, 0.0])
    budget = 1.0 * convenience(ideal.states, g4, (1.0, 1.0, 0.1))     # binds
    plan = opt.solve_follower(x0, goal, np.zeros((0, 3)), other[None, :, :2], ideal, budget,
                              iterations=1)
    f_next, a_mat, b_mat = dynamics.linearize(ideal.states[:-1], ideal.controls, DT)
    predicted = (f_next + np.einsum('tij,tj->ti', a_mat, plan.states[:-1] - ideal.states[:-1])
                 + np.einsum('tij,tj->ti', b_mat, plan.controls - ideal.controls))
    assert np.max(np.abs(plan.states[1:] - predicted)) <= 1e-6
    assert convenience(plan.states, g4, (1.0, 1.0, 0.1)) <= budget * 1.01
    assert_within_limits(plan.controls, plan.states)


def test_a_hard_budget_is_not_taken_as_met_from_a_slack_at_osqp_s_tolerance():
    # At a loose tolerance OSQP returns the hard budget's slack (fixed at 0) as 1.5e-5: the
    # SQP must go on while the true budget does not hold (it stopped 1.6 % over it).
    settings = SolverSettings(eps_abs=1e-3, eps_rel=1e-3)
    opt = AgentOptimizer('robot', AgentCost(), LIM, N, DT, settings, 1e4)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    goal = np.array([10.0, 0.0, 0.0])
    ideal = opt.solve_ideal(x0, goal, np.zeros((0, 3)), straight_line_guess(x0, goal, N, DT))
    other = dynamics.rollout(np.array([3.0, 0.3, math.pi, 1.0]), np.zeros((N, 2)), DT)
    g4 = np.array([10.0, 0.0, 0.0, 0.0])
    budget = convenience(ideal.states, g4, (1.0, 1.0, 0.1))
    plan = opt.solve_follower(x0, goal, np.zeros((0, 3)), other[None, :, :2], ideal, budget,
                              iterations=1)
    assert convenience(plan.states, g4, (1.0, 1.0, 0.1)) <= budget * 1.01


def test_returned_plan_keeps_a_binding_budget_in_closed_loop_states():
    # Ours' rho = 0.2 never binds here (J_incon 0.01-0.02): rho = 0.01 does, at these gaps.
    rho = 0.01
    on = Planner(with_overrides(method_preset('ours'), {'ego.budget': rho}))
    off = Planner(with_overrides(method_preset('ours'), {'ego.budget': -1.0}))
    for gap in (2.5, 5.0):
        kept, free = on.plan(head_on_obs(gap=gap)), off.plan(head_on_obs(gap=gap))
        # J_incon = c(plan) / c(ideal) - 1 <= rho, to 1 %
        assert kept.diagnostics.inconvenience['robot'] <= rho * 1.01 + 1e-9
        # without the budget the plan would be over it, and elsewhere
        assert free.diagnostics.inconvenience['robot'] >= 1.1 * rho
        assert np.abs(kept.robot_states[:, :2] - free.robot_states[:, :2]).max() > 0.02


@pytest.mark.parametrize('speed', [-0.7, -0.01, 1.5, 1.51, 2.4, 4.0])
def test_measured_speed_outside_limits_never_makes_the_qp_infeasible(speed):
    planner = Planner(method_preset('ours'))
    result = planner.plan(head_on_obs(robot_v=speed, human_v=speed))
    assert result.diagnostics.mode == 'planning', result.diagnostics.message
    assert result.diagnostics.qp_failures == 0
    assert np.all(np.isfinite(result.robot_states))
    assert np.all(np.isfinite(result.control))


@pytest.mark.parametrize('method', ['ours', 'oc', 'vibr'])
def test_agents_at_the_same_point_give_finite_plans(method):
    planner = Planner(method_preset(method))
    obs = Observation(robot_state=[1.0, 1.0, 0.0, 0.0], robot_goal=[5.0, 1.0],
                      human_states=[[1.0, 1.0, math.pi, 0.0]], human_goals=[[-3.0, 1.0]])
    result = planner.plan(obs)
    assert result.diagnostics.qp_failures == 0
    assert np.all(np.isfinite(result.robot_states))
    assert np.all(np.isfinite(result.human_states[0]))


def test_goal_on_top_of_the_robot_and_far_wrapped_heading():
    planner = Planner(method_preset('ours'))
    obs = Observation(robot_state=[2.0, 2.0, 13.0, 0.3], robot_goal=[2.0, 2.0],
                      human_states=[[6.0, 2.0, -9.0, 1.0]])
    result = planner.plan(obs)
    assert result.diagnostics.mode == 'planning'
    assert np.all(np.isfinite(result.robot_states))
    assert abs(result.robot_states[-1, 2] - 13.0) < math.pi     # heading is not wrapped


@pytest.mark.parametrize('field,value', [('robot_state', [0.0, math.nan, 0.0, 0.0]),
                                         ('robot_goal', [math.inf, 0.0]),
                                         ('human_states', [[1.0, 2.0, 0.0, math.nan]])])
def test_non_finite_input_is_refused_with_its_name(field, value):
    kwargs = {'robot_state': [0.0, 0.0, 0.0, 0.0], 'robot_goal': [1.0, 0.0],
              'human_states': [[3.0, 0.0, 0.0, 0.0]]}
    kwargs[field] = value
    with pytest.raises(InvalidObservation, match=field):
        Planner().plan(Observation(**kwargs))


def test_unknown_human_goal_is_inferred_straight_ahead():
    planner = Planner(method_preset('ours'))
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 1.0], robot_goal=[10.0, 0.0],
                      human_states=[[8.0, 3.0, -math.pi / 2, 1.0]])
    result = planner.plan(obs)
    human = result.human_states[0]
    assert human[-1, 1] < 3.0 - 1.0           # keeps walking in -y
    assert abs(human[-1, 0] - 8.0) < 1.0


def test_walls_keep_the_plan_on_the_free_side():
    planner = Planner(method_preset('ours'))
    wall = Wall(p1=(0.0, 1.0), p2=(10.0, 1.0), free_side=(0.0, 0.0))
    obs = Observation(robot_state=[0.0, 0.0, 0.6, 1.0], robot_goal=[8.0, 5.0],
                      human_states=[[9.0, 0.0, math.pi, 0.5]], walls=(wall,))
    result = planner.plan(obs)
    # agent radius = collision radius / 2: the centre stays 0.5 m from the wall
    assert np.all(result.robot_states[1:, 1] <= 1.0 - 0.5 + 1e-3)


def test_peripheral_agents_push_the_plan_away():
    planner = Planner(method_preset('ours'))
    base = {'robot_state': [0.0, 0.0, 0.0, 1.0], 'robot_goal': [10.0, 0.0],
            'human_states': np.zeros((0, 4))}
    alone = planner.plan(Observation(**base))
    planner.reset()
    crowded = planner.plan(Observation(**base, peripheral_states=[[3.0, 0.3, math.pi, 0.5]]))
    other = np.array([3.0, 0.3]) + 0.5 * np.array([-1.0, 0.0]) * np.arange(N + 1)[:, None] * DT
    d_alone = np.min(np.hypot(*(alone.robot_states[:, :2] - other).T))
    d_crowded = np.min(np.hypot(*(crowded.robot_states[:, :2] - other).T))
    assert d_crowded > d_alone + 0.3


def test_failed_solve_falls_back_to_the_shifted_plan_then_brakes():
    params = with_overrides(method_preset('ours'), {'solver.max_iter': 10})
    planner = Planner(method_preset('ours'))
    first = planner.plan(head_on_obs())
    assert first.diagnostics.mode == 'planning'
    # Same planner memory, a solver that cannot finish: the next steps fall back.
    planner.ibr = Planner(params).ibr
    second = planner.plan(head_on_obs())
    assert second.diagnostics.mode == 'fallback_shifted'
    assert np.allclose(second.control, first.robot_controls[1])
    fresh = Planner(params)
    braking = fresh.plan(head_on_obs(robot_v=1.2))
    assert braking.diagnostics.mode == 'fallback_brake'
    assert braking.control[0] == 0.0 and braking.control[1] == pytest.approx(-1.5)
    assert 'QP failed' in braking.diagnostics.message


def test_deadline_returns_an_earlier_ibr_round():
    params = with_overrides(method_preset('ours'), {'ibr_rounds': 20, 'max_planning_ms': 1.0})
    result = Planner(params).plan(head_on_obs())
    assert result.diagnostics.ibr_rounds < 20
    assert 'deadline' in result.diagnostics.message


def test_human_presets_plan_from_the_human_side():
    for model in ('ibr', 'oc', 'less_cooperative', 'unaware'):
        result = Planner(human_preset(model), name='human').plan(head_on_obs())
        assert np.all(np.isfinite(result.control))


def test_ideals_side_by_side_equal_the_ideals_one_agent_at_a_time():
    obs = head_on_obs()
    together = Planner().plan(obs)
    one_at_a_time = Planner()
    one_at_a_time.ibr.ideals = None         # what the reference planner does
    alone = one_at_a_time.plan(obs)
    kinds = [(s.agent, s.kind) for s in together.diagnostics.qp_stats]
    assert kinds[:3] == [('robot,robot_model_0', 'ideal')] * 3
    assert [s.kind for s in alone.diagnostics.qp_stats][:6] == ['ideal'] * 6
    assert np.abs(together.robot_states[:, :2] - alone.robot_states[:, :2]).max() < 5e-3
    assert np.abs(together.human_states[0][:, :2] - alone.human_states[0][:, :2]).max() < 5e-3


def test_a_failed_side_by_side_solve_leaves_each_ideal_to_its_own_qp():
    planner = Planner()
    solver = planner.ibr
    x0, goal = np.array([0.0, 0.0, 0.0, 0.8]), np.array([10.0, 0.0, 0.0])
    humans = np.array([[4.0, 0.1, math.pi, 0.8]])
    human_goals = np.array([[-6.0, 0.0, math.pi]])
    no_walls, no_peripheral = np.zeros((0, 3)), np.zeros((0, N + 1, 2))
    problem = IBRProblem(x0, goal, humans, human_goals, no_peripheral, no_walls, no_walls)
    first = solver.solve(problem)
    # a bad linearisation of the human's part makes the QP of both refuse its data
    bad = solver.ideals._qps[(2, 0)]
    bad.q_trust = bad.q_trust.copy()
    bad.q_trust[1] = np.nan
    second = solver.solve(problem)
    stats = [(s.agent, s.kind, s.status) for s in second.log.stats]
    assert stats[0] == ('robot,robot_model_0', 'ideal', 'non-finite problem data')
    assert stats[1:7] == [('robot', 'ideal', 'solved')] * 3 + \
        [('robot_model_0', 'ideal', 'solved')] * 3
    assert second.ego_ideal.ok and second.other_ideals[0].ok
    assert np.abs(second.ego.states[:, :2] - first.ego.states[:, :2]).max() < 5e-3


@pytest.mark.parametrize('method, side_by_side', [('ours', True), ('oc', False), ('vibr', False)])
def test_ideals_go_side_by_side_only_with_a_trust_region(method, side_by_side):
    planner = Planner(method_preset(method))
    assert (planner.ibr.ideals is not None) == side_by_side
    stats = planner.plan(head_on_obs()).diagnostics.qp_stats
    kinds = [s.agent for s in stats if s.kind == 'ideal']
    assert kinds == (['robot,robot_model_0'] * 3 if side_by_side
                     else ['robot'] * 3 + ['robot_model_0'] * 3)


def test_ideals_with_different_scp_iterations_are_solved_one_agent_at_a_time():
    params = with_overrides(method_preset('ours'), {'other.ideal_iterations': 2})
    planner = Planner(params)
    assert planner.ibr.ideals is None
    stats = planner.plan(head_on_obs()).diagnostics.qp_stats
    assert [s.agent for s in stats if s.kind == 'ideal'] == ['robot'] * 3 + ['robot_model_0'] * 2
    with pytest.raises(ValueError, match='one number of SCP iterations'):
        SideBySideIdeals([params.ego, params.other], LIM, N, DT, SolverSettings(), 1e4)


def _rounds_along_own_plan(params, human, human_goal, steps=4):
    """IBR rounds of each step, the robot moved along its plan, a post in the scene."""
    planner = Planner(params)
    robot = np.array([0.0, 0.0, 0.0, 0.8])
    rounds = []
    for _ in range(steps):
        result = planner.plan(Observation(robot_state=robot, robot_goal=[8.0, 0.0],
                                          human_states=[human], human_goals=[human_goal],
                                          obstacle_points=np.array([[4.0, -2.5, 0.3]])))
        rounds.append(result.diagnostics.ibr_rounds)
        robot = result.robot_states[1].copy()
    return rounds


def test_the_node_default_ends_ibr_once_a_round_moves_no_plan_more_than_its_tolerance():
    node = robot_facing(method_preset('ours'))
    assert node.ibr_tolerance == ROBOT_IBR_TOLERANCE > 0.0
    standing_aside = ([2.0, 3.0, math.pi / 2, 0.0], [2.0, 3.0])
    # nobody interacts: from the second step on the first round changes nothing
    assert _rounds_along_own_plan(node, *standing_aside)[1:] == [1, 1, 1]
    # the paper's fixed count without the tolerance
    paper = dataclasses.replace(node, ibr_tolerance=0.0)
    assert _rounds_along_own_plan(paper, *standing_aside) == [node.ibr_rounds] * 4
    # a person walking at the robot keeps every round
    head_on = ([3.0, 0.05, math.pi, 0.8], [-4.0, 0.05])
    assert _rounds_along_own_plan(node, *head_on) == [node.ibr_rounds] * 4
    # a tolerance of the caller's own is kept
    assert robot_facing(dataclasses.replace(method_preset('ours'),
                                            ibr_tolerance=0.5)).ibr_tolerance == 0.5


def _ideal_guesses_along_own_plan(params, steps=3):
    """Record the guesses of each step's side-by-side ideals, the robot on along its plan."""
    planner = Planner(params)
    solve = planner.ibr.ideals.solve
    guesses, ideals = [], []

    def recorded(names, x0, goals, walls, inits, log=None, settled=None):
        guesses.append([init.states.copy() for init in inits])
        out = solve(names, x0, goals, walls, inits, log, settled)
        ideals.append(out)
        return out

    planner.ibr.ideals.solve = recorded        # the real solve, its inputs recorded
    robot = np.array([0.0, 0.0, 0.0, 0.8])
    human = np.array([2.0, 4.0, -math.pi / 2, 0.8])
    for _ in range(steps):
        result = planner.plan(Observation(robot_state=robot, robot_goal=[6.0, 3.0],
                                          human_states=[human], human_goals=[[2.0, -4.0]]))
        robot = result.robot_states[1].copy()
        human = result.human_states[0][1].copy()
    return guesses, ideals, planner


def _straight(states: np.ndarray) -> bool:
    """Tell whether planned states are a straight-line guess: one heading, one speed."""
    return bool(np.ptp(states[1:, 2]) == 0.0 and np.ptp(states[:, 3]) == 0.0)


def test_the_node_default_starts_a_person_s_ideal_at_their_last_one_and_the_robot_s_afresh():
    node = robot_facing(method_preset('ours'))
    assert node.warm_ideals and not method_preset('ours').warm_ideals
    guesses, ideals, planner = _ideal_guesses_along_own_plan(node)
    for k in (1, 2):
        # the person's: the last ideal one step on; the robot's: a straight-line guess
        x0_human = guesses[k][1][0]
        assert guesses[k][1] == pytest.approx(shifted_guess(ideals[k - 1][1], x0_human,
                                                            DT).states)
        assert _straight(guesses[k][0]) and not _straight(guesses[k][1])
    cold, _, _ = _ideal_guesses_along_own_plan(dataclasses.replace(node, warm_ideals=False))
    assert _straight(cold[1][0]) and _straight(cold[1][1])
    # a last ideal that starts far from the person (another one in its place) is no guess
    fallback = straight_line_guess(np.array([9.0, 9.0, 0.0, 0.0]), [9.0, 12.0], N, DT)
    assert planner.ibr._ideal_guess(0, np.array([9.0, 9.0, 0.0, 0.0]), fallback) is fallback
    assert planner.ibr._ideal_guess(0, x0_human, fallback) is not fallback


def test_side_by_side_ideals_end_after_the_iteration_that_settles_them():
    p = method_preset('ours')
    robot, human = np.array([0.0, 0.0, 0.0, 0.8]), np.array([4.0, 2.0, math.pi, 0.8])
    goals = np.array([[8.0, 0.0, 0.0], [-4.0, 2.0, math.pi]])
    inits = [straight_line_guess(robot, goals[0], N, DT),
             straight_line_guess(human, goals[1], N, DT)]

    def iterations(settled):
        ideals = SideBySideIdeals([p.ego, p.other], LIM, N, DT, SolverSettings(), 1e4)
        log = SolveLog()
        ideals.solve(['robot', 'human'], np.stack([robot, human]), goals, [np.zeros((0, 3))] * 2,
                     inits, log, settled=settled)
        return len(log.stats)

    assert iterations(None) == iterations(1e-9) == p.ego.ideal_iterations
    assert iterations(10.0) == 1         # every plan within 10 m of its guess: settled


def test_an_optimiser_keeps_only_its_most_recently_used_qp_shapes():
    from legible_nav.core.qp_cache import MAX_SHAPES, ShapeCache
    from legible_nav.core.scp import AgentOptimizer

    p = method_preset('ours')
    opt = AgentOptimizer('robot', p.ego, p.limits, 10, p.dt, p.solver, p.wall_slack_weight)
    first = opt._qp('follower', 0, 0, True)
    for n_others in range(1, 3 * MAX_SHAPES):
        opt._qp('follower', n_others, 0, True)
        assert opt._qp('follower', 0, 0, True) is first      # in use: never dropped
    assert len(opt._qps) == MAX_SHAPES and opt._qps.dropped == 3 * MAX_SHAPES - MAX_SHAPES
    cache = ShapeCache(2)
    cache['a'], cache['b'] = 1, 2
    assert cache.get('a') == 1          # 'a' now the most recent: 'b' goes first
    cache['c'] = 3
    assert list(cache) == ['a', 'c'] and cache.get('b') is None


# ------------------------------------------------------------- a step among many people
def pacing_people_obs():
    """Return the robot, one modelled person ahead and eight people standing 2.5 m beside."""
    beside = [[1.0 + i, (-1) ** i * 2.5, math.pi / 2, 0.0] for i in range(8)]
    return Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[10.0, 0.0],
                       human_states=[[5.0, 0.3, math.pi, 0.8]], human_goals=[[-5.0, 0.3]],
                       peripheral_states=beside)


def follower_sizes(planner: Planner) -> set[int]:
    return {key[1] for key in planner.ibr.ego_opt._qps if key[0] == 'follower'}


def test_a_planner_with_a_deadline_screens_rows_of_people_out_of_reach_with_the_same_plan():
    # 2.5 m beside the path is within the offline screen (1 m + 3 m) but beyond one SCP
    # iteration's reach (1 m + 0.5 m): a real-time planner's QPs leave those rows out
    offline = Planner(method_preset('ours'))
    timed = Planner(with_overrides(method_preset('ours'), {'max_planning_ms': 1e6}))
    plans = [planner.plan(pacing_people_obs()) for planner in (offline, timed)]
    assert max(follower_sizes(timed)) < 8 <= max(follower_sizes(offline))
    assert np.allclose(plans[0].robot_states[:, :2], plans[1].robot_states[:, :2], atol=1e-2)


def test_agents_put_back_by_the_screening_check_top_up_to_a_screen_size():
    # linearised at rest, the answer (the robot cannot stop at once) runs into five people
    # the screening left out; six distant ones are not in the way
    p = method_preset('ours')
    opt = AgentOptimizer('r', p.ego, p.limits, N, DT, p.solver, p.wall_slack_weight)
    opt.screen_distance = 0.5
    x0 = np.array([0.0, 0.0, 0.0, 1.2])
    states = np.zeros((N + 1, 4))
    states[0] = x0
    ring = [[1.52 * math.cos(a), 1.52 * math.sin(a)] for a in np.linspace(-0.3, 0.3, 5)]
    far = [[0.0, 8.0 + i] for i in range(6)]
    others = np.stack([np.tile(xy, (N + 1, 1)) for xy in ring + far])
    opt.solve_follower(x0, np.array([6.0, 0.0, 0.0]), np.zeros((0, 3)), others,
                       Trajectory(states, np.zeros((N, 2))), None)
    # five put back, and the nearest left out with them: a QP of a screen size (warm later)
    assert sorted(key[1] for key in opt._qps) == [0, 6]


def test_under_a_deadline_among_peripheral_agents_rounds_before_the_last_solve_early(
        monkeypatch):
    seen = []
    solve = AgentOptimizer._solve_with_budget

    def spy(self, *args, **kwargs):
        seen.append(self.tolerance)
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(AgentOptimizer, '_solve_with_budget', spy)
    early = SolverSettings().early_tolerance
    Planner(with_overrides(method_preset('ours'), {'max_planning_ms': 1e6})).plan(
        pacing_people_obs())
    assert early in seen and seen[-1] is None        # the last round at the settings'
    seen.clear()
    Planner(method_preset('ours')).plan(pacing_people_obs())
    assert set(seen) == {None}                       # offline: the paper's solves


def test_the_safety_resolve_under_a_deadline_runs_to_the_early_tolerance_screened_close():
    timed = Planner(with_overrides(method_preset('ours_safe'), {'max_planning_ms': 1e6}))
    offline = Planner(method_preset('ours_safe'))
    assert timed.safety.optimizer.tolerance == SolverSettings().early_tolerance
    assert timed.safety.optimizer.screen_distance < offline.safety.optimizer.screen_distance
    assert offline.safety.optimizer.tolerance is None
    # a person who walks straight at the robot: the re-solve runs and clears it
    obs = Observation(robot_state=[0.0, 0.0, 0.0, 0.8], robot_goal=[10.0, 0.0],
                      human_states=[[2.5, 0.05, math.pi, 0.8]], human_goals=[[-6.0, 0.05]],
                      peripheral_states=[[1.0 + i, (-1) ** i * 2.5, 0.0, 0.0]
                                         for i in range(6)])
    result = timed.plan(obs)
    assert result.diagnostics.safety == 'replanned', result.diagnostics.message
    assert any(s.agent == 'robot_safety' for s in result.diagnostics.qp_stats)
