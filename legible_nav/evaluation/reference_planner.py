"""
The modelling-language reference planner, for the benchmark and the tests.

The same IBR schedule as ``planner.Planner`` (the same ``IBRSolver``, straight-line guesses,
ideal problems, K follower rounds, budgets, planning frame), with every subproblem written in
CVXPY and solved by ECOS, the paper's solver. It is what a careful modelling-language user
would write: each problem shape is a CVXPY problem with ``Parameter`` s, compiled once (DPP)
and re-solved with new parameter values, and the inconvenience budget is the exact convex
quadratic constraint c(tau) <= (1 + rho) c(ideal) (a QCQP, which ECOS solves as an SOCP)
instead of this package's SQP on a linearised row.

CVXPY and ECOS are test-and-benchmark dependencies only (extra ``reference``); they are
imported when a reference problem is first built, never at import time.
"""

from __future__ import annotations

import time
from typing import Any

from legible_nav.core import dynamics
from legible_nav.core.datatypes import Observation, QPStat
from legible_nav.core.ibr import IBRSolver
from legible_nav.core.inconvenience import goal_vector
from legible_nav.core.params import AgentCost, Limits, PlannerParams, SolverSettings
from legible_nav.core.planner import Planner
from legible_nav.core.scp import SCPAgent, SolveLog, Trajectory
import numpy as np


DEFAULT_SOLVER = 'ECOS'
# Statuses CVXPY reports for a usable answer.
_OK = ('optimal', 'optimal_inaccurate')
# Exact penalty of the budget slack in the soft variant (as qp.BUDGET_SLACK_PENALTY): used
# only when the hard budget is infeasible at a linearisation.
SOFT_BUDGET_PENALTY = 1e4

# Compiled problems are shared by every optimiser with the same cost and shape, so a new
# episode (a new planner, or reset()) never compiles again.
_COMPILED: dict[tuple, '_ReferenceProblem'] = {}


def _cvxpy() -> Any:
    try:
        import cvxpy
    except ImportError as err:      # pragma: no cover - depends on the installation
        raise ImportError('the reference planner needs CVXPY and ECOS: pip install '
                          "'legible_nav[reference]' (cvxpy, ecos)") from err
    return cvxpy


