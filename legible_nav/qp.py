"""One agent's trajectory QP with a fixed sparsity pattern, solved by OSQP.

The QP is the linearisation of paper Problem 2 (follower) or 3 (ideal) about a previous
iterate. Its pattern depends only on the *shape* (horizon N, number of other agents M, walls W,
budget on or off); it is built once per shape and every later solve only updates values
(``update(Px=, q=, Ax=, l=, u=)``), warm-started from the previous solution of the same
instance. Every entry that can ever be nonzero is in the pattern, even when a value is zero at
the first linearisation (scipy constructors would drop such entries, so the CSC arrays are
built by hand from a fixed entry list).

Decision vector z = [x_1..x_N (4N), u_0..u_{N-1} (2N), collision slack (M N),
wall slack (W N), budget slack (1 if budget)]. x_0 is the measured state: a constant, never
constrained (algorithm.md §1, deviation from the reference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from legible_nav import dynamics
from legible_nav.params import AgentCost, Limits, SolverSettings

INF = np.inf
# The exact penalty on budget slack: larger than any budget multiplier seen in practice,
# so the slack is zero whenever the budget can be met, and the QP is never infeasible.
BUDGET_SLACK_PENALTY = 1e4
_A_PATTERN = ((0, 0), (1, 1), (2, 2), (3, 3), (0, 2), (0, 3), (1, 2), (1, 3))
_B_PATTERN = ((0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (3, 1))


@dataclass(frozen=True)
class QPShape:
    """What fixes the sparsity pattern."""

    horizon: int
    n_others: int
    n_walls: int
    budget: bool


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
    """The QP of one agent for one shape; call ``solve`` with the current linearisation."""

    def __init__(self, shape: QPShape, cost: AgentCost, limits: Limits, dt: float,
                 settings: SolverSettings, wall_slack_weight: float) -> None:
        self.shape = shape
        self.cost = cost
        self.limits = limits
        self.dt = dt
        self.settings = settings
        self.wall_slack_weight = wall_slack_weight
        n_steps, m_oth, w_walls = shape.horizon, shape.n_others, shape.n_walls
        self.N, self.M, self.W = n_steps, m_oth, w_walls
        self.ox, self.ou = 0, 4 * n_steps
        self.oe = 6 * n_steps
        self.os = self.oe + m_oth * n_steps
        self.ob = self.os + w_walls * n_steps
        self.n = self.ob + (1 if shape.budget else 0)
        self.r_dyn, self.r_u, self.r_v = 0, 4 * n_steps, 6 * n_steps
        self.r_col = 7 * n_steps
        self.r_e = self.r_col + m_oth * n_steps
        self.r_wall = self.r_e + m_oth * n_steps
        self.r_s = self.r_wall + w_walls * n_steps
        self.r_b = self.r_s + w_walls * n_steps
        self.m = self.r_b + (2 if shape.budget else 0)
        self._build_pattern()
        self._build_constant_values()
        self._solver: osqp.OSQP | None = None

    # ----------------------------------------------------------------- pattern
    def _px(self, t: np.ndarray, i: int) -> np.ndarray:
        """Column of state component i at step t (t = 1..N)."""
        return self.ox + 4 * (np.asarray(t) - 1) + i

    def _build_pattern(self) -> None:
        n_steps, m_oth, w_walls = self.N, self.M, self.W
        t_all = np.arange(n_steps)            # dynamics step index 0..N-1
        a_ent = _Entries()
        rr = self.r_dyn + 4 * t_all[:, None] + np.arange(4)[None, :]
        a_ent.add('dyn_I', rr, self.ox + 4 * t_all[:, None] + np.arange(4)[None, :])
        ai = np.array([p[0] for p in _A_PATTERN])
        aj = np.array([p[1] for p in _A_PATTERN])
        t1 = np.arange(1, n_steps)
        a_ent.add('dyn_A', self.r_dyn + 4 * t1[:, None] + ai[None, :],
                  self.ox + 4 * (t1[:, None] - 1) + aj[None, :])
        bi = np.array([p[0] for p in _B_PATTERN])
        bk = np.array([p[1] for p in _B_PATTERN])
        a_ent.add('dyn_B', self.r_dyn + 4 * t_all[:, None] + bi[None, :],
                  self.ou + 2 * t_all[:, None] + bk[None, :])
        a_ent.add('u_I', self.r_u + np.arange(2 * n_steps), self.ou + np.arange(2 * n_steps))
        steps = np.arange(1, n_steps + 1)
        a_ent.add('v_I', self.r_v + steps - 1, self._px(steps, 3))
        if m_oth:
            mm, tt = np.meshgrid(np.arange(m_oth), steps, indexing='ij')
            rows = self.r_col + mm * n_steps + tt - 1
            cols = np.stack([self._px(tt, 0), self._px(tt, 1),
                             self.oe + mm * n_steps + tt - 1], axis=-1)
            a_ent.add('col', np.repeat(rows[..., None], 3, axis=-1), cols)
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
                np.stack([self._px(steps, 0), self._px(steps, 1), self._px(steps, 3)],
                         axis=-1).ravel(),
                [self._px(n_steps, 2), self.ob]])
            a_ent.add('budget', np.full(cols.size, self.r_b), cols)
            a_ent.add('b_I', [self.r_b + 1], [self.ob])
        self.a_entries = a_ent
        self.a_indices, self.a_indptr, self.a_perm = a_ent.csc_structure((self.m, self.n))

        p_ent = _Entries()
        p_ent.add('diag', np.arange(self.n), np.arange(self.n))
        if self.shape.budget:
            t_pair = np.arange(1, n_steps)
            rows = np.concatenate([self._px(t_pair, 0), self._px(t_pair, 1),
                                   self._px(np.arange(1, n_steps - 1), 3)])
            p_ent.add('budget_off', rows, rows + 4)
        self.p_entries = p_ent
        self.p_indices, self.p_indptr, self.p_perm = p_ent.csc_structure((self.n, self.n))

    # --------------------------------------------------------- constant values
    def _build_constant_values(self) -> None:
        """Cost values and matrix entries that never change for this agent and shape."""
        c, n_steps = self.cost, self.N
        beta = c.trust_weight
        diag = np.zeros(self.n)
        diag[:4 * n_steps] = 2 * beta
        diag[self._px(n_steps, 0)] += 2 * c.goal_weights[0]
        diag[self._px(n_steps, 1)] += 2 * c.goal_weights[1]
        mark = c.markup ** np.arange(1, n_steps + 1)
        diag[self.ou:self.ou + 2 * n_steps:2] = 2 * (mark * c.control_weights[0] + beta)
        diag[self.ou + 1:self.ou + 2 * n_steps:2] = 2 * (mark * c.control_weights[1] + beta)
        disc = c.slack_weight * c.slack_discount ** np.arange(1, n_steps + 1)
        if self.M:
            diag[self.oe:self.os] = 2 * np.tile(disc, self.M)
        if self.W:
            diag[self.os:self.ob] = 2 * self.wall_slack_weight
        p_base = np.zeros(self.p_entries.count)
        p_base[self.p_entries.blocks['diag']] = diag
        self.p_base = p_base
        self.p_hess = np.zeros(self.p_entries.count)
        if self.shape.budget:
            self.hess_diag, self.hess_off = budget_hessian(n_steps, c.inconvenience_weights)
            hd = np.zeros(self.n)
            hd[:4 * n_steps] = self.hess_diag.ravel()
            self.p_hess[self.p_entries.blocks['diag']] = hd
            self.p_hess[self.p_entries.blocks['budget_off']] = self.hess_off

        a_data = np.zeros(self.a_entries.count)
        b = self.a_entries.blocks
        a_data[b['dyn_I']] = 1.0
        a_data[b['dyn_B']] = np.tile([0, 0, 0, 0, -self.dt, -self.dt], n_steps)
        a_data[b['u_I']] = 1.0
        a_data[b['v_I']] = 1.0
        if self.M:
            a_data[b['e_I']] = 1.0
        if self.W:
            a_data[b['s_I']] = 1.0
        if self.shape.budget:
            a_data[b['b_I']] = 1.0
        self.a_data = a_data

        lo = np.full(self.m, -INF)
        hi = np.full(self.m, INF)
        lim = self.limits
        lo[self.r_u:self.r_v] = np.tile([-lim.omega_max, -lim.accel_max], n_steps)
        hi[self.r_u:self.r_v] = np.tile([lim.omega_max, lim.accel_max], n_steps)
        lo[self.r_e:self.r_wall] = 0.0
        lo[self.r_s:self.r_b] = 0.0
        if self.shape.budget:
            lo[self.r_b + 1] = 0.0
        self.lo, self.hi = lo, hi
        self.q = np.zeros(self.n)
        if self.W:
            self.q[self.os:self.ob] = self.wall_slack_weight
        if self.shape.budget:
            self.q[self.ob] = BUDGET_SLACK_PENALTY

    # ------------------------------------------------------------------- solve
    def solve(self, x0: np.ndarray, goal: np.ndarray, lin_states: np.ndarray,
              lin_controls: np.ndarray, others: np.ndarray, walls: np.ndarray,
              budget: float | None = None, budget_lin: np.ndarray | None = None,
              budget_multiplier: float = 0.0) -> QPSolution:
        """Solve the QP linearised about (lin_states, lin_controls).

        x0 (4,): measured state. goal (3,): [gx, gy, heading]. lin_states (N+1, 4) with row 0
        equal to x0; lin_controls (N, 2). others (M, N+1, 2): the other agents' planned
        positions. walls (W, 3): rows [nx, ny, b] meaning n . p >= b. budget: the bound on
        the convenience c; budget_lin (N+1, 4): the states the budget row is linearised at;
        budget_multiplier: the current estimate of its Lagrange multiplier (SQP Hessian term).
        """
        n_steps = self.N
        c = self.cost
        lam = float(budget_multiplier) if self.shape.budget else 0.0
        f_next, a_mat, b_mat = dynamics.linearize(lin_states[:-1], lin_controls, self.dt)
        a_data = self.a_data
        blk = self.a_entries.blocks
        ai = [p[0] for p in _A_PATTERN]
        aj = [p[1] for p in _A_PATTERN]
        a_data[blk['dyn_A']] = -a_mat[1:, ai, aj].ravel()
        bi = [p[0] for p in _B_PATTERN]
        bk = [p[1] for p in _B_PATTERN]
        a_data[blk['dyn_B']] = -b_mat[:, bi, bk].ravel()
        # c_t = f(xbar_t, ubar_t) - A_t xbar_t - B_t ubar_t; x_0 = xbar_0 is a constant.
        rhs = (f_next - np.einsum('tij,tj->ti', b_mat, lin_controls))
        rhs[1:] -= np.einsum('tij,tj->ti', a_mat[1:], lin_states[1:-1])
        lo, hi = self.lo, self.hi
        lo[:4 * n_steps] = rhs.ravel()
        hi[:4 * n_steps] = rhs.ravel()
        lim = self.limits
        reach = lim.accel_max * self.dt * np.arange(1, n_steps + 1)
        v0 = float(x0[3])
        # Speed bounds on future states, loosened to what the limits can reach from a
        # measured speed outside them (so a noisy x_0 never makes the QP infeasible).
        lo[self.r_v:self.r_col] = np.minimum(lim.v_min, v0 + reach)
        hi[self.r_v:self.r_col] = np.maximum(lim.v_max, v0 - reach)

        pos = lin_states[1:, :2]
        if self.M:
            r2 = c.collision_radius ** 2
            diff = pos[None, :, :] - others[:, 1:, :]           # (M, N, 2)
            dist = np.hypot(diff[..., 0], diff[..., 1])
            close = dist < 1e-6
            if np.any(close):
                # Guard p_bar = p_j: linearise at a point 1 mm to the agent's left instead.
                th = lin_states[1:, 2]
                left = np.stack([-np.sin(th), np.cos(th)], -1) * 1e-3
                diff = np.where(close[..., None], left[None], diff)
            grad = 2 * diff
            coef = np.concatenate([grad, np.ones(grad.shape[:2] + (1,))], axis=-1)
            a_data[blk['col']] = coef.ravel()
            lin_pt = others[:, 1:, :] + diff
            lo[self.r_col:self.r_e] = (r2 - np.sum(diff * diff, -1)
                                       + np.sum(grad * lin_pt, -1)).ravel()
        if self.W:
            coef = np.concatenate([np.repeat(walls[:, None, :2], n_steps, axis=1),
                                   np.ones((self.W, n_steps, 1))], axis=-1)
            a_data[blk['wall']] = coef.ravel()
            lo[self.r_wall:self.r_s] = np.repeat(walls[:, 2], n_steps)

        q = self.q
        beta = c.trust_weight
        q[:4 * n_steps] = -2 * beta * lin_states[1:].ravel()
        q[self.ou:self.oe] = -2 * beta * lin_controls.ravel()
        q[self._px(n_steps, 0)] -= 2 * c.goal_weights[0] * goal[0]
        q[self._px(n_steps, 1)] -= 2 * c.goal_weights[1] * goal[1]
        if self.shape.budget:
            assert budget is not None and budget_lin is not None
            g4 = np.array([goal[0], goal[1], goal[2], 0.0])
            val, grad = convenience_and_gradient(budget_lin, g4, c.inconvenience_weights)
            a_data[blk['budget']] = np.concatenate(
                [grad[1:, [0, 1, 3]].ravel(), [grad[-1, 2], -1.0]])
            hi[self.r_b] = budget - val + float(np.sum(grad[1:] * budget_lin[1:]))
            if lam > 0:
                hz = hessian_times(budget_lin, self.hess_diag, self.hess_off)
                q[:4 * n_steps] -= lam * hz[1:].ravel()
        p_data = self.p_base + lam * self.p_hess if lam > 0 else self.p_base
        px = p_data[self.p_perm]
        ax = a_data[self.a_perm]
        if self._solver is None:
            self._setup(px, ax)
        else:
            self._solver.update(q=q, l=lo, u=hi, Px=px, Ax=ax)
        res = self._solver.solve(raise_error=False)
        return self._unpack(res, x0)

    def _setup(self, px: np.ndarray, ax: np.ndarray) -> None:
        p_mat = sp.csc_matrix((px, self.p_indices, self.p_indptr), shape=(self.n, self.n))
        a_mat = sp.csc_matrix((ax, self.a_indices, self.a_indptr), shape=(self.m, self.n))
        assert p_mat.nnz == self.p_entries.count and a_mat.nnz == self.a_entries.count
        s = self.settings
        solver = osqp.OSQP()
        solver.setup(p_mat, self.q, a_mat, self.lo, self.hi, verbose=False,
                     eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                     check_termination=s.check_termination, polishing=s.polishing,
                     warm_starting=True, eps_prim_inf=1e-6, eps_dual_inf=1e-6)
        self._solver = solver

    def _unpack(self, res, x0: np.ndarray) -> QPSolution:
        n_steps = self.N
        status = str(res.info.status)
        z = res.x
        ok = z is not None and np.all(np.isfinite(z)) and status in (
            'solved', 'solved inaccurate')
        if not ok:
            z = np.full(self.n, np.nan)
        states = np.empty((n_steps + 1, 4))
        states[0] = x0
        states[1:] = z[:4 * n_steps].reshape(n_steps, 4)
        controls = z[self.ou:self.oe].reshape(n_steps, 2)
        budget_slack = float(z[self.ob]) if self.shape.budget else 0.0
        dual = 0.0
        if self.shape.budget and ok:
            dual = max(float(res.y[self.r_b]), 0.0)
        return QPSolution(states=states, controls=controls.copy(),
                          collision_slack=z[self.oe:self.os].reshape(self.M, n_steps).copy(),
                          wall_slack=z[self.os:self.ob].reshape(self.W, n_steps).copy(),
                          budget_slack=budget_slack, budget_dual=dual, status=status,
                          iterations=int(res.info.iter), solve_ms=1e3 * res.info.solve_time)


# ------------------------------------------------------------ the convenience c
def convenience(states: np.ndarray, goal4: np.ndarray,
                weights: tuple[float, float, float]) -> float:
    """c(tau) of algorithm.md §3 for states x_0..x_N.

    c = w1 sum ||p_{t+1} - p_t||^2 + w2 sum_{t<=N-2} (v_{t+1} - v_t)^2 + w3 ||x_N - g||^2,
    g = [gx, gy, heading, 0].
    """
    w1, w2, w3 = weights
    dp = np.diff(states[:, :2], axis=0)
    dv = np.diff(states[:-1, 3])
    err = states[-1] - goal4
    return float(w1 * np.sum(dp * dp) + w2 * np.sum(dv * dv) + w3 * np.sum(err * err))


def convenience_and_gradient(states: np.ndarray, goal4: np.ndarray,
                             weights: tuple[float, float, float]
                             ) -> tuple[float, np.ndarray]:
    """c(tau) and dc/dx_t for t = 0..N (row 0 is unused: x_0 is fixed)."""
    w1, w2, w3 = weights
    grad = np.zeros_like(states)
    dp = np.diff(states[:, :2], axis=0)              # p_{t+1} - p_t, t = 0..N-1
    grad[1:, :2] += 2 * w1 * dp
    grad[:-1, :2] -= 2 * w1 * dp
    dv = np.diff(states[:-1, 3])                     # v_{t+1} - v_t, t = 0..N-2
    grad[1:-1, 3] += 2 * w2 * dv
    grad[:-2, 3] -= 2 * w2 * dv
    err = states[-1] - goal4
    grad[-1] += 2 * w3 * err
    value = float(w1 * np.sum(dp * dp) + w2 * np.sum(dv * dv) + w3 * np.sum(err * err))
    return value, grad


def budget_hessian(n_steps: int, weights: tuple[float, float, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Hessian of c over x_1..x_N: diagonal (N, 4) and the off-diagonal entries in the
    order of the 'budget_off' pattern block (px_t-px_{t+1}, py_t-py_{t+1}, v_t-v_{t+1})."""
    w1, w2, w3 = weights
    diag = np.zeros((n_steps, 4))
    t = np.arange(1, n_steps + 1)
    diag[:, 0] = diag[:, 1] = 2 * w1 * (1 + (t <= n_steps - 1))
    diag[:, 3] = 2 * w2 * ((t <= n_steps - 1).astype(float) + (t <= n_steps - 2))
    diag[-1] += 2 * w3 * np.array([1.0, 1.0, 1.0, 1.0])
    off = np.concatenate([np.full(n_steps - 1, -2 * w1), np.full(n_steps - 1, -2 * w1),
                          np.full(n_steps - 2, -2 * w2)])
    return diag, off


