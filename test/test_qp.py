"""The follower QP against the exact convex QCQP, and the properties of returned plans."""

import dataclasses
import time

import cvxpy as cp
from legible_nav.core import dynamics
from legible_nav.core.inconvenience import convenience, convenience_hessian
from legible_nav.core.obstacles import StaticObstacles, StaticRows
from legible_nav.core.params import AgentCost, Limits, SolverSettings
from legible_nav.core.qp import TrajectoryQP
from legible_nav.core.qp_layout import QPShape
from legible_nav.core.scp import (AgentOptimizer, SideBySideIdeals, SolveLog,
                                  straight_line_guess, Trajectory)
import numpy as np
import pytest


N, DT = 25, 0.1
LIMITS = Limits()


def optimizer(cost=None, name='robot'):
    return AgentOptimizer(name, cost or AgentCost(), LIMITS, N, DT, SolverSettings(), 1e4)


def head_on_case(offset=0.3, speed=1.0, gap=4.0):
    """Ego moving +x toward an agent moving -x, slightly offset: avoiding must cost."""
    x0 = np.array([0.0, 0.0, 0.0, speed])
    goal = np.array([10.0, 0.0, 0.0])
    other0 = np.array([gap, offset, np.pi, speed])
    opt = optimizer()
    ideal = opt.solve_ideal(x0, goal, np.zeros((0, 3)), straight_line_guess(x0, goal, N, DT))
    other = dynamics.rollout(other0, np.zeros((N, 2)), DT)
    return opt, x0, goal, ideal, other[None, :, :2]


def objective(cost, states, controls, slack, lin, goal):
    """Evaluate the follower objective, written out independently of the QP assembly."""
    mark = cost.markup ** np.arange(1, N + 1)
    run = np.sum(mark * (cost.control_weights[0] * controls[:, 0] ** 2
                         + cost.control_weights[1] * controls[:, 1] ** 2))
    term = np.sum(np.array(cost.goal_weights) * (states[-1, :2] - goal[:2]) ** 2)
    trust = cost.trust_weight * (np.sum((states[1:] - lin.states[1:]) ** 2)
                                 + np.sum((controls - lin.controls) ** 2))
    disc = cost.slack_weight * cost.slack_discount ** np.arange(1, N + 1)
    return float(run + term + trust + np.sum(disc * slack ** 2))


def exact_qcqp(cost, x0, goal, lin, others, budget, solver):
    """Solve the same linearised follower problem, budget kept quadratic, via CVXPY."""
    f_next, a_mat, b_mat = dynamics.linearize(lin.states[:-1], lin.controls, DT)
    xs = cp.Variable((N, 4))
    us = cp.Variable((N, 2))
    eps = cp.Variable((len(others), N))
    cons = [eps >= 0, cp.abs(us[:, 0]) <= LIMITS.omega_max,
            cp.abs(us[:, 1]) <= LIMITS.accel_max, xs[:, 3] >= LIMITS.v_min,
            xs[:, 3] <= LIMITS.v_max]
    for t in range(N):
        prev = x0 if t == 0 else xs[t - 1]
        prev_lin = lin.states[t]
        cons.append(xs[t] == f_next[t] + a_mat[t] @ (prev - prev_lin)
                    + b_mat[t] @ (us[t] - lin.controls[t]))
    for m, o in enumerate(others):
        for t in range(1, N + 1):
            d = lin.states[t, :2] - o[t]
            cons.append(d @ d + 2 * d @ (xs[t - 1, :2] - lin.states[t, :2])
                        - cost.collision_radius ** 2 >= -eps[m, t - 1])
    w1, w2, w3 = cost.inconvenience_weights
    pos = cp.vstack([x0[None, :2], xs[:, :2]])
    vel = cp.hstack([x0[3:4], xs[:, 3]])
    g4 = np.array([goal[0], goal[1], goal[2], 0.0])
    c_expr = (w1 * cp.sum_squares(pos[1:] - pos[:-1]) + w2 * cp.sum_squares(vel[1:N] - vel[:N - 1])
              + w3 * cp.sum_squares(xs[N - 1] - g4))
    if budget is not None:
        cons.append(c_expr <= budget)
    mark = cost.markup ** np.arange(1, N + 1)
    disc = cost.slack_weight * cost.slack_discount ** np.arange(1, N + 1)
    obj = (cp.sum(cp.multiply(mark, cost.control_weights[0] * cp.square(us[:, 0])
                              + cost.control_weights[1] * cp.square(us[:, 1])))
           + cost.goal_weights[0] * cp.square(xs[N - 1, 0] - goal[0])
           + cost.goal_weights[1] * cp.square(xs[N - 1, 1] - goal[1])
           + cost.trust_weight * (cp.sum_squares(xs - lin.states[1:])
                                  + cp.sum_squares(us - lin.controls))
           + cp.sum(cp.multiply(np.tile(disc, (len(others), 1)), cp.square(eps))))
    prob = cp.Problem(cp.Minimize(obj), cons)
    # Clarabel needs these tolerances on this QCQP: at its defaults it fails or answers
    # inaccurately. ECOS solves it at its defaults.
    kwargs = ({'tol_gap_abs': 1e-6, 'tol_gap_rel': 1e-6, 'tol_feas': 1e-6}
              if solver == 'CLARABEL' else {})
    prob.solve(solver=solver, **kwargs)
    assert prob.status == 'optimal'
    states = np.vstack([x0, xs.value])
    return states, us.value, eps.value


