"""
The layout of the trajectory QP: where its variables and rows are, and the patterns of P and A.

All of it depends only on the shape (``QPShape``) and is built once per shape. The sparsity
patterns hold every entry that can ever be nonzero, even one that is zero at the first
linearisation: scipy's constructors would drop such entries, so the CSC structures are built
by hand from a fixed entry list (``Entries``). Blocks side by side (independent problems in
one QP) repeat one block's pattern along the diagonal (``CSCPattern.stacked``).
``ValuePositions`` maps the data that change from solve to solve straight into A's CSC values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


# Heading and speed components of a state.
TH, V = 2, 3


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
    # Wall rows with a slack each (at an exact penalty). Without, the rows are hard and the
    # QP has W N fewer variables and rows (TrajectoryQP solves hard first).
    soft_walls: bool = False


@dataclass(frozen=True)
class Variables:
    """Where each group of one block's variables starts (block b's follow block b - 1's)."""

    states: int             # x_1..x_N, four per step
    collision_slack: int    # eps, M N (agent by agent)
    wall_slack: int         # W N (wall by wall), only with soft walls
    budget_slack: int       # one, with a budget
    count: int


@dataclass(frozen=True)
class Rows:
    """Where each group of one block's constraint rows starts."""

    dynamics: int           # position dynamics: x, y of each step
    control_box: int        # omega, a of each step, as heading and speed differences
    speed: int              # speed bounds of x_1..x_N
    collision: int          # M N
    collision_slack: int    # eps >= 0 (only with ``QPLayout.collision_slack_rows``)
    wall: int               # W N
    wall_slack: int         # wall slack >= 0 (the end of the wall rows)
    budget: int             # the budget row, then budget slack >= 0
    count: int


@dataclass(frozen=True)
class QPLayout:
    """The variables and rows of one block of a QP shape."""

    shape: QPShape
    variables: Variables
    rows: Rows
    # eps >= 0 rows: redundant when eps has only its quadratic cost (the optimum of
    # min w eps^2 s.t. eps >= -g is max(0, -g) anyway), so left out; kept when w = 0 or
    # when eps has a linear (exact-penalty) cost, which a negative eps would lower.
    collision_slack_rows: bool

    @classmethod
    def of(cls, shape: QPShape, collision_slack_weight: float,
           collision_slack_penalty: float = 0.0) -> QPLayout:
        """Lay out one block of ``shape`` for a collision slack of that weight and penalty."""
        n_steps, m_oth, w_walls = shape.horizon, shape.n_others, shape.n_walls
        w_slack = w_walls if shape.soft_walls else 0
        collision_slack = 4 * n_steps
        wall_slack = collision_slack + m_oth * n_steps
        budget_slack = wall_slack + w_slack * n_steps
        variables = Variables(0, collision_slack, wall_slack, budget_slack,
                              budget_slack + (1 if shape.budget else 0))
        slack_rows = collision_slack_weight <= 0.0 or collision_slack_penalty > 0.0
        collision = 5 * n_steps
        eps_rows = collision + m_oth * n_steps
        wall = eps_rows + (m_oth * n_steps if slack_rows else 0)
        wall_slack_rows = wall + w_walls * n_steps
        budget = wall_slack_rows + w_slack * n_steps
        rows = Rows(0, 2 * n_steps, 4 * n_steps, collision, eps_rows, wall, wall_slack_rows,
                    budget, budget + (2 if shape.budget else 0))
        return cls(shape, variables, rows, slack_rows)

    def state_column(self, t: np.ndarray | int, component: int) -> np.ndarray:
        """Column of state component ``component`` at step t (t = 1..N) in a block."""
        return self.variables.states + 4 * (np.asarray(t) - 1) + component


