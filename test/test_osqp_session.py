"""
The OSQP session: the public wrapper path agrees with the compiled shortcut; failures reset.

Where osqp's Python wrapper does not expose its compiled solver, the session goes through
the wrapper's public update/warm_start/solve. Both paths make the same calls into OSQP, so a
solve sequence with warm starts and matrix updates must give the same bits either way.
"""

import signal
from types import SimpleNamespace

from legible_nav.core import dynamics, osqp_session
from legible_nav.core.params import AgentCost, Limits, SolverSettings
from legible_nav.core.qp import TrajectoryQP
from legible_nav.core.qp_layout import QPShape
from legible_nav.core.scp import straight_line_guess, Trajectory
import numpy as np
import osqp
import pytest


N, DT = 25, 0.1
X0 = np.array([0.0, 0.0, 0.0, 1.0])
GOAL = np.array([10.0, 0.0, 0.0])
WALLS = np.array([[0.0, 1.0, -2.0]])


def follower_qp():
    return TrajectoryQP(QPShape(N, 2, 1, True), AgentCost(), Limits(), DT, SolverSettings(),
                        1e4)


def others():
    """Two agents coming head-on, one of them almost in the ego's lane."""
    return np.stack([dynamics.rollout(np.array([4.0, y, np.pi, 1.0]), np.zeros((N, 2)),
                                      DT)[:, :2] for y in (0.2, -0.5)])


def record(sol):
    return [sol.states, sol.controls, sol.collision_slack, sol.wall_slack,
            np.array([sol.budget_slack, sol.budget_dual, sol.iterations]), sol.status]


def follower_sequence(qp):
    """SQP-like solves: new multipliers (new P), answers as linearisation points, warm starts."""
    guess = straight_line_guess(X0, GOAL, N, DT)
    lin = guess
    out = []
    for budget, multiplier, soft in [(60.0, 0.0, False), (60.0, 3.0, False),
                                     (40.0, 3.0, False), (40.0, 1.5, True), (60.0, 0.0, False)]:
        sol = qp.solve(X0, GOAL, lin.states, lin.controls, others(), WALLS, budget=budget,
                       budget_lin=lin.states, budget_multiplier=multiplier, soft_budget=soft)
        assert sol.status == 'solved'
        out.append(record(sol))
        lin = Trajectory(sol.states.copy(), sol.controls.copy())
    # a new MPC step: a moved x_0 and a linearisation point that is not the last answer
    x0 = X0 + np.array([0.1, 0.05, 0.02, -0.1])
    shifted = np.vstack([x0, lin.states[2:], lin.states[-1:]])
    sol = qp.solve(x0, GOAL, shifted, lin.controls, others(), WALLS, budget=60.0,
                   budget_lin=shifted, budget_multiplier=1.5)
    out.append(record(sol))
    return out


def side_by_side_sequence():
    """Two ideal problems as one block-diagonal QP over three SCP iterations."""
    costs = [AgentCost(), AgentCost(markup=1.0, trust_weight=0.5, goal_weights=(5.0, 5.0))]
    qp = TrajectoryQP(QPShape(N, 0, 1, False, blocks=2), costs, Limits(), DT,
                      SolverSettings(), 1e4)
    x0 = np.array([[0.0, 0.0, 0.0, 0.8], [3.0, 2.0, -np.pi / 2, 1.1]])
    goals = np.array([[8.0, 1.0, 0.0], [2.5, -6.0, -np.pi / 2]])
    walls = np.array([[[0.0, 1.0, -3.0]], [[0.0, 1.0, -3.2]]])
    guesses = [straight_line_guess(x, g, N, DT) for x, g in zip(x0, goals)]
    states = np.stack([g.states for g in guesses])
    controls = np.stack([g.controls for g in guesses])
    out = []
    for _ in range(3):
        states, controls, sols = qp.solve_blocks(x0, goals, states, controls, walls)
        out += [record(s) for s in sols]
    return qp, out


class Calls:
    """Count the session's calls into OSQP, by kind."""

    def __init__(self, monkeypatch):
        self.counts = {'warm_start': 0, 'new P': 0, 'same P': 0, 'setup': 0}
        real_warm = osqp_session._CompiledSolver.warm_start
        real_mat = osqp_session._CompiledSolver.update_data_mat
        real_setup = osqp.OSQP.setup

        def warm_start(solver, x):
            self.counts['warm_start'] += 1
            real_warm(solver, x)

        def update_data_mat(solver, P_x, P_i, A_x, A_i):   # noqa: N803 (OSQP's names)
            self.counts['new P' if P_x is not None else 'same P'] += 1
            real_mat(solver, P_x, P_i, A_x, A_i)

        def setup(wrapper, *args, **kwargs):
            self.counts['setup'] += 1
            real_setup(wrapper, *args, **kwargs)

        monkeypatch.setattr(osqp_session._CompiledSolver, 'warm_start', warm_start)
        monkeypatch.setattr(osqp_session._CompiledSolver, 'update_data_mat', update_data_mat)
        monkeypatch.setattr(osqp.OSQP, 'setup', setup)