# (offset of the other agent, speed, budget as a multiple of c(ideal)): budgets at or just
# below c(ideal) bind (the free answer exceeds them, multipliers 150-1100); 1.2 (the paper's
# rho) does not here. (Budgets far tighter, with multipliers of several thousand, make the
# objective so sensitive that 1e-3 agreement needs OSQP eps ~1e-7: not the planner's regime.)
CASES = [(0.05, 1.0, 1.0), (0.6, 1.0, 1.0), (0.3, 0.5, 1.0), (0.05, 0.5, 0.99),
         (0.6, 1.0, 1.2), (2.5, 1.0, 1.2)]


@pytest.mark.parametrize('solver', ['CLARABEL', 'ECOS'])
@pytest.mark.parametrize('offset,speed,factor', CASES)
def test_follower_qp_matches_exact_qcqp(solver, offset, speed, factor):
    opt, x0, goal, ideal, others = head_on_case(offset, speed)
    g4 = np.array([goal[0], goal[1], goal[2], 0.0])
    budget = factor * convenience(ideal.states, g4, opt.cost.inconvenience_weights)
    qp = opt._qp('follower', 1, 0, True)
    sol = opt._solve_with_budget(qp, x0, goal, np.zeros((0, 3)), others, ideal, budget, None,
                                 opt.collision_radii(len(others), None))
    assert sol.status == 'solved'
    ref_states, ref_controls, ref_eps = exact_qcqp(opt.cost, x0, goal, ideal, others, budget,
                                                   solver)
    ours = objective(opt.cost, sol.states, sol.controls, sol.collision_slack[0], ideal, goal)
    ref = objective(opt.cost, ref_states, ref_controls, ref_eps[0], ideal, goal)
    assert abs(ours - ref) <= 1e-3 * abs(ref)
    assert np.max(np.abs(sol.states[:, :2] - ref_states[:, :2])) <= 1e-3
    assert convenience(sol.states, g4, opt.cost.inconvenience_weights) <= budget * 1.01


@pytest.mark.parametrize('offset,speed,factor', [c for c in CASES if c[2] <= 1.0])
def test_budget_binds_in_the_tight_cases(offset, speed, factor):
    """The comparison above is meaningful: there the budget is active and held exactly."""
    opt, x0, goal, ideal, others = head_on_case(offset, speed)
    g4 = np.array([goal[0], goal[1], goal[2], 0.0])
    w = opt.cost.inconvenience_weights
    budget = factor * convenience(ideal.states, g4, w)
    free = opt.solve_follower(x0, goal, np.zeros((0, 3)), others, ideal, None)
    assert convenience(free.states, g4, w) > budget * 1.001
    held = opt.solve_follower(x0, goal, np.zeros((0, 3)), others, ideal, budget)
    assert convenience(held.states, g4, w) == pytest.approx(budget, rel=1e-3)


def convenience_and_gradient(states, goal4, weights):
    """Return c(tau) and dc/dx_t for t = 0..N, written out term by term."""
    w1, w2, w3 = weights
    step = states[1:] - states[:-1]                  # x_{t+1} - x_t, t = 0..N-1
    sq = step * step
    err = states[-1] - goal4
    value = float(w1 * sq[:, :2].sum() + w2 * sq[:-1, 3].sum() + w3 * (err @ err))
    grad = np.zeros_like(states)
    g_pos = (2 * w1) * step[:, :2]
    grad[1:, :2] = g_pos
    grad[:-1, :2] -= g_pos
    g_v = (2 * w2) * step[:-1, 3]                    # v_{t+1} - v_t, t = 0..N-2
    grad[1:-1, 3] = g_v
    grad[:-2, 3] -= g_v
    grad[-1] += (2 * w3) * err
    return value, grad


