"""
One agent's trajectory QP with a fixed sparsity pattern, solved by OSQP.

The QP is the linearisation of paper Problem 2 (follower) or 3 (ideal) about a previous
iterate. Its pattern depends only on the *shape* (horizon N, number of other agents M, walls W,
budget on or off; ``qp_layout``); it is built once per shape and every later solve only
writes new values, group by group, straight into OSQP's CSC arrays, warm-started from the
previous solution of the same instance (``osqp_session``).

Decision vector z = [x_1..x_N (4N), collision slack (M N), wall slack (W N, only in a soft
twin: wall rows are hard), budget slack (1 if budget)]. x_0 is the measured state: a
constant, never constrained (docs/algorithm.md §1, deviation from the reference). The
controls are not decision variables: heading and speed integrate them exactly
(theta_{t+1} = theta_t + dt omega_t, v_{t+1} = v_t + dt a_t), so u_t = (x_{t+1} - x_t)[theta,
v] / dt is substituted into the cost, the control box and the position dynamics. The QP is
the same problem with 2N fewer variables and 2N fewer rows; OSQP needs fewer and cheaper
iterations on it (docs/performance.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Sequence

from legible_nav.core import dynamics
from legible_nav.core.inconvenience import convenience_hessian
from legible_nav.core.osqp_session import OSQP_INF, OSQPAnswer, OSQPSession
from legible_nav.core.params import AgentCost, Limits, SolverSettings
from legible_nav.core.qp_layout import (constant_constraint_values, constraint_entries,
                                        cost_entries, CSCPattern, dynamics_row_mix, Entries,
                                        QPLayout, QPShape, ValuePositions)
import numpy as np


# The exact penalty on budget slack when the budget is soft: larger than any budget
# multiplier seen in practice, so the slack is zero whenever the budget can be met. The
# budget is hard (slack fixed at 0) unless a hard solve fails: a linear cost this large
# dominates OSQP's cost scaling and makes every solve several times slower, even when the
# budget is inactive (docs/performance.md).
BUDGET_SLACK_PENALTY = 1e4
# The curvature of the wall slack's cost (its penalty is the linear wall_slack_weight): it
# splits a violation between contradictory walls evenly. Only the soft twin of a QP has the
# slack, so it never weighs in OSQP's scaling of an ordinary solve.
WALL_SLACK_CURVATURE = 1e3
# The failures a hard wall row can cause (not a Ctrl-C, not non-finite data).
WALLS_MAY_NOT_HOLD = ('primal infeasible', 'primal infeasible inaccurate',
                      'maximum iterations reached')
_NO_OTHERS = np.zeros((0, 0, 2))


@dataclass
class QPSolution:
    """States, controls and slacks of one solve, with OSQP's report."""

    states: np.ndarray        # (N+1, 4), row 0 = x_0
    controls: np.ndarray      # (N, 2)
    collision_slack: np.ndarray   # (M, N)
    wall_slack: np.ndarray        # (W, N)
    budget_slack: float
    budget_dual: float
    status: str
    iterations: int
    solve_ms: float


