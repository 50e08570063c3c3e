"""
One agent's trajectory QP with a fixed sparsity pattern, solved by OSQP.

The QP is the linearisation of paper Problem 2 (follower) or 3 (ideal) about a previous
iterate. Its pattern depends only on the *shape* (horizon N, number of other agents M, walls W,
budget on or off); it is built once per shape and every later solve only updates values
(``update(Px=, q=, Ax=, l=, u=)``), warm-started from the previous solution of the same
instance. Every entry that can ever be nonzero is in the pattern, even when a value is zero at
the first linearisation (scipy constructors would drop such entries, so the CSC arrays are
built by hand from a fixed entry list).

Decision vector z = [x_1..x_N (4N), collision slack (M N), wall slack (W N), budget slack
(1 if budget)]. x_0 is the measured state: a constant, never constrained (algorithm.md §1,
deviation from the reference). The controls are not decision variables: heading and speed
integrate them exactly (theta_{t+1} = theta_t + dt omega_t, v_{t+1} = v_t + dt a_t), so
u_t = (x_{t+1} - x_t)[theta, v] / dt is substituted into the cost, the control box and the
position dynamics. The QP is the same problem with 2N fewer variables and 2N fewer rows;
OSQP needs fewer and cheaper iterations on it (docs/performance.md).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import signal
from typing import Sequence

from legible_nav.core import dynamics
from legible_nav.core.datatypes import SOLVED_STATUSES
from legible_nav.core.inconvenience import budget_hessian
from legible_nav.core.params import AgentCost, Limits, SolverSettings
import numpy as np
import osqp
import scipy.sparse as sp


INF = np.inf
OSQP_INF = 1e30          # OSQP's infinity: bounds beyond it are treated as absent
# OSQP's initial ADMM step size. Its adaptive estimates on these QPs settle at 0.3-0.8 but
# rarely differ from its default 0.1 by the factor 5 that triggers an update; starting at
# 0.3 takes ~40 % fewer iterations over recorded closed-loop QPs (docs/performance.md).
OSQP_RHO = 0.3
# ADMM relaxation and the adaptive-rho interval (OSQP: 1.6 and 50 iterations). On the recorded
# closed-loop QPs of the benchmark set, 1.4 and 25 take ~19 % fewer iterations at the same
# tolerance, with the answers as close to the exact ones (docs/performance.md).
OSQP_ALPHA = 1.4
OSQP_RHO_INTERVAL = 25
# The exact penalty on budget slack when the budget is soft: larger than any budget
# multiplier seen in practice, so the slack is zero whenever the budget can be met. The
# budget is hard (slack fixed at 0) unless a hard solve fails: a linear cost this large
# dominates OSQP's cost scaling and makes every solve several times slower, even when the
# budget is inactive (docs/performance.md).
BUDGET_SLACK_PENALTY = 1e4
# Heading and speed components of a state.
_TH, _V = 2, 3


@dataclass(frozen=True)
class QPShape:
    """What fixes the sparsity pattern."""

    horizon: int
    n_others: int
    n_walls: int
    budget: bool
    # Agents whose independent problems (no other agents, no budget: the ideal problems) are
    # solved side by side as one block-diagonal QP.
    blocks: int = 1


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


class _Entries:
    """An ordered list of (row, col) entries, grouped in named blocks."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.blocks: dict[str, slice] = {}
        self.count = 0

    def add(self, name: str, rows: np.ndarray, cols: np.ndarray) -> None:
        rows = np.asarray(rows, np.int64).ravel()
        cols = np.asarray(cols, np.int64).ravel()
        assert rows.shape == cols.shape
        self.rows.append(rows)
        self.cols.append(cols)
        self.blocks[name] = slice(self.count, self.count + rows.size)
        self.count += rows.size

    def csc_structure(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (indices, indptr, perm) with csc_data = entry_data[perm]."""
        rows = np.concatenate(self.rows)
        cols = np.concatenate(self.cols)
        order = np.lexsort((rows, cols))
        r, c = rows[order], cols[order]
        if np.any((np.diff(c) == 0) & (np.diff(r) == 0)):
            raise AssertionError('duplicate entry in a QP sparsity pattern')
        indptr = np.zeros(shape[1] + 1, np.int64)
        np.add.at(indptr, c + 1, 1)
        return r, np.cumsum(indptr), order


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
        self.shape = shape
        self.costs = costs
        self.cost = costs[0]
        self.limits = limits
        self.dt = dt
        self.settings = settings
        self.wall_slack_weight = wall_slack_weight
        n_steps, m_oth, w_walls = shape.horizon, shape.n_others, shape.n_walls
        self.N, self.M, self.W, self.B = n_steps, m_oth, w_walls, shape.blocks
        # Offsets within one block (block b's variables and rows follow block b - 1's).
        self.ox = 0
        self.oe = 4 * n_steps
        self.os = self.oe + m_oth * n_steps
        self.ob = self.os + w_walls * n_steps
        self.n1 = self.ob + (1 if shape.budget else 0)
        # rows: position dynamics (x, y of each step), control box (omega, a of each step),
        # speed bounds, collision, [eps >= 0], wall, wall slack >= 0, budget
        self.r_dyn, self.r_u, self.r_v = 0, 2 * n_steps, 4 * n_steps
        self.r_col = 5 * n_steps
        self.r_e = self.r_col + m_oth * n_steps
        # eps >= 0 rows: redundant when eps has only its quadratic cost (the optimum of
        # min w eps^2 s.t. eps >= -g is max(0, -g) anyway), so left out; kept when w = 0.
        self.keep_eps_rows = self.cost.slack_weight <= 0.0
        self.r_wall = self.r_e + (m_oth * n_steps if self.keep_eps_rows else 0)
        self.r_s = self.r_wall + w_walls * n_steps
        self.r_b = self.r_s + w_walls * n_steps
        self.m1 = self.r_b + (2 if shape.budget else 0)
        self.n, self.m = self.B * self.n1, self.B * self.m1
        self._build_pattern()
        self._build_constant_values()
        self._build_value_maps()
        self._solver: _CompiledSolver | None = None
        self._osqp: osqp.OSQP | None = None
        self._last_lam = 0.0
        self._bounds_x0 = b''
        # warm start bookkeeping: the last linearisation point, answer and OSQP primal
        self._last_lin: np.ndarray | None = None
        self._last_states: np.ndarray | None = None
        self._last_z: np.ndarray | None = None

    # ----------------------------------------------------------------- pattern
    def _px(self, t: np.ndarray, i: int) -> np.ndarray:
        """Column of state component i at step t (t = 1..N) in a block."""
        return self.ox + 4 * (np.asarray(t) - 1) + i

    def _build_pattern(self) -> None:
        n_steps, m_oth, w_walls = self.N, self.M, self.W
        t_all = np.arange(n_steps)            # dynamics step index 0..N-1
        t1 = np.arange(1, n_steps)            # steps whose x_t is a variable (not x_0)
        xy = np.arange(2)
        a_ent = _Entries()
        # Position dynamics of step t (rows 2t, 2t+1):
        # p_{t+1} - p_t - J_theta theta_t - J_v v_t - J_omega omega_t - J_a a_t = c_t with
        # omega_t, a_t the differences of theta, v over dt: entries p_{t+1}, p_t, theta_t,
        # v_t, theta_{t+1}, v_{t+1} (those of x_t only for t >= 1).
        rows_all = self.r_dyn + 2 * t_all[:, None] + xy[None, :]
        rows_t1 = self.r_dyn + 2 * t1[:, None] + xy[None, :]
        a_ent.add('dyn_next_p', rows_all, self._px(t_all[:, None] + 1, 0) + xy[None, :])
        a_ent.add('dyn_prev_p', rows_t1, self._px(t1[:, None], 0) + xy[None, :])
        for name, comp, later in (('dyn_th', _TH, False), ('dyn_v', _V, False),
                                  ('dyn_th_next', _TH, True), ('dyn_v_next', _V, True)):
            if later:
                a_ent.add(name, rows_all, np.broadcast_to(
                    self._px(t_all[:, None] + 1, comp), rows_all.shape))
            else:
                a_ent.add(name, rows_t1, np.broadcast_to(
                    self._px(t1[:, None], comp), rows_t1.shape))
        # Control box of step t (rows r_u + 2t + k): the heading / speed difference over dt.
        comps = np.array([_TH, _V])
        rows_u = self.r_u + 2 * t_all[:, None] + np.arange(2)[None, :]
        a_ent.add('u_next', rows_u, self._px(t_all[:, None] + 1, 0) + comps[None, :])
        a_ent.add('u_prev', rows_u[1:], self._px(t1[:, None], 0) + comps[None, :])
        steps = np.arange(1, n_steps + 1)
        a_ent.add('v_I', self.r_v + steps - 1, self._px(steps, _V))
        if m_oth:
            mm, tt = np.meshgrid(np.arange(m_oth), steps, indexing='ij')
            rows = self.r_col + mm * n_steps + tt - 1
            cols = np.stack([self._px(tt, 0), self._px(tt, 1),
                             self.oe + mm * n_steps + tt - 1], axis=-1)
            a_ent.add('col', np.repeat(rows[..., None], 3, axis=-1), cols)
            if self.keep_eps_rows:
                a_ent.add('e_I', self.r_e + np.arange(m_oth * n_steps),
                          self.oe + np.arange(m_oth * n_steps))
        if w_walls:
            ww, tt = np.meshgrid(np.arange(w_walls), steps, indexing='ij')
            rows = self.r_wall + ww * n_steps + tt - 1
            cols = np.stack([self._px(tt, 0), self._px(tt, 1),
                             self.os + ww * n_steps + tt - 1], axis=-1)
            a_ent.add('wall', np.repeat(rows[..., None], 3, axis=-1), cols)
            a_ent.add('s_I', self.r_s + np.arange(w_walls * n_steps),
                      self.os + np.arange(w_walls * n_steps))
        if self.shape.budget:
            cols = np.concatenate([
                np.stack([self._px(steps, 0), self._px(steps, 1), self._px(steps, _V)],
                         axis=-1).ravel(),
                [self._px(n_steps, _TH), self.ob]])
            a_ent.add('budget', np.full(cols.size, self.r_b), cols)
            a_ent.add('b_I', [self.r_b + 1], [self.ob])
        self.a_entries = a_ent
        indices, indptr, self.a_perm = a_ent.csc_structure((self.m1, self.n1))
        self.a_indices, self.a_indptr = _block_diagonal(indices, indptr, self.m1, self.B)

        p_ent = _Entries()
        p_ent.add('diag', np.arange(self.n1), np.arange(self.n1))
        # The control cost couples consecutive headings and speeds; the budget's Hessian
        # couples consecutive positions (and speeds: those entries are shared).
        p_ent.add('ctl_off', self._px(t1[:, None], 0) + comps[None, :],
                  self._px(t1[:, None] + 1, 0) + comps[None, :])
        if self.shape.budget:
            p_ent.add('pos_off', self._px(t1[:, None], 0) + xy[None, :],
                      self._px(t1[:, None] + 1, 0) + xy[None, :])
        self.p_entries = p_ent
        indices, indptr, self.p_perm = p_ent.csc_structure((self.n1, self.n1))
        self.p_indices, self.p_indptr = _block_diagonal(indices, indptr, self.n1, self.B)

    # --------------------------------------------------------- constant values
    def _cost_values(self, c: AgentCost) -> tuple[np.ndarray, np.ndarray]:
        """One block's P entries (pattern order) and step 0's control cross term for cost c."""
        n_steps, dt = self.N, self.dt
        beta = c.trust_weight
        # Control cost and control trust region, per step and control (N, 2):
        # w_t (s_{t+1} - s_t)^2 / dt^2 with w_t = mu^(t+1) R + beta.
        mark = c.markup ** np.arange(1, n_steps + 1)
        ctl_w = np.stack([mark * c.control_weights[0] + beta,
                          mark * c.control_weights[1] + beta], -1)
        curv = 2.0 * ctl_w / (dt * dt)            # OSQP's P is twice the quadratic form
        diag = np.zeros(self.n1)
        states_diag = np.full((n_steps, 4), 2.0 * beta)
        states_diag[:, 2:] += curv                # s_{t+1} of step t's term
        states_diag[:-1, 2:] += curv[1:]          # s_t of step t's term (t >= 1)
        diag[:4 * n_steps] = states_diag.ravel()
        diag[self._px(n_steps, 0)] += 2 * c.goal_weights[0]
        diag[self._px(n_steps, 1)] += 2 * c.goal_weights[1]
        disc = c.slack_weight * c.slack_discount ** np.arange(1, n_steps + 1)
        if self.M:
            diag[self.oe:self.os] = 2 * np.tile(disc, self.M)
        if self.W:
            diag[self.os:self.ob] = 2 * self.wall_slack_weight
        blocks = self.p_entries.blocks
        p_base = np.zeros(self.p_entries.count)
        p_base[blocks['diag']] = diag
        p_base[blocks['ctl_off']] = -curv[1:].ravel()     # pairs (s_t, s_{t+1}), t >= 1
        # q's constant part: the control cost's cross term with the measured s_0 (step 0),
        # scaled by s_0 at each solve; the goal terms are added per solve.
        return p_base, -curv[0]

    def _build_constant_values(self) -> None:
        """Cost values and matrix entries that never change for these agents and shape."""
        n_steps, dt = self.N, self.dt
        values = [self._cost_values(c) for c in self.costs]
        self.p_base = np.concatenate([p for p, _ in values])
        self.q_s0 = np.array([q_s0 for _, q_s0 in values])              # (B, 2)
        # per-block factors of the linear cost: trust region and goal (B, ...)
        beta = np.array([c.trust_weight for c in self.costs])
        self.q_trust = (-2.0 * beta)[:, None, None]
        self.q_trust_ctl = (-2.0 * beta / dt)[:, None, None]
        self.q_goal = np.array([[2.0 * c.goal_weights[0], 2.0 * c.goal_weights[1]]
                                for c in self.costs])
        c = self.cost
        blocks = self.p_entries.blocks
        self.p_hess = np.zeros(self.p_entries.count)
        if self.shape.budget:
            self.hess_diag, self.hess_off = budget_hessian(n_steps, c.inconvenience_weights)
            hd = np.zeros(self.n1)
            hd[:4 * n_steps] = self.hess_diag.ravel()
            self.p_hess[blocks['diag']] = hd
            k = n_steps - 1
            self.p_hess[blocks['pos_off']] = np.stack(
                [self.hess_off[:k], self.hess_off[k:2 * k]], -1).ravel()
            speed_off = np.zeros((k, 2))
            speed_off[:k - 1, 1] = self.hess_off[2 * k:]      # (v_t, v_{t+1}), t <= N-2
            self.p_hess[blocks['ctl_off']] = speed_off.ravel()

        a_data = np.zeros(self.a_entries.count)
        b = self.a_entries.blocks
        a_data[b['dyn_next_p']] = 1.0
        a_data[b['dyn_prev_p']] = -1.0
        a_data[b['u_next']] = 1.0
        a_data[b['u_prev']] = -1.0
        a_data[b['v_I']] = 1.0
        if self.M and self.keep_eps_rows:
            a_data[b['e_I']] = 1.0
        if self.W:
            a_data[b['s_I']] = 1.0
        if self.shape.budget:
            a_data[b['b_I']] = 1.0
        self.a_data = a_data

        lo = np.full(self.m1, -INF)
        hi = np.full(self.m1, INF)
        lim = self.limits
        # control box as differences: s_{t+1} - s_t in dt [-max, max] (step 0 per solve)
        self.u_step = dt * np.array([lim.omega_max, lim.accel_max])
        lo[self.r_u:self.r_v] = np.tile(-self.u_step, n_steps)
        hi[self.r_u:self.r_v] = np.tile(self.u_step, n_steps)
        lo[self.r_e:self.r_wall] = 0.0
        lo[self.r_s:self.r_b] = 0.0
        if self.shape.budget:
            lo[self.r_b + 1] = 0.0
        q = np.zeros(self.n1)
        if self.W:
            q[self.os:self.ob] = self.wall_slack_weight
        if self.shape.budget:
            q[self.ob] = BUDGET_SLACK_PENALTY
        self.lo, self.hi, self.q = (np.tile(x, self.B) for x in (lo, hi, q))

    # ------------------------------------------------------------- value maps
    def _build_value_maps(self) -> None:
        """
        Build fixed maps from the per-solve data straight into OSQP's CSC value arrays.

        Every solve writes only the entries that change, through precomputed positions, into
        arrays already in CSC order (no permutation, no allocation). Positions that have no
        pattern entry (the heading and speed of step 0, which are the constant x_0; the
        budget gradient's unused components) point at one extra dump slot past the end.
        Blocks side by side: block b's CSC values follow block b - 1's (block diagonal).
        """
        n_steps, m_oth, w_walls, n_blocks = self.N, self.M, self.W, self.B
        count = self.a_entries.count
        dump = n_blocks * count
        pos = np.empty(count, np.int64)
        pos[self.a_perm] = np.arange(count)
        blk = self.a_entries.blocks

        def in_blocks(one: np.ndarray) -> np.ndarray:
            """One block's positions (dump = count) for every block, (B,) + one.shape."""
            offset = (np.arange(n_blocks) * count).reshape((n_blocks,) + (1,) * one.ndim)
            out = one[None] + offset
            out[np.broadcast_to(one == count, out.shape)] = dump
            return out

        # Dynamics coefficients (theta_t, v_t, theta_{t+1}, v_{t+1}) x (x row, y row) of each
        # block's steps, in the layout of the complex (B N, 4) row coefficients as floats.
        coef = np.full((4, n_steps, 2), count, np.int64)
        coef[0, 1:] = pos[blk['dyn_th']].reshape(n_steps - 1, 2)
        coef[1, 1:] = pos[blk['dyn_v']].reshape(n_steps - 1, 2)
        coef[2] = pos[blk['dyn_th_next']].reshape(n_steps, 2)
        coef[3] = pos[blk['dyn_v_next']].reshape(n_steps, 2)
        self.pos_dyn = np.ascontiguousarray(
            in_blocks(coef).transpose(0, 2, 1, 3).reshape(n_blocks * n_steps, 8))
        # (theta_t, v_t, theta_{t+1}, v_{t+1}) coefficients from (dz, dz/dv, dz/domega,
        # dz/da): the row is p_{t+1} - p_t - i dz theta_t - dz/dv v_t
        # - dz/domega (theta_{t+1} - theta_t) / dt - dz/da (v_{t+1} - v_t) / dt.
        # The next four give (i dz, dz/dv, dz/domega, dz/da), for the right-hand side and the
        # exact plan, the last dz itself: all nine in one product (dynamics.linearize_mixed).
        inv_dt = 1.0 / self.dt
        self.dyn_mix = np.array([[-1j, 0, inv_dt, 0],
                                 [0, -1, 0, inv_dt],
                                 [0, 0, -inv_dt, 0],
                                 [0, 0, 0, -inv_dt],
                                 [1j, 0, 0, 0],
                                 [0, 1, 0, 0],
                                 [0, 0, 1, 0],
                                 [0, 0, 0, 1],
                                 [1, 0, 0, 0]], complex)
        self.linearization = dynamics.LinearizationOperator(self.dyn_mix, self.dt)
        if m_oth:                         # one block (checked in __init__)
            self.pos_col = pos[blk['col']].reshape(m_oth, n_steps, 3).copy()
            self.col_coef = np.empty((m_oth, n_steps, 3))
        if w_walls:
            self.pos_wall = in_blocks(pos[blk['wall']].reshape(w_walls, n_steps, 3)[..., :2])
        if self.shape.budget:             # one block (checked in __init__)
            grid = np.full((n_steps + 1, 4), dump, np.int64)
            bud = pos[blk['budget']]
            grid[1:, [0, 1, 3]] = bud[:3 * n_steps].reshape(n_steps, 3)
            grid[n_steps, 2] = bud[3 * n_steps]
            self.pos_budget = grid
            # The Hessian of c over all of x_0..x_N (x_0 enters the first differences).
            full = np.zeros((4 * (n_steps + 1), 4 * (n_steps + 1)))
            w1, w2, w3 = self.cost.inconvenience_weights
            for t in range(n_steps):               # w1 |p_{t+1} - p_t|^2
                for i in (0, 1):
                    a_i, b_i = 4 * t + i, 4 * (t + 1) + i
                    full[a_i, a_i] += 2 * w1
                    full[b_i, b_i] += 2 * w1
                    full[a_i, b_i] -= 2 * w1
                    full[b_i, a_i] -= 2 * w1
            for t in range(n_steps - 1):           # w2 (v_{t+1} - v_t)^2
                a_i, b_i = 4 * t + 3, 4 * (t + 1) + 3
                full[a_i, a_i] += 2 * w2
                full[b_i, b_i] += 2 * w2
                full[a_i, b_i] -= 2 * w2
                full[b_i, a_i] -= 2 * w2
            for i in range(4):                     # w3 |x_N - g|^2
                full[4 * n_steps + i, 4 * n_steps + i] += 2 * w3
            self.hess_full = full
            self.hess_dense = np.ascontiguousarray(full[4:, 4:])    # over x_1..x_N
            self.pos_budget_flat = grid.ravel()
        ax_work = np.append(np.tile(self.a_data[self.a_perm], n_blocks), 0.0)
        if self.shape.budget:
            self.pos_budget_slack = pos[blk['budget']][-1]
            ax_work[self.pos_budget_slack] = -1.0
            self._budget_scale = 1.0
        if w_walls:
            ax_work[in_blocks(pos[blk['wall']].reshape(w_walls, n_steps, 3)[..., 2])] = 1.0
        self.px_base = np.concatenate([
            self.p_base[b * self.p_entries.count:(b + 1) * self.p_entries.count][self.p_perm]
            for b in range(n_blocks)])
        self.px_hess = self.p_hess[self.p_perm]
        self.reach = self.limits.accel_max * self.dt * np.arange(1, n_steps + 1)
        self.u_max = np.array([self.limits.omega_max, self.limits.accel_max])
        self.u_min = -self.u_max
        self.lo[self.lo == -INF] = -OSQP_INF
        self.hi[self.hi == INF] = OSQP_INF
        # q, l, u and the A values live in one buffer, so one sum checks them all for
        # NaN/inf before they reach OSQP (with every bound at most +-OSQP_INF, the sum of
        # finite data stays finite).
        sizes = (self.n, self.m, self.m, dump + 1)
        buffer = np.empty(sum(sizes))
        ends = np.cumsum(sizes)
        self.q = self._into(buffer, ends[0] - sizes[0], self.q)
        self.lo = self._into(buffer, ends[1] - sizes[1], self.lo)
        self.hi = self._into(buffer, ends[2] - sizes[2], self.hi)
        self.ax_work = self._into(buffer, ends[3] - sizes[3], ax_work)
        self.ax = self.ax_work[:dump]
        self._buffer = buffer
        # the same vectors by block (views)
        self.q2 = self.q.reshape(n_blocks, self.n1)
        self.lo2 = self.lo.reshape(n_blocks, self.m1)
        self.hi2 = self.hi.reshape(n_blocks, self.m1)

    @staticmethod
    def _into(buffer: np.ndarray, start: int, values: np.ndarray) -> np.ndarray:
        """Copy values into buffer[start:...] and return that view."""
        view = buffer[start:start + values.size]
        view[:] = values
        return view

    # ------------------------------------------------------------------- solve
    def solve(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
              lin_controls: np.ndarray, others: np.ndarray, walls: np.ndarray,
              budget: float | None = None, budget_lin: np.ndarray | None = None,
              budget_multiplier: float = 0.0, soft_budget: bool = False) -> QPSolution:
        """
        Solve the QP (of one block) linearised about (lin_states, lin_controls).

        x0 (4,): measured state. goal (3,): [gx, gy, heading]. lin_states (N+1, 4) with row 0
        equal to x0; lin_controls (N, 2). others (M, N+1, 2): the other agents' planned
        positions. walls (W, 3): rows [nx, ny, b] meaning n . p >= b. budget: the bound on
        the convenience c; budget_lin (N+1, 4): the states the budget row is linearised at;
        budget_multiplier: the current estimate of its Lagrange multiplier (SQP Hessian term).
        soft_budget: let the budget slack (exact penalty BUDGET_SLACK_PENALTY) take up a
        budget that cannot be met; else the budget row is a hard constraint.

        The returned plan satisfies the linearised dynamics and the control box exactly (to
        rounding), whatever OSQP's tolerance: its controls are OSQP's, clipped to the box (and
        to the speed bounds' reach), and its states their exact linear rollout.
        """
        if self.B != 1:
            raise ValueError(f'a QP of {self.B} blocks is solved by solve_blocks')
        return self._solve(x0[None], goal[None], lin_states[None], lin_controls[None], others,
                           walls[None], budget, budget_lin, budget_multiplier, soft_budget,
                           lin_states, True)[2][0]

    def solve_blocks(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
                     lin_controls: np.ndarray, walls: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        """
        Solve the B independent problems side by side, one linearisation each.

        As ``solve``, with a leading block axis: x0 (B, 4), goal (B, 3), lin_states
        (B, N+1, 4), lin_controls (B, N, 2), walls (B, W, 3). Returns the states
        (B, N+1, 4) and controls (B, N, 2) of all blocks and each block's solution (views
        of those; status and OSQP's counts are the QP's). Passing the returned states back
        as lin_states linearises at this QP's own answer (its warm start is kept).
        """
        return self._solve(x0, goal, lin_states, lin_controls, _NO_OTHERS, walls, None, None,
                           0.0, False, lin_states, False)

    def _solve(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
               lin_controls: np.ndarray, others: np.ndarray, walls: np.ndarray,
               budget: float | None, budget_lin: np.ndarray | None, budget_multiplier: float,
               soft_budget: bool, lin_key: np.ndarray, single: bool
               ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        """Solve with block-axis data; ``lin_key`` is the caller's linearisation object."""
        n_steps, n_blocks = self.N, self.B
        c = self.cost
        lam = float(budget_multiplier) if self.shape.budget else 0.0
        ax_work, lo, hi, q = self.ax_work, self.lo, self.hi, self.q
        lo2, hi2, q2 = self.lo2, self.hi2, self.q2
        nx = 4 * n_steps

        # Position dynamics rows: p_{t+1} - p_t - (derivatives) . (x_t, u_t) = c_t, with the
        # controls written as heading / speed differences (module docstring).
        lin_flat = lin_states[:, :-1].reshape(-1, 4)        # (B N, 4): a view for one block
        ctl_flat = lin_controls.reshape(-1, 2)
        # one product gives the row coefficients (theta_t, v_t, theta_{t+1}, v_{t+1}), the
        # derivatives (i dz, dz/dv, dz/domega, dz/da) of the position step and dz, per step
        mixed = dynamics.linearize_mixed(lin_flat[:, 2], lin_flat[:, 3], ctl_flat[:, 0],
                                         ctl_flat[:, 1], self.linearization)
        coef, deriv = mixed[:, :4], mixed[:, 4:8]
        ax_work[self.pos_dyn] = coef.view(float)
        # c_t = f - A xbar - B ubar (position part): the displacement minus its first-order
        # terms at the linearisation point
        lin4 = np.concatenate((lin_flat[:, 2:], ctl_flat), axis=1)
        rhs = mixed[:, 8] - (deriv * lin4).sum(axis=1)
        self._lin = (deriv, rhs)         # for _exact_plan
        dyn_rows = rhs.view(float).reshape(n_blocks, 2 * n_steps)
        lo2[:, :2 * n_steps] = dyn_rows
        hi2[:, :2 * n_steps] = dyn_rows
        # Step 0: x_0 = xbar_0 is a constant; p_0 and its heading and speed terms move to
        # the right-hand side.
        # (scalar arithmetic: a handful of blocks at most)
        for b, (px0, py0, th0, v0) in enumerate(lin_states[:, 0].tolist()):
            k = b * n_steps
            first = rhs[k] + complex(px0, py0) - coef[k, 0] * th0 - coef[k, 1] * v0
            lo2[b, 0] = hi2[b, 0] = first.real
            lo2[b, 1] = hi2[b, 1] = first.imag
        x0_th_v = x0[:, 2:].tobytes()
        if x0_th_v != self._bounds_x0:
            # Step 0's control box is on theta_1 - theta_0 and v_1 - v_0; speed bounds on
            # future states, loosened to what the limits can reach from a measured speed
            # outside them (so a noisy x_0 never makes the QP infeasible).
            th0, v0 = x0[:, 2], x0[:, 3]
            lo2[:, self.r_u] = th0 - self.u_step[0]
            hi2[:, self.r_u] = th0 + self.u_step[0]
            lo2[:, self.r_u + 1] = v0 - self.u_step[1]
            hi2[:, self.r_u + 1] = v0 + self.u_step[1]
            lim = self.limits
            lo2[:, self.r_v:self.r_col] = np.minimum(lim.v_min, v0[:, None] + self.reach)
            hi2[:, self.r_v:self.r_col] = np.maximum(lim.v_max, v0[:, None] - self.reach)
            self._bounds_x0 = x0_th_v

        if self.M:                        # one block (checked in __init__)
            r2 = c.collision_radius ** 2
            oth = others[:, 1:, :]
            diff = lin_states[0, None, 1:, :2] - oth               # (M, N, 2)
            dist2 = np.einsum('mtk,mtk->mt', diff, diff)
            close = dist2 < 1e-12
            if close.any():
                # Guard p_bar = p_j: linearise at a point 1 mm to the agent's left instead.
                th1 = lin_states[0, 1:, 2]
                left = np.stack([-np.sin(th1), np.cos(th1)], -1) * 1e-3
                diff = np.where(close[..., None], left[None], diff)
                dist2 = np.einsum('mtk,mtk->mt', diff, diff)
            # Row (m, t): 2 d . p + eps >= g linearised at p_bar = o + d, i.e.
            # r^2 - |d|^2 + 2 d . p_bar = r^2 + |d|^2 + 2 d . o. Each row is divided by
            # max(1, 2 |d|) (an exact rescaling): OSQP equilibrates only at set-up, and rows
            # whose scale changes from solve to solve (|d| from 50 m to 0.5 m) otherwise cost
            # accuracy at a given tolerance (docs/performance.md).
            scale = 1.0 / np.maximum(1.0, 2.0 * np.sqrt(dist2))
            coef = self.col_coef
            np.multiply(diff, (2.0 * scale)[..., None], out=coef[..., :2])
            coef[..., 2] = scale
            ax_work[self.pos_col] = coef
            lo[self.r_col:self.r_e] = ((r2 + dist2 + 2.0 * np.einsum('mtk,mtk->mt', diff, oth))
                                       * scale).ravel()
        if self.W:
            ax_work[self.pos_wall] = walls[:, :, None, :2]
            lo2[:, self.r_wall:self.r_s] = np.repeat(walls[:, :, 2], n_steps, axis=1)

        # Linear cost: trust region -2 beta xbar on the states, -2 beta ubar . u on the
        # controls (u_t = (s_{t+1} - s_t) / dt), step 0's control cost with the measured s_0,
        # the goal.
        qs = q2[:, :nx].reshape(n_blocks, n_steps, 4)
        np.multiply(lin_states[:, 1:], self.q_trust, out=qs)
        ctl = lin_controls * self.q_trust_ctl
        qs[:, :, 2:] += ctl
        qs[:, :-1, 2:] -= ctl[:, 1:]
        qs[:, 0, 2:] += self.q_s0 * lin_states[:, 0, 2:]
        qs[:, -1, :2] -= self.q_goal * goal[:, :2]
        if self.shape.budget:             # one block (checked in __init__)
            assert budget is not None and budget_lin is not None
            # c is quadratic in the states: c = x'Hx/2 + b'x + w3 |g|^2 with b = -2 w3 g at
            # x_N, so its value and gradient at budget_lin take one matrix product.
            w3 = c.inconvenience_weights[2]
            x_flat = budget_lin.ravel()
            grad = self.hess_full @ x_flat
            gx, gy, gth = float(goal[0, 0]), float(goal[0, 1]), float(goal[0, 2])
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
            ax_work[self.pos_budget_flat] = grad * scale
            ax_work[self.pos_budget_slack] = -scale
            q[self.ob] = BUDGET_SLACK_PENALTY if soft_budget else 0.0
            hi[self.r_b + 1] = OSQP_INF if soft_budget else 0.0
            hi[self.r_b] = (budget - val + float(inner @ x_flat[4:])) * scale
            if lam > 0:
                q[:nx] -= lam * (self.hess_dense @ x_flat[4:])
        px = self.px_base + lam * self.px_hess if lam > 0 else self.px_base
        # NaN/inf must never reach OSQP: it rejects such an update but keeps a broken KKT
        # factorisation that fails every later solve. A sum is finite iff every entry is.
        if not math.isfinite(float(self._buffer.sum()) + lam):
            return self._failed(x0, 'non-finite problem data')
        if self._solver is None:
            self._setup(px, self.ax)
            self._last_lam = lam
        else:
            self._solver.update_data_vec(q, lo, hi)
            self._solver.update_data_mat(P_x=px if lam != self._last_lam else None,
                                         P_i=None, A_x=self.ax, A_i=None)
            self._last_lam = lam
            if lin_key is not self._last_states and lin_key is not self._last_lin \
                    and self._last_z is not None:
                # A new linearisation point that is not this QP's last answer (the first
                # solve of an MPC step, or a plan from another QP): start ADMM there; the
                # trust region keeps the answer near it (~15 % fewer iterations there).
                warm = self._last_z.copy()      # (its slack part backs the last answer)
                warm.reshape(n_blocks, self.n1)[:, :nx] = lin_states[:, 1:].reshape(
                    n_blocks, nx)
                self._solver.warm_start(warm)
        self._last_lin = lin_key
        self._solver.solve()
        result = self._unpack(self._solver, x0)
        sols = result[2]
        self._last_states = sols[0].states if single else result[0]
        if sols[0].status not in SOLVED_STATUSES:
            # After a failure OSQP's warm start (or factorisation) may be unusable: set up
            # afresh at the next solve, so one bad step never poisons the later ones.
            self._solver = None
        return result

    def _failed(self, x0: np.ndarray, status: str
                ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        """Return a solve refused before OSQP: NaN plans, the reason as their status."""
        n_steps, n_blocks = self.N, self.B
        states = np.full((n_blocks, n_steps + 1, 4), np.nan)
        states[:, 0] = x0
        controls = np.full((n_blocks, n_steps, 2), np.nan)
        return states, controls, [
            QPSolution(states=states[b], controls=controls[b],
                       collision_slack=np.full((self.M, n_steps), np.nan),
                       wall_slack=np.full((self.W, n_steps), np.nan),
                       budget_slack=0.0, budget_dual=0.0, status=status, iterations=0,
                       solve_ms=0.0)
            for b in range(n_blocks)]

    def _setup(self, px: np.ndarray, ax: np.ndarray) -> None:
        p_mat = sp.csc_matrix((px, self.p_indices, self.p_indptr), shape=(self.n, self.n))
        a_mat = sp.csc_matrix((ax, self.a_indices, self.a_indptr), shape=(self.m, self.n))
        assert p_mat.nnz == self.B * self.p_entries.count
        assert a_mat.nnz == self.B * self.a_entries.count
        s = self.settings
        solver = osqp.OSQP()
        solver.setup(p_mat, self.q, a_mat, self.lo, self.hi, verbose=False,
                     eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                     check_termination=s.check_termination, polishing=s.polishing,
                     warm_starting=True, eps_prim_inf=1e-6, eps_dual_inf=1e-6, rho=OSQP_RHO,
                     alpha=OSQP_ALPHA, adaptive_rho_interval=OSQP_RHO_INTERVAL)
        self._osqp = solver
        # The compiled solver behind the Python wrapper: its update/solve calls skip the
        # wrapper's per-call checks and result objects (~0.05 ms per QP, a tenth of a QP).
        self._solver = _CompiledSolver(solver)

    def _unpack(self, solver: '_CompiledSolver', x0: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, list[QPSolution]]:
        n_steps, n_blocks = self.N, self.B
        info = solver.info
        status = str(info.status)
        if status == 'interrupted':
            # OSQP's own SIGINT handler, active during a solve, took a Ctrl-C meant for the
            # program; OSQP has put the program's handler back, so hand the signal on
            # (KeyboardInterrupt in plain Python, shutdown in a ROS node).
            signal.raise_signal(signal.SIGINT)
        z = solver.solution.x
        self._last_z = z
        # (a sum is finite iff every entry is: solutions are far below overflow)
        ok = status in SOLVED_STATUSES and z is not None and math.isfinite(float(z.sum()))
        if not ok:
            self._last_z = None         # never a warm start
            z = np.full(self.n, np.nan)
            if status in SOLVED_STATUSES:
                status = 'non-finite solution'
        by_block = z.reshape(n_blocks, self.n1)
        osqp_states = by_block[:, :4 * n_steps].reshape(n_blocks, n_steps, 4)
        if ok:
            states, controls = self._exact_plan(x0, osqp_states)
        else:
            states = np.empty((n_blocks, n_steps + 1, 4))
            states[:, 0] = x0
            states[:, 1:] = osqp_states
            controls = np.full((n_blocks, n_steps, 2), np.nan)
        budget_slack = float(z[self.ob]) if self.shape.budget else 0.0
        dual = 0.0
        if self.shape.budget and ok:
            dual = max(float(solver.solution.y[self.r_b]) * self._budget_scale, 0.0)
        iterations, solve_ms = int(info.iter), 1e3 * info.run_time
        return states, controls, [
            QPSolution(states=states[b], controls=controls[b],
                       collision_slack=by_block[b, self.oe:self.os].reshape(self.M, n_steps),
                       wall_slack=by_block[b, self.os:self.ob].reshape(self.W, n_steps),
                       budget_slack=budget_slack, budget_dual=dual, status=status,
                       iterations=iterations, solve_ms=solve_ms)
            for b in range(n_blocks)]

    def _exact_plan(self, x0: np.ndarray, osqp_states: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """
        Make OSQP's answer exactly feasible, and roll it out (linearised, exactly).

        ADMM meets constraints only to its tolerance; the plan handed on must meet the box
        and the linearised dynamics exactly. The controls are the differences over dt of
        OSQP's headings and (bounded) speeds, clipped to the box; theta and v are x_0 plus dt
        times their cumulative sums; the position increments are the linearised
        displacements. Block axis first: x0 (B, 4), osqp_states (B, N, 4).
        """
        deriv, rhs = self._lin
        dt, n_steps, n_blocks = self.dt, self.N, self.B
        states = np.empty((n_blocks, n_steps + 1, 4))
        states[:, 0] = x0
        th_v = states[:, :, 2:]
        th_v[:, 1:] = osqp_states[:, :, 2:]
        # The speed rows too were met only to tolerance: speeds into their bounds first.
        # Clipping is 1-Lipschitz and the bounds move by at most accel_max dt per step, so
        # the accelerations between clipped speeds leave the box by tolerance at most.
        v = th_v[:, 1:, 1]
        np.minimum(np.maximum(v, self.lo2[:, self.r_v:self.r_col], out=v),
                   self.hi2[:, self.r_v:self.r_col], out=v)
        u = np.subtract(th_v[:, 1:], th_v[:, :-1])
        u *= 1.0 / dt
        if (np.abs(u) > self.u_max).any():
            # controls into the box; theta and v their exact integrals again (the speeds
            # move by the accumulated clipping: tolerance-sized)
            u = np.minimum(np.maximum(u, self.u_min), self.u_max)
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


def _block_diagonal(indices: np.ndarray, indptr: np.ndarray, n_rows: int, blocks: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """CSC indices and indptr of ``blocks`` copies of one pattern along the diagonal."""
    count = int(indptr[-1])
    return (np.concatenate([indices + b * n_rows for b in range(blocks)]),
            np.concatenate([indptr[:-1] + b * count for b in range(blocks)]
                           + [[blocks * count]]))


_NO_OTHERS = np.zeros((0, 0, 2))


class _CompiledSolver:
    """
    OSQP's compiled solver object, or the Python wrapper where that is not exposed.

    Both offer update_data_vec, update_data_mat, solve, info and solution; the Python
    wrapper of osqp 1.x keeps the compiled one as ``_solver``.
    """

    def __init__(self, wrapper: osqp.OSQP) -> None:
        inner = getattr(wrapper, '_solver', None)
        self._inner = inner if inner is not None and hasattr(inner, 'update_data_mat') \
            else None
        self._wrapper = wrapper

    def update_data_vec(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        if self._inner is not None:
            self._inner.update_data_vec(q=q, l=lower, u=upper)
        else:
            self._wrapper.update(q=q, l=lower, u=upper)

    def update_data_mat(self, P_x, P_i, A_x, A_i) -> None:   # noqa: N803 (OSQP's names)
        if self._inner is not None:
            self._inner.update_data_mat(P_x=P_x, P_i=P_i, A_x=A_x, A_i=A_i)
        elif P_x is not None:
            self._wrapper.update(Px=P_x, Ax=A_x)
        else:
            self._wrapper.update(Ax=A_x)

    def warm_start(self, x: np.ndarray) -> None:
        """Start the next solve at primal x (the duals stay those of the last solve)."""
        if self._inner is not None:
            self._inner.warm_start(x, None)
        else:
            self._wrapper.warm_start(x=x)

    def solve(self) -> None:
        if self._inner is not None:
            self._inner.solve()
        else:
            res = self._wrapper.solve(raise_error=False)
            self.info, self.solution = res.info, res

    @property
    def info(self):
        return self._inner.info if self._inner is not None else self._info

    @info.setter
    def info(self, value) -> None:
        self._info = value

    @property
    def solution(self):
        return self._inner.solution if self._inner is not None else self._solution

    @solution.setter
    def solution(self, value) -> None:
        self._solution = value


def wall_rows(walls, agent_radius: float) -> np.ndarray:
    """(W, 3) rows [nx, ny, b + radius] for n . p >= b + radius."""
    rows = []
    for wall in walls:
        n, b = wall.halfplane()
        rows.append([n[0], n[1], b + agent_radius])
    return np.array(rows, float).reshape(-1, 3)


__all__ = ['QPShape', 'QPSolution', 'TrajectoryQP', 'wall_rows']