def test_convenience_gradient_and_hessian_match_finite_differences():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(N + 1, 4))
    g4 = np.array([3.0, -1.0, 0.5, 0.0])
    w = (1.0, 0.7, 0.1)
    value, grad = convenience_and_gradient(states, g4, w)
    assert value == pytest.approx(convenience(states, g4, w))
    eps = 1e-6
    for t, i in [(0, 0), (0, 3), (1, 0), (5, 1), (N - 1, 3), (N, 2), (N, 3), (N - 2, 3)]:
        d = np.zeros_like(states)
        d[t, i] = eps
        fd = (convenience(states + d, g4, w) - convenience(states - d, g4, w)) / (2 * eps)
        assert grad[t, i] == pytest.approx(fd, abs=1e-6)
    # the Hessian over all of x_0..x_N (x_0 enters the budget row's gradient)
    hess = convenience_hessian(N, w)
    assert hess.shape == (4 * (N + 1), 4 * (N + 1))
    np.testing.assert_array_equal(hess, hess.T)
    direction = rng.normal(size=(N + 1, 4))
    hv = (hess @ direction.ravel()).reshape(N + 1, 4)
    _, g_plus = convenience_and_gradient(states + 1e-4 * direction, g4, w)
    _, g_minus = convenience_and_gradient(states - 1e-4 * direction, g4, w)
    fd = (g_plus - g_minus) / 2e-4
    assert np.max(np.abs(hv - fd)) < 1e-6


def test_convenience_is_the_quadratic_form_of_its_hessian():
    """Pin c = x'Hx/2 - 2 w3 g . x_N + w3 |g|^2: the budget row's value and gradient use it."""
    rng = np.random.default_rng(1)
    g4 = np.array([3.0, -1.0, 0.5, 0.0])
    for n_steps, w in [(N, (1.0, 1.0, 0.1)), (3, (0.3, 2.0, 5.0)), (2, (1.0, 0.0, 1.0))]:
        hess = convenience_hessian(n_steps, w)
        for _ in range(3):
            states = rng.normal(size=(n_steps + 1, 4))
            x = states.ravel()
            quadratic = 0.5 * x @ hess @ x - 2 * w[2] * g4 @ states[-1] + w[2] * g4 @ g4
            assert quadratic == pytest.approx(convenience(states, g4, w), rel=1e-12)


def test_pattern_keeps_entries_that_are_zero_at_the_first_linearisation():
    qp = TrajectoryQP(QPShape(N, 2, 1, True), AgentCost(), LIMITS, DT, SolverSettings(), 1e4)
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    guess = straight_line_guess(x0, np.array([5.0, 0.0, 0.0]), N, DT)
    others = np.zeros((2, N + 1, 2)) + np.array([3.0, 0.0])
    walls = np.array([[0.0, 1.0, -2.0]])
    qp.solve(x0, np.array([5.0, 0.0, 0.0]), guess.states, guess.controls, others, walls,
             budget=10.0, budget_lin=guess.states)
    assert qp.session.ready
    a_first = qp.session.problem()[2]
    assert a_first.nnz == qp.a_pattern.entries.count and (a_first.data == 0.0).any()
    # A second solve with every entry nonzero must be accepted by update() unchanged in size.
    lin = Trajectory(guess.states + 0.1, guess.controls + 0.1)
    lin.states[0] = x0
    sol = qp.solve(x0, np.array([5.0, 0.0, 0.0]), lin.states, lin.controls, others, walls,
                   budget=10.0, budget_lin=lin.states, budget_multiplier=2.0)
    assert sol.status == 'solved'
    assert qp.session.problem()[2].nnz == qp.a_pattern.entries.count


def _ideal_inputs():
    """Two agents' ideal problems: a robot going +x, a human going -y, one wall each."""
    x0 = np.array([[0.0, 0.0, 0.0, 0.8], [3.0, 2.0, -np.pi / 2, 1.1]])
    goals = np.array([[8.0, 1.0, 0.0], [2.5, -6.0, -np.pi / 2]])
    walls = np.array([[[0.0, 1.0, -3.0]], [[0.0, 1.0, -3.2]]])     # y >= -3 (-3.2)
    guesses = [straight_line_guess(x, g, N, DT) for x, g in zip(x0, goals)]
    return x0, goals, walls, guesses