def assert_same_bits(first, second):
    assert len(first) == len(second)
    for one, other in zip(first, second):
        assert one[-1] == other[-1]                      # status
        for a, b in zip(one[:-1], other[:-1]):
            np.testing.assert_array_equal(a, b)


def uses_shortcut(qp) -> bool:
    return qp.session._solver._inner is not None


def test_the_public_wrapper_gives_the_answers_of_the_compiled_shortcut(monkeypatch):
    qp = follower_qp()
    shortcut = follower_sequence(qp)
    assert uses_shortcut(qp)
    blocks_qp, shortcut_blocks = side_by_side_sequence()
    assert uses_shortcut(blocks_qp)

    monkeypatch.setattr(osqp_session, '_compiled', lambda wrapper: None)
    calls = Calls(monkeypatch)
    qp = follower_qp()
    wrapper = follower_sequence(qp)
    assert not uses_shortcut(qp)
    # the sequence went through every path of the wrapper: updates with and without a new
    # P, and warm starts
    assert calls.counts['setup'] == 1 and calls.counts['warm_start'] >= 1
    assert calls.counts['new P'] >= 1 and calls.counts['same P'] >= 1
    assert_same_bits(shortcut, wrapper)
    blocks_qp, wrapper_blocks = side_by_side_sequence()
    assert not uses_shortcut(blocks_qp)
    assert_same_bits(shortcut_blocks, wrapper_blocks)


@pytest.mark.parametrize('shortcut', [True, False])
def test_a_failed_solve_sets_osqp_up_afresh(monkeypatch, shortcut):
    if not shortcut:
        monkeypatch.setattr(osqp_session, '_compiled', lambda wrapper: None)
    calls = Calls(monkeypatch)
    qp = follower_qp()
    lin = straight_line_guess(X0, GOAL, N, DT)
    first = qp.solve(X0, GOAL, lin.states, lin.controls, others(), WALLS, budget=60.0,
                     budget_lin=lin.states)
    assert first.status == 'solved' and calls.counts['setup'] == 1
    # c >= 0, so a hard budget below zero cannot be met
    failed = qp.solve(X0, GOAL, first.states, first.controls, others(), WALLS, budget=-1.0,
                      budget_lin=first.states, budget_multiplier=2.0)
    assert failed.status == 'primal infeasible'
    # the walls are hard at first: the retry with their slack free sets up afresh, and
    # fails too (the budget, not a wall, is what cannot hold)
    assert calls.counts['setup'] == 2 and not qp.session.ready
    again = qp.solve(X0, GOAL, first.states, first.controls, others(), WALLS, budget=60.0,
                     budget_lin=first.states, budget_multiplier=2.0)
    assert calls.counts['setup'] == 3 and qp.session.ready
    # the answer of a new QP solving the same data cold: nothing of the failure is left
    cold = follower_qp().solve(X0, GOAL, first.states, first.controls, others(), WALLS,
                               budget=60.0, budget_lin=first.states, budget_multiplier=2.0)
    assert calls.counts['setup'] == 4
    assert_same_bits([record(again)], [record(cold)])


def test_a_ctrl_c_that_osqp_caught_is_handed_on(monkeypatch):
    qp = follower_qp()
    lin = straight_line_guess(X0, GOAL, N, DT)
    qp.solve(X0, GOAL, lin.states, lin.controls, others(), WALLS, budget=60.0,
             budget_lin=lin.states)
    solver = qp.session._solver
    # OSQP's report after its SIGINT handler took the signal during a solve
    monkeypatch.setattr(type(solver), 'info', property(
        lambda _self: SimpleNamespace(status='interrupted', iter=3, run_time=1e-4)))
    handed_on = []
    monkeypatch.setattr(signal, 'raise_signal', handed_on.append)
    sol = qp.solve(X0, GOAL, lin.states, lin.controls, others(), WALLS, budget=60.0,
                   budget_lin=lin.states)
    assert handed_on == [signal.SIGINT]
    assert sol.status == 'interrupted' and not qp.session.ready


@pytest.mark.parametrize('trust_weight', [0.0, AgentCost().trust_weight])
def test_osqp_equilibrates_only_the_qps_without_a_trust_region(trust_weight):
    """The QPs of OC and vIBR (no trust region) keep OSQP's equilibration; others go without."""
    qp = TrajectoryQP(QPShape(N, 2, 1, True), AgentCost(trust_weight=trust_weight), Limits(),
                      DT, SolverSettings(), 1e4)
    qp.solve(X0, GOAL, straight_line_guess(X0, GOAL, N, DT).states, np.zeros((N, 2)), others(),
             WALLS, budget=60.0, budget_lin=straight_line_guess(X0, GOAL, N, DT).states)
    expected = osqp_session.OSQP_SCALING_WITHOUT_TRUST_REGION if trust_weight == 0.0 else \
        osqp_session.OSQP_SCALING
    assert qp.session.scaling == expected
    assert qp.session._solver._wrapper.settings.scaling == expected       # as OSQP holds it