class TrajectoryQP:
    """
    The QP of one agent, or of independent agents side by side, for one shape.

    ``solve`` takes one agent's linearisation. With ``shape.blocks`` = B > 1 the QP holds B
    independent problems (each agent's own cost; no other agents, no budget) as one
    block-diagonal QP, and ``solve_blocks`` takes one linearisation per block: one OSQP call
    and one pass of numpy over all of them instead of B (docs/performance.md).
    """

    def __init__(self, shape: QPShape, cost: AgentCost | Sequence[AgentCost], limits: Limits,
                 dt: float, settings: SolverSettings, wall_slack_weight: float) -> None:
        costs = [cost] if isinstance(cost, AgentCost) else list(cost)
        if len(costs) != shape.blocks or shape.blocks < 1:
            raise ValueError(f'{shape.blocks} blocks need as many costs, got {len(costs)}')
        if shape.blocks > 1 and (shape.n_others or shape.budget):
            raise ValueError('blocks side by side are independent problems: no other agents, '
                             'no budget')
        self.shape, self.costs, self.cost = shape, costs, costs[0]
        self.limits, self.dt = limits, dt
        self.N, self.M, self.W, self.B = shape.horizon, shape.n_others, shape.n_walls, shape.blocks
        self.layout = layout = QPLayout.of(shape, self.cost.slack_weight,
                                           self.cost.slack_penalty)
        self.n1, self.m1 = layout.variables.count, layout.rows.count    # one block
        self.n, self.m = self.B * self.n1, self.B * self.m1
        self.a_pattern = CSCPattern.stacked(constraint_entries(layout), (self.m1, self.n1),
                                            self.B)
        self.p_pattern = CSCPattern.stacked(cost_entries(layout), (self.n1, self.n1), self.B)
        self.positions = ValuePositions.of(layout, self.a_pattern)
        self._build_cost_values(wall_slack_weight)
        self.wall_slack_weight = wall_slack_weight
        lo, hi, q, self.u_step = _constant_bounds(layout, limits, dt, wall_slack_weight,
                                                  self.cost.slack_penalty)
        a_values = constant_constraint_values(self.a_pattern.entries)[self.a_pattern.perm]
        # q, l, u and the A values live in one buffer, so one sum checks them all for
        # NaN/inf before they reach OSQP (with every bound at most +-OSQP_INF, the sum of
        # finite data stays finite). The A values end in a dump slot (ValuePositions).
        self._buffer = np.concatenate([np.tile(v, self.B) for v in (q, lo, hi, a_values)]
                                      + [[0.0]])
        self.q, self.lo, self.hi, self.ax_work = np.split(
            self._buffer, np.cumsum([self.n, self.m, self.m]))
        self.ax = self.ax_work[:self.positions.dump]
        # the same vectors by block (views)
        self.q2, self.lo2, self.hi2 = (v.reshape(self.B, -1) for v in (self.q, self.lo, self.hi))
        self.linearization = dynamics.LinearizationOperator(dynamics_row_mix(dt), dt)
        self.reach = limits.accel_max * dt * np.arange(1, self.N + 1)
        self.u_max = np.array([limits.omega_max, limits.accel_max])
        self._collision_coef = np.empty((self.M, self.N, 3))      # (reused by every solve)
        self.session = OSQPSession(settings, self.p_pattern, self.a_pattern,
                                   equilibrate=min(c.trust_weight for c in costs) <= 0.0)
        self._budget_scale = 1.0
        self._last_lam = 0.0
        self._bounds_x0 = b''
        # warm start bookkeeping: the last linearisation point, answer and OSQP primal
        self._last_lin: np.ndarray | None = None
        self._last_states: np.ndarray | None = None
        self._last_z: np.ndarray | None = None
        # the same QP with wall slack, for when the hard wall rows cannot all hold
        self._soft_twin: TrajectoryQP | None = None

    def _build_cost_values(self, wall_slack_weight: float) -> None:
        """Cost values that never change for these agents and shape: P, q's factors."""
        entries, perm = self.p_pattern.entries, self.p_pattern.perm
        values = [_cost_values(self.layout, entries, c, self.dt, wall_slack_weight)
                  for c in self.costs]
        self.px_base = np.concatenate([p[perm] for p, _ in values])
        self.q_s0 = np.array([q_s0 for _, q_s0 in values])              # (B, 2)
        # per-block factors of the linear cost: trust region and goal (B, ...)
        beta = np.array([c.trust_weight for c in self.costs])
        self.q_trust = (-2.0 * beta)[:, None, None]
        self.q_trust_ctl = (-2.0 * beta / self.dt)[:, None, None]
        self.q_goal = np.array([[2.0 * c.goal_weights[0], 2.0 * c.goal_weights[1]]
                                for c in self.costs])
        p_hess = np.zeros(entries.count)
        if self.shape.budget:
            # The one Hessian of c (over x_0..x_N: x_0 enters the budget's gradient); its
            # part over x_1..x_N gives P's entries and the SQP term (the states come first).
            self.hess_full = convenience_hessian(self.N, self.cost.inconvenience_weights)
            self.hess_dense = np.ascontiguousarray(self.hess_full[4:, 4:])
            p_hess = entries.values_of(self.hess_dense)
        self.px_hess = p_hess[perm]

    # ------------------------------------------------------------------- solve
    def solve(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
              lin_controls: np.ndarray, others: np.ndarray, walls: np.ndarray,
              budget: float | None = None, budget_lin: np.ndarray | None = None,
              budget_multiplier: float = 0.0, soft_budget: bool = False,
              radii: np.ndarray | None = None) -> QPSolution:
        """
        Solve the QP (of one block) linearised about (lin_states, lin_controls).

        x0 (4,): measured state. goal (3,): [gx, gy, heading]. lin_states (N+1, 4) with row 0
        equal to x0; lin_controls (N, 2). others (M, N+1, 2): the other agents' planned
        positions. walls (W, 3) or per step (W, N, 3): rows [nx, ny, b] meaning n . p >= b.
        budget: the bound on
        the convenience c; budget_lin (N+1, 4): the states the budget row is linearised at;
        budget_multiplier: the current estimate of its Lagrange multiplier (SQP Hessian term).
        soft_budget: let the budget slack (exact penalty BUDGET_SLACK_PENALTY) take up a
        budget that cannot be met; else the budget row is a hard constraint. radii (M,): the
        collision radius against each other agent (None: the cost's for all).

        The returned plan satisfies the linearised dynamics and the control box exactly (to
        rounding), whatever OSQP's tolerance: its controls are OSQP's, clipped to the box (and
        to the speed bounds' reach), and its states their exact linear rollout.
        """
        if self.B != 1:
            raise ValueError(f'a QP of {self.B} blocks is solved by solve_blocks')
        return self._solve(x0[None], goal[None], lin_states[None], lin_controls[None], others,
                           walls[None], budget, budget_lin, budget_multiplier, soft_budget,
                           lin_states, True, radii)[2][0]

    def solve_blocks(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
                     lin_controls: np.ndarray, walls: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        """
        Solve the B independent problems side by side, one linearisation each.

        As ``solve``, with a leading block axis: x0 (B, 4), goal (B, 3), lin_states
        (B, N+1, 4), lin_controls (B, N, 2), walls (B, W, 3) or (B, W, N, 3). Returns the states
        (B, N+1, 4) and controls (B, N, 2) of all blocks and each block's solution (views
        of those; status and OSQP's counts are the QP's). Passing the returned states back
        as lin_states linearises at this QP's own answer (its warm start is kept).
        """
        return self._solve(x0, goal, lin_states, lin_controls, _NO_OTHERS, walls, None, None,
                           0.0, False, lin_states, False)

    def _solve(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
               lin_controls: np.ndarray, others: np.ndarray, walls: np.ndarray,
               budget: float | None, budget_lin: np.ndarray | None, budget_multiplier: float,
               soft_budget: bool, lin_key: np.ndarray, single: bool,
               radii: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        """Solve with block-axis data; ``lin_key`` is the caller's linearisation object."""
        lam = float(budget_multiplier) if self.shape.budget else 0.0
        position_steps = self._write_dynamics(lin_states, lin_controls)
        self._write_step0_bounds(x0)
        if self.M:                        # one block (checked in __init__)
            self._write_collision(lin_states[0], others, radii)
        if self.W:
            self._write_walls(walls)
        self._write_linear_cost(goal, lin_states, lin_controls)
        if self.shape.budget:             # one block (checked in __init__)
            assert budget is not None and budget_lin is not None
            self._write_budget(goal[0], budget, budget_lin, lam, soft_budget)
        px = self.px_base + lam * self.px_hess if lam > 0 else self.px_base
        # NaN/inf must never reach OSQP: it rejects such an update but keeps a broken KKT
        # factorisation that fails every later solve. A sum is finite iff every entry is.
        if not math.isfinite(float(self._buffer.sum()) + lam):
            return _refused(self.layout, x0, 'non-finite problem data')
        answer = self._run_osqp(px, lam, lin_states, lin_key)
        if self.W and not self.shape.soft_walls and answer.status in WALLS_MAY_NOT_HOLD:
            # The wall and obstacle rows are hard, with no slack variables: a slack's penalty
            # would dominate OSQP's cost scaling, and its W N variables and rows would cost
            # every solve (docs/performance.md). Only when the rows cannot all hold does
            # the soft twin let slack take up the excess (exact penalty).
            twin = self._soft()
            twin.session.stop_at = self.session.stop_at
            result = twin.\
                _solve(x0, goal, lin_states, lin_controls, others, walls, budget, budget_lin,
                       budget_multiplier, soft_budget, lin_key, single, radii)
            for sol in result[2]:
                sol.iterations += answer.iterations
                sol.solve_ms += answer.solve_ms
        else:
            result = self._unpack(answer, x0, position_steps)
        self._last_states = result[2][0].states if single else result[0]
        return result

    def _soft(self) -> TrajectoryQP:
        """Return the soft twin: this QP with a slack on every wall row (built once)."""
        if self._soft_twin is None:
            self._soft_twin = TrajectoryQP(
                dataclasses.replace(self.shape, soft_walls=True), self.costs, self.limits,
                self.dt, self.session.settings, self.wall_slack_weight)
        return self._soft_twin

    # --------------------------------------------------------- value writers
    def _write_dynamics(self, lin_states: np.ndarray, lin_controls: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """
        Write the position dynamics rows: their A coefficients and right-hand sides.

        Row p_{t+1} - p_t - (derivatives) . (x_t, u_t) = c_t, with the controls written as
        heading / speed differences (module docstring); at step 0, x_0 = xbar_0 is a
        constant, so p_0 and its heading and speed terms move to the right-hand side.
        Return the derivatives and right-hand sides of the position steps (the exact plan's
        rollout reads them).
        """
        n_steps = self.N
        lin_flat = lin_states[:, :-1].reshape(-1, 4)        # (B N, 4): a view for one block
        ctl_flat = lin_controls.reshape(-1, 2)
        # one product gives the row coefficients (theta_t, v_t, theta_{t+1}, v_{t+1}), the
        # derivatives (i dz, dz/dv, dz/domega, dz/da) of the position step and dz, per step
        mixed = dynamics.linearize_mixed(lin_flat[:, 2], lin_flat[:, 3], ctl_flat[:, 0],
                                         ctl_flat[:, 1], self.linearization)
        coef, deriv = mixed[:, :4], mixed[:, 4:8]
        self.ax_work[self.positions.dynamics] = coef.view(float)
        # c_t = f - A xbar - B ubar (position part): the displacement minus its first-order
        # terms at the linearisation point
        lin4 = np.concatenate((lin_flat[:, 2:], ctl_flat), axis=1)
        rhs = mixed[:, 8] - (deriv * lin4).sum(axis=1)
        lo2, hi2 = self.lo2, self.hi2
        dyn_rows = rhs.view(float).reshape(self.B, 2 * n_steps)
        lo2[:, :2 * n_steps] = dyn_rows
        hi2[:, :2 * n_steps] = dyn_rows
        # (scalar arithmetic: a handful of blocks at most)
        for b, (px0, py0, th0, v0) in enumerate(lin_states[:, 0].tolist()):
            k = b * n_steps
            first = rhs[k] + complex(px0, py0) - coef[k, 0] * th0 - coef[k, 1] * v0
            lo2[b, 0] = hi2[b, 0] = first.real
            lo2[b, 1] = hi2[b, 1] = first.imag
        return deriv, rhs

    def _write_step0_bounds(self, x0: np.ndarray) -> None:
        """
        Write the bounds that depend on x_0's heading and speed (when those changed).

        Step 0's control box is on theta_1 - theta_0 and v_1 - v_0; speed bounds on future
        states, loosened to what the limits can reach from a measured speed outside them
        (so a noisy x_0 never makes the QP infeasible).
        """
        x0_th_v = x0[:, 2:].tobytes()
        if x0_th_v == self._bounds_x0:
            return
        rows, lo2, hi2 = self.layout.rows, self.lo2, self.hi2
        th0, v0 = x0[:, 2], x0[:, 3]
        lo2[:, rows.control_box] = th0 - self.u_step[0]
        hi2[:, rows.control_box] = th0 + self.u_step[0]
        lo2[:, rows.control_box + 1] = v0 - self.u_step[1]
        hi2[:, rows.control_box + 1] = v0 + self.u_step[1]
        lim = self.limits
        lo2[:, rows.speed:rows.collision] = np.minimum(lim.v_min, v0[:, None] + self.reach)
        hi2[:, rows.speed:rows.collision] = np.maximum(lim.v_max, v0[:, None] - self.reach)
        self._bounds_x0 = x0_th_v

    def _write_collision(self, lin_states: np.ndarray, others: np.ndarray,
                         radii: np.ndarray | None) -> None:
        """Write the collision rows (one block) linearised at lin_states (N+1, 4)."""
        r2 = self.cost.collision_radius ** 2 if radii is None else (radii * radii)[:, None]
        oth = others[:, 1:, :]
        diff = lin_states[None, 1:, :2] - oth               # (M, N, 2)
        dist2 = np.einsum('mtk,mtk->mt', diff, diff)
        close = dist2 < 1e-12
        if close.any():
            # Guard p_bar = p_j: linearise at a point 1 mm to the agent's left instead.
            th1 = lin_states[1:, 2]
            left = np.stack([-np.sin(th1), np.cos(th1)], -1) * 1e-3
            diff = np.where(close[..., None], left[None], diff)
            dist2 = np.einsum('mtk,mtk->mt', diff, diff)
        if self.cost.tangent_overlaps:
            diff, dist2 = _tangent_overlaps(diff, dist2, lin_states[1:, 2], r2)
        # Row (m, t): 2 d . p + eps >= g linearised at p_bar = o + d, i.e.
        # r^2 - |d|^2 + 2 d . p_bar = r^2 + |d|^2 + 2 d . o. Each row is divided by
        # max(1, 2 |d|) (an exact rescaling): OSQP equilibrates only at set-up, and rows
        # whose scale changes from solve to solve (|d| from 50 m to 0.5 m) otherwise cost
        # accuracy at a given tolerance (docs/performance.md).
        scale = 1.0 / np.maximum(1.0, 2.0 * np.sqrt(dist2))
        coef = self._collision_coef
        np.multiply(diff, (2.0 * scale)[..., None], out=coef[..., :2])
        coef[..., 2] = scale
        self.ax_work[self.positions.collision] = coef
        rows = self.layout.rows
        self.lo[rows.collision:rows.collision_slack] = (
            (r2 + dist2 + 2.0 * np.einsum('mtk,mtk->mt', diff, oth)) * scale).ravel()

    def _write_walls(self, walls: np.ndarray) -> None:
        """
        Write the wall rows n . p_t + s >= b of every block.

        walls (B, W, 3): the same rows at every step; (B, W, N, 3): rows per step (static
        obstacles, obstacles.py).
        """
        rows = self.layout.rows
        if walls.ndim == 3:
            self.ax_work[self.positions.wall] = walls[:, :, None, :2]
            self.lo2[:, rows.wall:rows.wall_slack] = np.repeat(walls[:, :, 2], self.N, axis=1)
            return
        self.ax_work[self.positions.wall] = walls[..., :2]
        self.lo2[:, rows.wall:rows.wall_slack] = walls[..., 2].reshape(len(walls), -1)

    def _write_linear_cost(self, goal: np.ndarray, lin_states: np.ndarray,
                           lin_controls: np.ndarray) -> None:
        """
        Write the linear cost of the states.

        The trust region's -2 beta xbar on the states and -2 beta ubar . u on the controls
        (u_t = (s_{t+1} - s_t) / dt), step 0's control cost with the measured s_0, the goal.
        """
        qs = self.q2[:, :4 * self.N].reshape(self.B, self.N, 4)
        np.multiply(lin_states[:, 1:], self.q_trust, out=qs)
        ctl = lin_controls * self.q_trust_ctl
        qs[:, :, 2:] += ctl
        qs[:, :-1, 2:] -= ctl[:, 1:]
        qs[:, 0, 2:] += self.q_s0 * lin_states[:, 0, 2:]
        qs[:, -1, :2] -= self.q_goal * goal[:, :2]

    def _write_budget(self, goal: np.ndarray, budget: float, budget_lin: np.ndarray,
                      lam: float, soft_budget: bool) -> None:
        """Write the budget row linearised at budget_lin, and the SQP term lam H (one block)."""
        # c is quadratic in the states: c = x'Hx/2 + b'x + w3 |g|^2 with b = -2 w3 g at
        # x_N, so its value and gradient at budget_lin take one matrix product.
        w3 = self.cost.inconvenience_weights[2]
        x_flat = budget_lin.ravel()
        grad = self.hess_full @ x_flat
        gx, gy, gth = float(goal[0]), float(goal[1]), float(goal[2])
        val = (0.5 * float(x_flat @ grad)
               - 2 * w3 * (gx * x_flat[-4] + gy * x_flat[-3] + gth * x_flat[-2])
               + w3 * (gx * gx + gy * gy + gth * gth))
        grad[-4] -= 2 * w3 * gx
        grad[-3] -= 2 * w3 * gy
        grad[-2] -= 2 * w3 * gth
        # The row grad . x - slack <= bound, divided by max(1, |grad|_inf) (exact, as
        # the collision rows); its dual is scaled back in _unpack.
        inner = grad[4:]
        scale = 1.0 / max(1.0, float(np.abs(inner).max()))
        self._budget_scale = scale
        self.ax_work[self.positions.budget] = grad * scale
        self.ax_work[self.positions.budget_slack] = -scale
        row, slack = self.layout.rows.budget, self.layout.variables.budget_slack
        self.q[slack] = BUDGET_SLACK_PENALTY if soft_budget else 0.0
        self.hi[row + 1] = OSQP_INF if soft_budget else 0.0
        self.hi[row] = (budget - val + float(inner @ x_flat[4:])) * scale
        if lam > 0:
            self.q[:4 * self.N] -= lam * (self.hess_dense @ x_flat[4:])

    # ------------------------------------------------------------ OSQP, answer
    def _run_osqp(self, px: np.ndarray, lam: float, lin_states: np.ndarray,
                  lin_key: np.ndarray) -> OSQPAnswer:
        """Hand the values to OSQP (P only when the multiplier moved) and solve."""
        fresh = self.session.load(px, self.q, self.ax, self.lo, self.hi,
                                  new_px=lam != self._last_lam)
        self._last_lam = lam
        if not fresh and lin_key is not self._last_states and lin_key is not self._last_lin \
                and self._last_z is not None:
            # A new linearisation point that is not this QP's last answer (the first
            # solve of an MPC step, or a plan from another QP): start ADMM there; the
            # trust region keeps the answer near it (docs/performance.md).
            warm = self._last_z.copy()      # (its slack part backs the last answer)
            warm.reshape(self.B, self.n1)[:, :4 * self.N] = lin_states[:, 1:].reshape(
                self.B, 4 * self.N)
            self.session.warm_start(warm)
        self._last_lin = lin_key
        return self.session.solve()

    def _unpack(self, answer: OSQPAnswer, x0: np.ndarray,
                position_steps: tuple[np.ndarray, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        """Return the exact plan of OSQP's answer (a NaN plan if it failed) by block."""
        z = self._last_z = answer.x             # (None: never a warm start)
        if z is None:
            z = np.full(self.n, np.nan)
            states, controls = _nan_plan(x0, self.N)
        else:
            osqp_states = z.reshape(self.B, self.n1)[:, :4 * self.N].reshape(self.B, self.N, 4)
            speeds = slice(self.layout.rows.speed, self.layout.rows.collision)
            states, controls = _exact_plan(x0, osqp_states, *position_steps, self.lo2[:, speeds],
                                           self.hi2[:, speeds], self.u_max, self.dt)
        budget_slack, dual = 0.0, 0.0
        if self.shape.budget:
            budget_slack = float(z[self.layout.variables.budget_slack])
            if answer.y is not None:
                dual = max(float(answer.y[self.layout.rows.budget]) * self._budget_scale, 0.0)
        return states, controls, _solutions(
            self.layout, states, controls, z.reshape(self.B, self.n1), budget_slack, dual,
            answer.status, answer.iterations, answer.solve_ms)


def _refused(layout: QPLayout, x0: np.ndarray, status: str
             ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
    """Return a solve refused before OSQP: NaN plans, the reason as their status."""
    states, controls = _nan_plan(x0, layout.shape.horizon)
    slacks = np.full((len(x0), layout.variables.count), np.nan)
    return states, controls, _solutions(layout, states, controls, slacks, 0.0, 0.0, status,
                                        0, 0.0)


def _nan_plan(x0: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Return states all NaN but x_0 (B, 4), controls all NaN, by block."""
    states = np.full((len(x0), n_steps + 1, 4), np.nan)
    states[:, 0] = x0
    return states, np.full((len(x0), n_steps, 2), np.nan)


def _solutions(layout: QPLayout, states: np.ndarray, controls: np.ndarray, z: np.ndarray,
               budget_slack: float, dual: float, status: str, iterations: int,
               solve_ms: float) -> list[QPSolution]:
    """Return each block's solution (views of states, controls and z (B, n1))."""
    var, shape = layout.variables, layout.shape
    walls = (shape.n_walls, shape.horizon)

    def wall_slack(b: int) -> np.ndarray:
        # (hard walls have no slack: zero)
        if shape.soft_walls:
            return z[b, var.wall_slack:var.budget_slack].reshape(walls)
        return np.zeros(walls)

    return [QPSolution(states=states[b], controls=controls[b],
                       collision_slack=z[b, var.collision_slack:var.wall_slack].reshape(
                           shape.n_others, shape.horizon),
                       wall_slack=wall_slack(b),
                       budget_slack=budget_slack, budget_dual=dual, status=status,
                       iterations=iterations, solve_ms=solve_ms)
            for b in range(len(states))]


def _exact_plan(x0: np.ndarray, osqp_states: np.ndarray, deriv: np.ndarray, rhs: np.ndarray,
                speed_lo: np.ndarray, speed_hi: np.ndarray, u_max: np.ndarray, dt: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """
    Make OSQP's answer exactly feasible, and roll it out (linearised, exactly).

    ADMM meets constraints only to its tolerance; the plan handed on must meet the box
    and the linearised dynamics exactly. The controls are the differences over dt of
    OSQP's headings and speeds (clipped to speed_lo..speed_hi (B, N)), clipped to the box
    +-u_max; theta and v are x_0 plus dt times their cumulative sums; the position
    increments are the linearised displacements (deriv, rhs of the dynamics rows). Block
    axis first: x0 (B, 4), osqp_states (B, N, 4).
    """
    n_blocks, n_steps = osqp_states.shape[:2]
    states = np.empty((n_blocks, n_steps + 1, 4))
    states[:, 0] = x0
    th_v = states[:, :, 2:]
    th_v[:, 1:] = osqp_states[:, :, 2:]
    # The speed rows too were met only to tolerance: speeds into their bounds first.
    # Clipping is 1-Lipschitz and the bounds move by at most accel_max dt per step, so
    # the accelerations between clipped speeds leave the box by tolerance at most.
    v = th_v[:, 1:, 1]
    np.minimum(np.maximum(v, speed_lo, out=v), speed_hi, out=v)
    u = np.subtract(th_v[:, 1:], th_v[:, :-1])
    u *= 1.0 / dt
    if (np.abs(u) > u_max).any():
        # controls into the box; theta and v their exact integrals again (the speeds
        # move by the accumulated clipping: tolerance-sized)
        u = np.minimum(np.maximum(u, -u_max), u_max)
        np.cumsum(u, axis=1, out=th_v[:, 1:])
        th_v[:, 1:] *= dt
        th_v[:, 1:] += x0[:, None, 2:]
    # position step: c_t + (i dz, dz/dv, dz/domega, dz/da) . (theta_t, v_t, u_t)
    lin4 = np.concatenate((th_v[:, :-1], u), axis=2).reshape(-1, 4)
    step = (deriv * lin4).sum(axis=1)
    step += rhs
    # positions as complex numbers px + i py: a view of the states' first two columns
    pos = states.view(complex)[:, :, 0]
    np.add(step.reshape(n_blocks, n_steps).cumsum(axis=1), pos[:, :1], out=pos[:, 1:])
    return states, u


def _cost_values(layout: QPLayout, entries: Entries, c: AgentCost, dt: float,
                 wall_slack_weight: float) -> tuple[np.ndarray, np.ndarray]:
    """One block's P entries (entry order) and step 0's control cross term for cost c."""
    n_steps, var = layout.shape.horizon, layout.variables
    beta = c.trust_weight
    # Control cost and control trust region, per step and control (N, 2):
    # w_t (s_{t+1} - s_t)^2 / dt^2 with w_t = mu^(t+1) R + beta.
    mark = c.markup ** np.arange(1, n_steps + 1)
    ctl_w = np.stack([mark * c.control_weights[0] + beta,
                      mark * c.control_weights[1] + beta], -1)
    curv = 2.0 * ctl_w / (dt * dt)            # OSQP's P is twice the quadratic form
    diag = np.zeros(var.count)
    states_diag = np.full((n_steps, 4), 2.0 * beta)
    states_diag[:, 2:] += curv                # s_{t+1} of step t's term
    states_diag[:-1, 2:] += curv[1:]          # s_t of step t's term (t >= 1)
    diag[:4 * n_steps] = states_diag.ravel()
    diag[layout.state_column(n_steps, 0)] += 2 * c.goal_weights[0]
    diag[layout.state_column(n_steps, 1)] += 2 * c.goal_weights[1]
    disc = c.slack_weight * c.slack_discount ** np.arange(1, n_steps + 1)
    if layout.shape.n_others:
        diag[var.collision_slack:var.wall_slack] = 2 * np.tile(disc, layout.shape.n_others)
    if layout.shape.n_walls and layout.shape.soft_walls:
        # the slack's penalty is linear (exact), with a moderate curvature
        diag[var.wall_slack:var.budget_slack] = 2 * WALL_SLACK_CURVATURE
    p_base = np.zeros(entries.count)
    p_base[entries.blocks['diag']] = diag
    p_base[entries.blocks['ctl_off']] = -curv[1:].ravel()     # pairs (s_t, s_{t+1}), t >= 1
    # q's constant part: the control cost's cross term with the measured s_0 (step 0),
    # scaled by s_0 at each solve; the goal terms are added per solve.
    return p_base, -curv[0]


def _constant_bounds(layout: QPLayout, limits: Limits, dt: float, wall_slack_weight: float,
                     collision_slack_penalty: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return one block's l, u and q that never change, and dt [omega, a]_max.

    The last is the control box of one step as heading and speed differences (step 0's box
    is written per solve: it depends on x_0).
    """
    shape, rows, var = layout.shape, layout.rows, layout.variables
    lo = np.full(rows.count, -OSQP_INF)
    hi = np.full(rows.count, OSQP_INF)
    u_step = dt * np.array([limits.omega_max, limits.accel_max])
    lo[rows.control_box:rows.speed] = np.tile(-u_step, shape.horizon)
    hi[rows.control_box:rows.speed] = np.tile(u_step, shape.horizon)
    lo[rows.collision_slack:rows.wall] = 0.0
    lo[rows.wall_slack:rows.budget] = 0.0         # (soft walls only: else no such rows)
    if shape.budget:
        lo[rows.budget + 1] = 0.0
    q = np.zeros(var.count)
    if shape.n_others and collision_slack_penalty > 0.0:
        q[var.collision_slack:var.wall_slack] = collision_slack_penalty
    q[var.wall_slack:var.budget_slack] = wall_slack_weight
    if shape.budget:
        q[var.budget_slack] = BUDGET_SLACK_PENALTY
    return lo, hi, q, u_step


# Overlapping steps this far (m) or less to one side of another agent's centre, on average,
# do not lean to either side: a person straight ahead, or a hair off, is passed on the right
# whichever way the robot's heading wavers.
NO_LEAN = 0.1


def _tangent_overlaps(diff: np.ndarray, dist2: np.ndarray, headings: np.ndarray,
                      r2: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Move the linearisation points inside another agent's disc to the disc's side.

    A plan straight through an agent is linearised at points ahead of and behind its centre:
    their rows ask to stop short and to be beyond it at once, which only slack meets, and
    the lateral way round is not in any row. Each such step instead gets the tangent row
    of the disc on one side, perpendicular to the agent's heading: the side its overlapping
    steps lean to on average, or the right when they do not lean (keep right). A tangent
    half-plane lies outside the disc, so the row is conservative. diff (M, N, 2) = p_bar -
    p_other, dist2 (M, N), headings (N,) of the linearisation, r2 the squared radius (or
    (M, 1), one per agent); returns the new (diff, dist2).
    """
    inside = dist2 < r2
    if not inside.any():
        return diff, dist2
    left = np.stack([-np.sin(headings), np.cos(headings)], -1)        # (N, 2)
    lateral = np.einsum('mtk,tk->mt', diff, left)
    lean = np.where(inside, lateral, 0.0).sum(axis=1) / np.maximum(inside.sum(axis=1), 1)
    side = np.where(lean > NO_LEAN, 1.0, -1.0)                        # (M,)
    radius = np.broadcast_to(np.sqrt(r2), dist2.shape)
    tangent = (side[:, None] * radius)[..., None] * left[None]
    diff = np.where(inside[..., None], tangent, diff)
    return diff, np.where(inside, radius * radius, dist2)


def wall_rows(walls, agent_radius: float) -> np.ndarray:
    """(W, 3) rows [nx, ny, b + radius] for n . p >= b + radius."""
    rows = []
    for wall in walls:
        n, b = wall.halfplane()
        rows.append([n[0], n[1], b + agent_radius])
    return np.array(rows, float).reshape(-1, 3)


__all__ = ['BUDGET_SLACK_PENALTY', 'QPSolution', 'TrajectoryQP', 'wall_rows']