class Entries:
    """An ordered list of (row, col) entries, grouped in named blocks."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.blocks: dict[str, slice] = {}
        self.count = 0

    def add(self, name: str, rows: np.ndarray, cols: np.ndarray) -> None:
        """Append the entries (rows, cols) as the block ``name``."""
        rows = np.asarray(rows, np.int64).ravel()
        cols = np.asarray(cols, np.int64).ravel()
        assert rows.shape == cols.shape
        self.rows.append(rows)
        self.cols.append(cols)
        self.blocks[name] = slice(self.count, self.count + rows.size)
        self.count += rows.size

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Return every entry's row and column, in entry order."""
        return np.concatenate(self.rows), np.concatenate(self.cols)

    def values_of(self, matrix: np.ndarray) -> np.ndarray:
        """Return matrix[row, col] at each entry, in entry order (0 beyond the matrix)."""
        rows, cols = self.pairs()
        inside = (rows < matrix.shape[0]) & (cols < matrix.shape[1])
        values = np.zeros(self.count)
        values[inside] = matrix[rows[inside], cols[inside]]
        return values

    def csc_structure(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (indices, indptr, perm) with csc_data = entry_data[perm]."""
        rows, cols = self.pairs()
        order = np.lexsort((rows, cols))
        r, c = rows[order], cols[order]
        if np.any((np.diff(c) == 0) & (np.diff(r) == 0)):
            raise AssertionError('duplicate entry in a QP sparsity pattern')
        indptr = np.zeros(shape[1] + 1, np.int64)
        np.add.at(indptr, c + 1, 1)
        return r, np.cumsum(indptr), order


@dataclass(frozen=True)
class CSCPattern:
    """The fixed CSC structure of P or A: one block's entries, repeated along the diagonal."""

    entries: Entries          # one block's entries, in named groups
    perm: np.ndarray          # one block's CSC values = its entry values[perm]
    indices: np.ndarray       # of all blocks
    indptr: np.ndarray
    shape: tuple[int, int]    # of all blocks

    @classmethod
    def stacked(cls, entries: Entries, block_shape: tuple[int, int], blocks: int
                ) -> CSCPattern:
        """Return the pattern of ``blocks`` copies of one block's entries on the diagonal."""
        indices, indptr, perm = entries.csc_structure(block_shape)
        indices, indptr = _block_diagonal(indices, indptr, block_shape[0], blocks)
        return cls(entries, perm, indices, indptr,
                   (blocks * block_shape[0], blocks * block_shape[1]))

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        """Return the matrix with these CSC values (no entry dropped, zeros included)."""
        return sp.csc_matrix((values, self.indices, self.indptr), shape=self.shape)


def _block_diagonal(indices: np.ndarray, indptr: np.ndarray, n_rows: int, blocks: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """CSC indices and indptr of ``blocks`` copies of one pattern along the diagonal."""
    count = int(indptr[-1])
    return (np.concatenate([indices + b * n_rows for b in range(blocks)]),
            np.concatenate([indptr[:-1] + b * count for b in range(blocks)]
                           + [[blocks * count]]))


def constraint_entries(layout: QPLayout) -> Entries:
    """Return the entries of one block of A."""
    shape, rows, var = layout.shape, layout.rows, layout.variables
    col = layout.state_column
    n_steps, m_oth, w_walls = shape.horizon, shape.n_others, shape.n_walls
    t_all = np.arange(n_steps)            # dynamics step index 0..N-1
    t1 = np.arange(1, n_steps)            # steps whose x_t is a variable (not x_0)
    xy = np.arange(2)
    ent = Entries()
    # Position dynamics of step t (rows 2t, 2t+1):
    # p_{t+1} - p_t - J_theta theta_t - J_v v_t - J_omega omega_t - J_a a_t = c_t with
    # omega_t, a_t the differences of theta, v over dt: entries p_{t+1}, p_t, theta_t,
    # v_t, theta_{t+1}, v_{t+1} (those of x_t only for t >= 1).
    rows_all = rows.dynamics + 2 * t_all[:, None] + xy[None, :]
    rows_t1 = rows.dynamics + 2 * t1[:, None] + xy[None, :]
    ent.add('dyn_next_p', rows_all, col(t_all[:, None] + 1, 0) + xy[None, :])
    ent.add('dyn_prev_p', rows_t1, col(t1[:, None], 0) + xy[None, :])
    for name, comp, later in (('dyn_th', TH, False), ('dyn_v', V, False),
                              ('dyn_th_next', TH, True), ('dyn_v_next', V, True)):
        if later:
            ent.add(name, rows_all, np.broadcast_to(col(t_all[:, None] + 1, comp),
                                                    rows_all.shape))
        else:
            ent.add(name, rows_t1, np.broadcast_to(col(t1[:, None], comp), rows_t1.shape))
    # Control box of step t (rows control_box + 2t + k): the heading / speed difference
    # over dt.
    comps = np.array([TH, V])
    rows_u = rows.control_box + 2 * t_all[:, None] + np.arange(2)[None, :]
    ent.add('u_next', rows_u, col(t_all[:, None] + 1, 0) + comps[None, :])
    ent.add('u_prev', rows_u[1:], col(t1[:, None], 0) + comps[None, :])
    steps = np.arange(1, n_steps + 1)
    ent.add('v_I', rows.speed + steps - 1, col(steps, V))
    if m_oth:
        _add_position_rows(ent, layout, 'col', rows.collision, var.collision_slack, m_oth)
        if layout.collision_slack_rows:
            ent.add('e_I', rows.collision_slack + np.arange(m_oth * n_steps),
                    var.collision_slack + np.arange(m_oth * n_steps))
    if w_walls and shape.soft_walls:
        _add_position_rows(ent, layout, 'wall', rows.wall, var.wall_slack, w_walls)
        ent.add('s_I', rows.wall_slack + np.arange(w_walls * n_steps),
                var.wall_slack + np.arange(w_walls * n_steps))
    elif w_walls:
        _add_position_rows(ent, layout, 'wall', rows.wall, None, w_walls)
    if shape.budget:
        cols = np.concatenate([
            np.stack([col(steps, 0), col(steps, 1), col(steps, V)], axis=-1).ravel(),
            [col(n_steps, TH), var.budget_slack]])
        ent.add('budget', np.full(cols.size, rows.budget), cols)
        ent.add('b_I', [rows.budget + 1], [var.budget_slack])
    return ent


def _add_position_rows(ent: Entries, layout: QPLayout, name: str, first_row: int,
                       first_slack: int | None, count: int) -> None:
    """
    Add rows (k, t), k < count, on (px_t, py_t, slack (k, t)): collision and wall rows.

    Without ``first_slack`` (hard rows) on (px_t, py_t) only.
    """
    n_steps, col = layout.shape.horizon, layout.state_column
    kk, tt = np.meshgrid(np.arange(count), np.arange(1, n_steps + 1), indexing='ij')
    row = first_row + kk * n_steps + tt - 1
    parts = [col(tt, 0), col(tt, 1)]
    if first_slack is not None:
        parts.append(first_slack + kk * n_steps + tt - 1)
    ent.add(name, np.repeat(row[..., None], len(parts), axis=-1), np.stack(parts, axis=-1))


def cost_entries(layout: QPLayout) -> Entries:
    """Return the entries of one block of P (its upper triangle)."""
    col = layout.state_column
    t1 = np.arange(1, layout.shape.horizon)
    ent = Entries()
    ent.add('diag', np.arange(layout.variables.count), np.arange(layout.variables.count))
    # The control cost couples consecutive headings and speeds; the budget's Hessian
    # couples consecutive positions (and speeds: those entries are shared).
    comps = np.array([TH, V])
    ent.add('ctl_off', col(t1[:, None], 0) + comps[None, :], col(t1[:, None] + 1, 0)
            + comps[None, :])
    if layout.shape.budget:
        xy = np.arange(2)
        ent.add('pos_off', col(t1[:, None], 0) + xy[None, :], col(t1[:, None] + 1, 0)
                + xy[None, :])
    return ent


def constant_constraint_values(entries: Entries) -> np.ndarray:
    """
    Return the values of one block of A that never change (entry order; zero elsewhere).

    The +-1 of the differences (p_{t+1} - p_t, s_{t+1} - s_t), of the rows on one variable
    (speeds, slack bounds) and of the wall rows' slack; -1 for the budget row's slack (its
    row is rescaled per solve).
    """
    blocks = entries.blocks
    values = np.zeros(entries.count)
    for name, value in (('dyn_next_p', 1.0), ('dyn_prev_p', -1.0), ('u_next', 1.0),
                        ('u_prev', -1.0), ('v_I', 1.0), ('e_I', 1.0), ('s_I', 1.0),
                        ('b_I', 1.0)):
        if name in blocks:
            values[blocks[name]] = value
    if 'wall' in blocks and 's_I' in blocks:
        values[blocks['wall']][2::3] = 1.0          # (px, py, slack) of each soft wall row
    if 'budget' in blocks:
        values[blocks['budget'].stop - 1] = -1.0    # its last column is the slack
    return values


def dynamics_row_mix(dt: float) -> np.ndarray:
    """
    Return the mix of the linearisation's parts the QP takes: (9, 4) for linearize_mixed.

    Its first four rows are the dynamics rows' coefficients of (theta_t, v_t, theta_{t+1},
    v_{t+1}), the order of ``ValuePositions.dynamics``, from (dz, dz/dv, dz/domega, dz/da):
    the row is p_{t+1} - p_t - i dz theta_t - dz/dv v_t - dz/domega (theta_{t+1} -
    theta_t) / dt - dz/da (v_{t+1} - v_t) / dt. The next four give (i dz, dz/dv, dz/domega,
    dz/da), for the right-hand side and the exact plan, the last dz itself: all nine in one
    product (dynamics.linearize_mixed).
    """
    inv_dt = 1.0 / dt
    return np.array([[-1j, 0, inv_dt, 0],
                     [0, -1, 0, inv_dt],
                     [0, 0, -inv_dt, 0],
                     [0, 0, 0, -inv_dt],
                     [1j, 0, 0, 0],
                     [0, 1, 0, 0],
                     [0, 0, 1, 0],
                     [0, 0, 0, 1],
                     [1, 0, 0, 0]], complex)


@dataclass(frozen=True)
class ValuePositions:
    """
    Where the per-solve values go in A's CSC values (all blocks, in CSC order).

    Every solve writes only the entries that change, through these positions, into arrays
    already in CSC order (no permutation, no allocation). Positions that have no pattern
    entry (the heading and speed of step 0, which are the constant x_0; the budget
    gradient's unused components) point at one extra dump slot past the end.
    """

    dump: int
    # dynamics coefficients (theta_t, v_t, theta_{t+1}, v_{t+1}) x (x row, y row) of each
    # block's steps, in the layout of the complex (B N, 4) row coefficients as floats
    dynamics: np.ndarray                 # (B N, 8)
    collision: np.ndarray | None         # (M, N, 3): px, py, eps (one block)
    wall: np.ndarray | None              # (B, W, N, 2): px, py
    budget: np.ndarray | None            # (4 (N+1),): dc/dx over x_0..x_N (one block)
    budget_slack: int | None             # the budget row's slack (one block)

    @classmethod
    def of(cls, layout: QPLayout, pattern: CSCPattern) -> ValuePositions:
        """Map the changing entries of A's ``pattern`` for ``layout`` (its blocks included)."""
        shape = layout.shape
        n_steps, m_oth, w_walls, n_blocks = (shape.horizon, shape.n_others, shape.n_walls,
                                             shape.blocks)
        count = pattern.entries.count
        dump = n_blocks * count
        pos = np.empty(count, np.int64)
        pos[pattern.perm] = np.arange(count)
        blk = pattern.entries.blocks

        def in_blocks(one: np.ndarray) -> np.ndarray:
            """One block's positions (dump = count) for every block, (B,) + one.shape."""
            offset = (np.arange(n_blocks) * count).reshape((n_blocks,) + (1,) * one.ndim)
            out = one[None] + offset
            out[np.broadcast_to(one == count, out.shape)] = dump
            return out

        coef = np.full((4, n_steps, 2), count, np.int64)
        coef[0, 1:] = pos[blk['dyn_th']].reshape(n_steps - 1, 2)
        coef[1, 1:] = pos[blk['dyn_v']].reshape(n_steps - 1, 2)
        coef[2] = pos[blk['dyn_th_next']].reshape(n_steps, 2)
        coef[3] = pos[blk['dyn_v_next']].reshape(n_steps, 2)
        dynamics = np.ascontiguousarray(
            in_blocks(coef).transpose(0, 2, 1, 3).reshape(n_blocks * n_steps, 8))
        collision = pos[blk['col']].reshape(m_oth, n_steps, 3).copy() if m_oth else None
        per_row = 3 if shape.soft_walls else 2              # (px, py[, slack])
        wall = (in_blocks(pos[blk['wall']].reshape(w_walls, n_steps, per_row)[..., :2])
                if w_walls else None)
        budget = budget_slack = None
        if shape.budget:
            grid = np.full((n_steps + 1, 4), dump, np.int64)
            bud = pos[blk['budget']]
            grid[1:, [0, 1, 3]] = bud[:3 * n_steps].reshape(n_steps, 3)
            grid[n_steps, 2] = bud[3 * n_steps]
            budget = grid.ravel()
            budget_slack = int(bud[-1])
        return cls(dump, dynamics, collision, wall, budget, budget_slack)