class _ReferenceProblem:
    """One CVXPY problem (ideal or follower) of one shape, with its Parameters."""

    def __init__(self, cost: AgentCost, limits: Limits, horizon: int, dt: float,
                 n_others: int, n_walls: int, budget: bool, soft_budget: bool,
                 wall_slack_weight: float) -> None:
        # Variables, Parameters, rows and terms are made in one fixed order: the compiled
        # problem, and so ECOS's answers, depend on it.
        cp = _cvxpy()
        n_steps = horizon
        self.N, self.M, self.W, self.dt = n_steps, n_others, n_walls, dt
        self.cost, self.limits = cost, limits
        self.budget = budget
        self.X = cp.Variable((n_steps + 1, 4), name='x')
        self.U = cp.Variable((n_steps, 2), name='u')
        self.par: dict[str, Any] = {}
        self._step_parameters(cp)
        cons = self._dynamics_and_limits(cp)
        objective = self._tracking_objective(cp)
        self.E = None
        if n_others:
            objective = self._collision_rows(cp, cons, objective)
        if n_walls:
            objective = self._wall_rows(cp, cons, objective, wall_slack_weight)
        if budget:
            objective = self._budget_row(cp, cons, objective, soft_budget)
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        if not self.problem.is_dpp():      # pragma: no cover - a modelling error
            raise AssertionError('reference problem is not DPP: it would recompile per solve')
        self.compiled = False

    def _param(self, cp: Any, name: str, shape: tuple[int, ...] | tuple = ()) -> Any:
        self.par[name] = cp.Parameter(shape, name=name)
        return self.par[name]

    def _step_parameters(self, cp: Any) -> None:
        """Make the Parameters every problem has: x0, goal, linearisation, speed bounds."""
        n_steps = self.N
        self._param(cp, 'x0', (4,))
        self._param(cp, 'goal', (2,))
        self._param(cp, 'lin_x', (n_steps, 4))       # trust-region centre x_1..x_N
        self._param(cp, 'lin_u', (n_steps, 2))
        for k in ('a02', 'a03', 'a12', 'a13', 'b00', 'b01', 'b10', 'b11', 'cx', 'cy'):
            self._param(cp, k, (n_steps,))
        self._param(cp, 'v_lo', (n_steps,))
        self._param(cp, 'v_hi', (n_steps,))

    def _dynamics_and_limits(self, cp: Any) -> list[Any]:
        """Return the rows of the initial state, the dynamics, the control box, the speeds."""
        dt, limits, X, U, par = self.dt, self.limits, self.X, self.U, self.par
        now, nxt = X[:-1], X[1:]
        return [
            X[0] == par['x0'],
            # The linearised DEU: theta and v rows are exact, the position rows carry the
            # Jacobian entries as Parameters (param * variable keeps the problem DPP).
            nxt[:, 0] == now[:, 0] + cp.multiply(par['a02'], now[:, 2])
            + cp.multiply(par['a03'], now[:, 3]) + cp.multiply(par['b00'], U[:, 0])
            + cp.multiply(par['b01'], U[:, 1]) + par['cx'],
            nxt[:, 1] == now[:, 1] + cp.multiply(par['a12'], now[:, 2])
            + cp.multiply(par['a13'], now[:, 3]) + cp.multiply(par['b10'], U[:, 0])
            + cp.multiply(par['b11'], U[:, 1]) + par['cy'],
            nxt[:, 2] == now[:, 2] + dt * U[:, 0],
            nxt[:, 3] == now[:, 3] + dt * U[:, 1],
            cp.abs(U[:, 0]) <= limits.omega_max,
            cp.abs(U[:, 1]) <= limits.accel_max,
            nxt[:, 3] >= par['v_lo'],
            nxt[:, 3] <= par['v_hi'],
        ]

    def _tracking_objective(self, cp: Any) -> Any:
        """Return the control, goal and trust-region terms of the objective."""
        cost, n_steps, X, U, par = self.cost, self.N, self.X, self.U, self.par
        goal = par['goal']
        mark = cost.markup ** np.arange(1, n_steps + 1)
        objective = (cp.sum(cp.multiply(mark * cost.control_weights[0], cp.square(U[:, 0])))
                     + cp.sum(cp.multiply(mark * cost.control_weights[1], cp.square(U[:, 1])))
                     + cost.goal_weights[0] * cp.square(X[n_steps, 0] - goal[0])
                     + cost.goal_weights[1] * cp.square(X[n_steps, 1] - goal[1]))
        if cost.trust_weight > 0:
            objective = objective + cost.trust_weight * (cp.sum_squares(X[1:] - par['lin_x'])
                                                         + cp.sum_squares(U - par['lin_u']))
        return objective

    def _collision_rows(self, cp: Any, cons: list[Any], objective: Any) -> Any:
        """Append the linearised collision rows to ``cons``; return objective + their slack."""
        cost, n_others, n_steps, nxt = self.cost, self.M, self.N, self.X[1:]
        E = cp.Variable((n_others, n_steps), name='collision_slack', nonneg=True)
        gx = self._param(cp, 'col_gx', (n_others, n_steps))
        gy = self._param(cp, 'col_gy', (n_others, n_steps))
        h = self._param(cp, 'col_h', (n_others, n_steps))
        disc = cost.slack_weight * cost.slack_discount ** np.arange(1, n_steps + 1)
        for m in range(n_others):
            cons.append(cp.multiply(gx[m], nxt[:, 0]) + cp.multiply(gy[m], nxt[:, 1])
                        + E[m] >= h[m])
            objective = objective + cp.sum(cp.multiply(disc, cp.square(E[m])))
        self.E = E
        return objective

    def _wall_rows(self, cp: Any, cons: list[Any], objective: Any,
                   wall_slack_weight: float) -> Any:
        """Append the wall rows to ``cons``; return objective + their slack cost."""
        n_walls, nxt = self.W, self.X[1:]
        S = cp.Variable((n_walls, self.N), name='wall_slack', nonneg=True)
        wn = self._param(cp, 'wall_n', (n_walls, 2))
        wb = self._param(cp, 'wall_b', (n_walls,))
        for w in range(n_walls):
            cons.append(wn[w, 0] * nxt[:, 0] + wn[w, 1] * nxt[:, 1] + S[w] >= wb[w])
        return objective + wall_slack_weight * (cp.sum(S) + cp.sum_squares(S))

    def _budget_row(self, cp: Any, cons: list[Any], objective: Any, soft_budget: bool) -> Any:
        """Append the exact budget row c(tau) <= bound (+ slack if soft); return the objective."""
        n_steps, X = self.N, self.X
        now, nxt = X[:-1], X[1:]
        w1, w2, w3 = self.cost.inconvenience_weights
        g4 = self._param(cp, 'goal4', (4,))
        bound = self._param(cp, 'budget', ())
        c_expr = (w1 * cp.sum_squares(nxt[:, :2] - now[:, :2])
                  + w2 * cp.sum_squares(X[1:n_steps, 3] - X[:n_steps - 1, 3])
                  + w3 * cp.sum_squares(X[n_steps] - g4))
        if soft_budget:
            slack = cp.Variable(nonneg=True, name='budget_slack')
            cons.append(c_expr <= bound + slack)
            return objective + SOFT_BUDGET_PENALTY * slack
        cons.append(c_expr <= bound)
        return objective

    def solve(self, solver: str, x0: np.ndarray, goal: np.ndarray, lin: Trajectory,
              others: np.ndarray, walls: np.ndarray, budget: float | None,
              radii: np.ndarray | None = None
              ) -> tuple[str, np.ndarray, np.ndarray, float, float, int]:
        """
        Set the Parameters for this linearisation and solve; radii (M,) per other agent.

        Returns (status, states, controls, max slack, solver ms, iterations).
        """
        n_steps, p = self.N, self.par
        states, controls = lin.states, lin.controls
        f_next, a_mat, b_mat = dynamics.linearize(states[:-1], controls, self.dt)
        # c_t = f(xbar_t, ubar_t) - A_t xbar_t - B_t ubar_t for the position rows
        c = f_next - np.einsum('tij,tj->ti', a_mat, states[:-1]) \
            - np.einsum('tij,tj->ti', b_mat, controls)
        p['x0'].value = np.asarray(x0, float)
        p['goal'].value = np.asarray(goal[:2], float)
        p['lin_x'].value = states[1:]
        p['lin_u'].value = controls
        for name, (i, j) in (('a02', (0, 2)), ('a03', (0, 3)), ('a12', (1, 2)),
                             ('a13', (1, 3))):
            p[name].value = a_mat[:, i, j]
        for name, (i, j) in (('b00', (0, 0)), ('b01', (0, 1)), ('b10', (1, 0)),
                             ('b11', (1, 1))):
            p[name].value = b_mat[:, i, j]
        p['cx'].value = c[:, 0]
        p['cy'].value = c[:, 1]
        lim = self.limits
        reach = lim.accel_max * self.dt * np.arange(1, n_steps + 1)
        v0 = float(x0[3])
        # The same loosening as the package's QP: a measured speed outside the limits never
        # makes the problem infeasible.
        p['v_lo'].value = np.minimum(lim.v_min, v0 + reach)
        p['v_hi'].value = np.maximum(lim.v_max, v0 - reach)
        if self.M:
            r2 = self.cost.collision_radius ** 2 if radii is None else \
                (np.asarray(radii, float) ** 2)[:, None]
            oth = others[:, 1:, :]
            diff = states[None, 1:, :2] - oth
            close = np.hypot(diff[..., 0], diff[..., 1]) < 1e-6
            if close.any():      # p_bar = p_j: linearise 1 mm to the agent's left
                th = states[1:, 2]
                left = np.stack([-np.sin(th), np.cos(th)], -1) * 1e-3
                diff = np.where(close[..., None], left[None], diff)
            p['col_gx'].value = 2 * diff[..., 0]
            p['col_gy'].value = 2 * diff[..., 1]
            p['col_h'].value = r2 + np.sum(diff * diff, -1) + 2 * np.sum(diff * oth, -1)
        if self.W:
            p['wall_n'].value = walls[:, :2]
            p['wall_b'].value = walls[:, 2]
        if self.budget:
            p['goal4'].value = goal_vector(goal)
            p['budget'].value = float(budget)
        cp = _cvxpy()
        try:
            self.problem.solve(solver=solver)
        except cp.error.SolverError:
            return 'solver_error', states, controls, 0.0, 0.0, 0
        self.compiled = True
        stats = self.problem.solver_stats
        solve_ms = 1e3 * float(stats.solve_time or 0.0)
        iters = int(stats.num_iters or 0)
        status = self.problem.status
        if status not in _OK or self.X.value is None:
            return status, states, controls, 0.0, solve_ms, iters
        slack = float(np.max(self.E.value, initial=0.0)) if self.E is not None else 0.0
        out = np.array(self.X.value)
        out[0] = x0
        return status, out, np.array(self.U.value), slack, solve_ms, iters