def test_side_by_side_qp_gives_each_agent_the_answer_of_its_own_qp():
    costs = [AgentCost(), AgentCost(markup=1.0, trust_weight=0.5, goal_weights=(5.0, 5.0))]
    x0, goals, walls, guesses = _ideal_inputs()
    both = TrajectoryQP(QPShape(N, 0, 1, False, blocks=2), costs, LIMITS, DT, SolverSettings(),
                        1e4)
    states, controls, sols = both.solve_blocks(
        x0, goals, np.stack([g.states for g in guesses]),
        np.stack([g.controls for g in guesses]), walls)
    assert states.shape == (2, N + 1, 4) and controls.shape == (2, N, 2)
    for b in range(2):
        alone = TrajectoryQP(QPShape(N, 0, 1, False), costs[b], LIMITS, DT, SolverSettings(), 1e4)
        sol = alone.solve(x0[b], goals[b], guesses[b].states, guesses[b].controls,
                          np.zeros((0, N + 1, 2)), walls[b])
        assert sols[b].status == sol.status == 'solved'
        assert np.abs(sols[b].states[:, :2] - sol.states[:, :2]).max() < 2e-3
        assert np.array_equal(sols[b].states, states[b])
        np.testing.assert_array_equal(states[b, 0], x0[b])
    # the two problems differ (a test of two equal blocks could not tell them apart)
    assert np.abs(states[0, -1, :2] - states[1, -1, :2]).max() > 1.0


def test_side_by_side_blocks_refuse_other_agents_and_budgets():
    for shape in (QPShape(N, 1, 0, False, blocks=2), QPShape(N, 0, 0, True, blocks=2)):
        with pytest.raises(ValueError, match='independent problems'):
            TrajectoryQP(shape, [AgentCost()] * 2, LIMITS, DT, SolverSettings(), 1e4)
    with pytest.raises(ValueError, match='2 blocks need as many costs'):
        TrajectoryQP(QPShape(N, 0, 0, False, blocks=2), AgentCost(), LIMITS, DT,
                     SolverSettings(), 1e4)
    with pytest.raises(ValueError, match='solve_blocks'):
        TrajectoryQP(QPShape(N, 0, 0, False, blocks=2), [AgentCost()] * 2, LIMITS, DT,
                     SolverSettings(), 1e4).solve(*[np.zeros(4)] * 4, np.zeros((0, N + 1, 2)),
                                                  np.zeros((0, 3)))


def test_side_by_side_ideals_match_each_agent_solved_alone_over_the_scp_iterations():
    costs = [AgentCost(), AgentCost(markup=1.0, trust_weight=0.5, goal_weights=(5.0, 5.0))]
    x0, goals, walls, guesses = _ideal_inputs()
    together = SideBySideIdeals(costs, LIMITS, N, DT, SolverSettings(), 1e4)
    plans = together.solve(['robot', 'human'], x0, goals, walls, guesses, SolveLog())
    for b in range(2):
        alone = optimizer(costs[b]).solve_ideal(x0[b], goals[b], walls[b], guesses[b])
        assert plans[b].ok and alone.ok
        assert np.abs(plans[b].states[:, :2] - alone.states[:, :2]).max() < 5e-3


def test_side_by_side_ideals_give_up_on_bad_data_so_each_agent_is_solved_alone():
    x0, goals, walls, guesses = _ideal_inputs()
    guesses[1].states[5, 0] = np.nan
    log = SolveLog()
    together = SideBySideIdeals([AgentCost()] * 2, LIMITS, N, DT, SolverSettings(), 1e4)
    assert together.solve(['robot', 'human'], x0, goals, walls, guesses, log) is None
    assert [s.status for s in log.stats] == ['non-finite problem data']