def hessian_times(states: np.ndarray, diag: np.ndarray, off: np.ndarray) -> np.ndarray:
    """(Hessian of c) @ x over x_1..x_N, returned as (N+1, 4) with row 0 zero."""
    n_steps = len(states) - 1
    x = states[1:]
    out = np.zeros_like(states)
    hx = diag * x
    k = n_steps - 1
    for comp, o in ((0, off[:k]), (1, off[k:2 * k])):
        hx[:-1, comp] += o * x[1:, comp]
        hx[1:, comp] += o * x[:-1, comp]
    ov = off[2 * k:]
    hx[:-2, 3] += ov * x[1:-1, 3]
    hx[1:-1, 3] += ov * x[:-2, 3]
    out[1:] = hx
    return out


def wall_rows(walls, agent_radius: float) -> np.ndarray:
    """(W, 3) rows [nx, ny, b + radius] for n . p >= b + radius."""
    rows = []
    for wall in walls:
        n, b = wall.halfplane()
        rows.append([n[0], n[1], b + agent_radius])
    return np.array(rows, float).reshape(-1, 3)


def finite_or_raise(name: str, value: np.ndarray) -> None:
    """Raise ValueError naming the input when it holds NaN or inf."""
    if not np.all(np.isfinite(value)):
        raise ValueError(f'{name} is not finite: {np.asarray(value).tolist()}')


__all__ = ['QPShape', 'QPSolution', 'TrajectoryQP', 'convenience',
           'convenience_and_gradient', 'budget_hessian', 'hessian_times', 'wall_rows',
           'finite_or_raise']