def _straight_walls_only(walls: np.ndarray) -> None:
    """Refuse rows per step: the reference reproduces the paper's straight walls only."""
    if walls.ndim != 2:
        raise ValueError("the reference planner reproduces the paper's problems: straight "
                         'walls only, no static obstacle points or polygons')


class ReferenceAgentOptimizer(SCPAgent):
    """Drop-in for ``scp.AgentOptimizer``: the same problems, in CVXPY, solved by ECOS."""

    def __init__(self, name: str, cost: AgentCost, limits: Limits, horizon: int, dt: float,
                 settings: SolverSettings, wall_slack_weight: float,
                 solver: str = DEFAULT_SOLVER) -> None:
        # (its budget_multiplier is interface parity: the QCQP needs no estimate; ECOS has
        # no warm start and compiled problems are kept, so reset forgets nothing else)
        if cost.slack_penalty or cost.tangent_overlaps:
            raise ValueError("the reference planner reproduces the paper's problems: no "
                             "slack_penalty, no tangent_overlaps (the safety layer's)")
        super().__init__(name, cost, limits, horizon, dt, settings, wall_slack_weight)
        self.solver = solver

    def problem(self, kind: str, n_others: int, n_walls: int, budget: bool,
                soft_budget: bool = False) -> _ReferenceProblem:
        """Return the compiled problem of this shape (built on first use)."""
        key = (kind, self.cost, self.limits, self.horizon, self.dt, n_others, n_walls,
               budget, soft_budget, self.wall_slack_weight)
        prob = _COMPILED.get(key)
        if prob is None:
            prob = _ReferenceProblem(self.cost, self.limits, self.horizon, self.dt, n_others,
                                     n_walls, budget, soft_budget, self.wall_slack_weight)
            _COMPILED[key] = prob
        return prob

    def _log(self, log: SolveLog | None, kind: str, status: str, iters: int,
             solve_ms: float) -> None:
        if log is not None:
            ok = 'solved' if status in _OK else status
            log.stats.append(QPStat(self.name, kind, ok, iters, solve_ms))

    def _ideal_iteration(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                         lin: Trajectory, log: SolveLog | None) -> Trajectory | None:
        _straight_walls_only(walls)
        prob = self.problem('ideal', 0, len(walls), False)
        status, states, controls, _, ms, its = prob.solve(
            self.solver, x0, goal, lin, np.zeros((0, self.horizon + 1, 2)), walls, None)
        self._log(log, 'ideal', status, its, ms)
        return Trajectory(states, controls) if status in _OK else None

    def _follower_iteration(self, x0: np.ndarray, goal: np.ndarray, walls: np.ndarray,
                            others: np.ndarray, lin: Trajectory, budget: float | None,
                            log: SolveLog | None, radii: np.ndarray) -> Trajectory | None:
        """Paper Problem 2 (the budget exact) against the others' fixed plans."""
        _straight_walls_only(walls)
        prob = self.problem('follower', len(others), len(walls), budget is not None)
        status, states, controls, slack, ms, its = prob.solve(
            self.solver, x0, goal, lin, others, walls, budget, radii)
        self._log(log, 'follower', status, its, ms)
        if status not in _OK and budget is not None:
            # as the package: a budget the linearised problem cannot meet turns soft
            prob = self.problem('follower', len(others), len(walls), True, True)
            status, states, controls, slack, ms, its = prob.solve(
                self.solver, x0, goal, lin, others, walls, budget, radii)
            self._log(log, 'follower', status, its, ms)
        return Trajectory(states, controls, max_slack=slack) if status in _OK else None