def test_wall_rows_are_hard_without_slack_and_a_soft_twin_takes_walls_that_cannot_hold():
    """A walled QP has no slack variables; only a failed hard solve brings in the slack."""
    qp = TrajectoryQP(QPShape(N, 0, 2, False), AgentCost(), LIMITS, DT, SolverSettings(), 1e4)
    assert qp.n == 4 * N                              # states only: no wall slack
    x0 = np.array([0.0, 0.0, 0.0, 0.5])
    goal = np.array([5.0, 0.0, 0.0])
    guess = straight_line_guess(x0, goal, N, DT)
    no_others = np.zeros((0, N + 1, 2))
    apart = np.array([[0.0, 1.0, -1.0], [0.0, -1.0, -1.0]])          # -1 <= y <= 1
    sol = qp.solve(x0, goal, guess.states, guess.controls, no_others, apart)
    assert sol.status == 'solved' and qp._soft_twin is None
    assert not sol.wall_slack.any()
    contradictory = np.array([[0.0, 1.0, 0.5], [0.0, -1.0, 0.5]])    # y >= 0.5 and y <= -0.5
    sol = qp.solve(x0, goal, guess.states, guess.controls, no_others, contradictory)
    assert sol.status == 'solved' and qp._soft_twin is not None
    assert qp._soft_twin.n == 4 * N + 2 * N
    # the violation split evenly between the two walls
    np.testing.assert_allclose(sol.wall_slack[:, -1], 0.5, atol=0.02)
    assert np.abs(sol.states[1:, 1]).max() < 0.02


def _ideals_among_obstacles(used, early_tolerance):
    """Two agents' ideals past a pillar, side by side: each solve's tolerance and the plans."""
    settings = SolverSettings(early_tolerance=early_tolerance)
    ideals = SideBySideIdeals([AgentCost(), AgentCost()], LIMITS, N, DT, settings, 1e4)
    pillar = StaticObstacles(np.array([[3.0, 0.1, 0.4]]))
    x0, goals, _, guesses = _ideal_inputs()
    walls = [StaticRows(np.zeros((0, 3)), pillar, 0.5, 3, 1.0) for _ in range(2)]
    used.clear()
    plans = ideals.solve(['robot', 'human'], x0, goals, walls, guesses)
    return list(used), plans


def test_ideal_iterations_before_the_last_among_obstacles_take_the_early_tolerance(
        osqp_tolerances):
    used, plans = _ideals_among_obstacles(osqp_tolerances, 1e-3)
    assert len(used) >= 2 and used == [1e-3] * (len(used) - 1) + [None]
    _, tight = _ideals_among_obstacles(osqp_tolerances, SolverSettings().eps_abs)
    for plan, exact in zip(plans, tight):
        assert plan.ok and np.abs(plan.states[:, :2] - exact.states[:, :2]).max() < 0.05


def binding_budget_case():
    """Return a follower problem whose budget binds: its SQP takes several QPs."""
    opt, x0, goal, ideal, others = head_on_case(0.05, 1.0)
    g4 = np.array([goal[0], goal[1], goal[2], 0.0])
    budget = convenience(ideal.states, g4, opt.cost.inconvenience_weights)
    return opt, (x0, goal, np.zeros((0, 3)), others, ideal, budget)


def test_a_follower_solve_past_its_stop_time_keeps_its_first_qp_answer_if_told_to_finish_it():
    from legible_nav.core.osqp_session import TIME_LIMIT_STATUS
    opt, args = binding_budget_case()
    full = SolveLog()
    opt.solve_follower(*args, log=full)
    assert len(full.stats) >= 2                 # the budget needed corrections

    cut, log = binding_budget_case()[0], SolveLog()
    cut.stop_at = time.perf_counter() - 1.0     # the deadline has passed
    cut.finish_next_qp = True
    plan = cut.solve_follower(*args, log=log)
    assert [s.status for s in log.stats] == ['solved', TIME_LIMIT_STATUS]
    assert plan.ok and cut.cut_by_deadline and cut.deadline_cuts == 1
    # the answer of the first QP, as a solve allowed one budget QP gives it
    one = binding_budget_case()[0]
    one.settings = dataclasses.replace(one.settings, budget_iterations=1)
    assert np.array_equal(plan.states, one.solve_follower(*args).states)
    assert not np.allclose(plan.states, opt.solve_follower(*args).states, atol=1e-6)


@pytest.mark.parametrize('start_is_plan', [False, True])
def test_a_follower_solve_stopped_before_any_answer_returns_its_start_only_if_that_is_a_plan(
        start_is_plan):
    opt, args = binding_budget_case()
    opt.stop_at = time.perf_counter() - 1.0
    plan = opt.solve_follower(*args, start_is_plan=start_is_plan)
    ideal = args[4]
    assert opt.cut_by_deadline and np.array_equal(plan.states, ideal.states)
    assert plan.ok == start_is_plan
    # OSQP stays set up (a stopped iterate is a sound warm start) and solves when allowed
    qp = opt._qp('follower', 1, 0, True)
    assert qp.session.ready
    opt.stop_at = None
    assert opt.solve_follower(*args).ok and not opt.cut_by_deadline