class ReferenceIBRSolver(IBRSolver):
    """``IBRSolver`` whose agents solve their problems with CVXPY + ECOS."""

    def __init__(self, params: PlannerParams, name: str = 'robot',
                 solver: str = DEFAULT_SOLVER) -> None:
        self.solver = solver         # before IBRSolver.__init__ builds the ego optimiser
        super().__init__(params, name)

    def _optimizer(self, name: str, cost: AgentCost) -> ReferenceAgentOptimizer:
        p = self.params
        return ReferenceAgentOptimizer(name, cost, p.limits, p.horizon, p.dt, p.solver,
                                       p.wall_slack_weight, solver=self.solver)

    def _side_by_side_ideals(self) -> None:
        """One CVXPY problem per agent: the ideal problems are solved one at a time."""
        return None


class ReferencePlanner(Planner):
    """``Planner`` with every subproblem solved by CVXPY + ECOS (see the module docstring)."""

    def __init__(self, params: PlannerParams | None = None, name: str = 'robot',
                 solver: str = DEFAULT_SOLVER) -> None:
        super().__init__(params, name)
        self.ibr = ReferenceIBRSolver(self.params, name, solver)

    def warm_up(self, obs: Observation) -> float:
        """
        Compile every problem a step from ``obs`` needs (one plan, then reset).

        Return the seconds it took. Compilation happens once per problem shape and cost.
        """
        tic = time.perf_counter()
        self.plan(obs)
        self.reset()
        return time.perf_counter() - tic
