"""
Everything that talks to OSQP: one solver per QP pattern, set up once, then updated.

A session sets OSQP up at its first solve (with the package's settings and the step-size
choices below) and afterwards only hands it new values (``update_data_vec``,
``update_data_mat``), warm-started. After a failed solve it sets up afresh at the next one:
OSQP's warm start or factorisation may be unusable then, and one bad step must never poison
the later ones. Its update and solve calls go straight to OSQP's compiled solver where the
Python wrapper exposes it (``_CompiledSolver``), else through the wrapper.
"""

from __future__ import annotations

import math
import signal
import time
from typing import NamedTuple

from legible_nav.core.datatypes import SOLVED_STATUSES
from legible_nav.core.params import SolverSettings
from legible_nav.core.qp_layout import CSCPattern
import numpy as np
import osqp
import scipy.sparse as sp


OSQP_INF = 1e30          # OSQP's infinity: bounds beyond it are treated as absent
# OSQP's initial ADMM step size. Its adaptive estimates on these QPs settle well above its
# default 0.1 but rarely differ from it by the factor 5 that triggers an update; starting
# at 0.3 takes markedly fewer iterations over recorded closed-loop QPs (docs/performance.md).
OSQP_RHO = 0.3
# ADMM relaxation and the adaptive-rho interval (OSQP: 1.6 and 50 iterations). On the recorded
# closed-loop QPs of the benchmark set, 1.4 and 25 take fewer iterations at the same
# tolerance, with the answers as close to the exact ones (docs/performance.md).
OSQP_ALPHA = 1.4
OSQP_RHO_INTERVAL = 25
# OSQP's Ruiz equilibration (passes at set-up; OSQP's default 10) off. It scales the problem
# once, at set-up, for the values of that first solve; every later solve of the session
# writes new values (a budget multiplier's Hessian, collision rows moving with the plans),
# and the stale scaling then slowed ADMM: in a crowd's dense steps 5x the iterations at the
# same accuracy. The QP scales its own rows exactly at every solve (qp.py), which is what the
# equilibration was for (docs/performance.md).
OSQP_SCALING = 0
# A QP without a trust region (OC, vIBR: beta = 0) is badly conditioned for ADMM; there the
# equilibration still pays: without it OC fell back to its last plan 8x as often
# (docs/performance.md).
OSQP_SCALING_WITHOUT_TRUST_REGION = 10
#: OSQP's status of a solve stopped by its time limit (``OSQPSession.stop_at``).
TIME_LIMIT_STATUS = 'run time limit reached'
#: OSQP's default time limit (s), which is none in practice; its setting must be positive.
NO_TIME_LIMIT_S = 1e10
#: The time a solve gets when its stop time has passed before it starts (s).
SHORTEST_TIME_LIMIT_S = 1e-4


class OSQPAnswer(NamedTuple):
    """What one OSQP solve returned; ``x`` and ``y`` only when it solved to finite values."""

    status: str
    x: np.ndarray | None      # primal
    y: np.ndarray | None      # dual
    iterations: int
    solve_ms: float           # OSQP's own run time (set-up or update, and solve)


class OSQPSession:
    """One OSQP solver for a QP whose sparsity patterns never change."""

    def __init__(self, settings: SolverSettings, p_pattern: CSCPattern,
                 a_pattern: CSCPattern, equilibrate: bool = False) -> None:
        """equilibrate: let OSQP equilibrate at set-up (a QP without a trust region)."""
        self.settings = settings
        self.scaling = OSQP_SCALING_WITHOUT_TRUST_REGION if equilibrate else OSQP_SCALING
        self.p_pattern = p_pattern
        self.a_pattern = a_pattern
        self._solver: _CompiledSolver | None = None
        # the values OSQP holds (for ``problem``)
        self._data: tuple[np.ndarray, ...] = ()
        # the tolerance of the next solves (None: the settings') and the one OSQP holds
        self.tolerance: float | None = None
        self._solver_tolerance: float | None = None
        # when the next solves must stop (a time.perf_counter() value; None: never): a solve
        # still running then ends where it is, with TIME_LIMIT_STATUS
        self.stop_at: float | None = None
        self._solver_time_limit = NO_TIME_LIMIT_S

    @property
    def ready(self) -> bool:
        """Tell whether OSQP is set up (False at first and after a failed solve)."""
        return self._solver is not None

    def load(self, px: np.ndarray, q: np.ndarray, ax: np.ndarray, lower: np.ndarray,
             upper: np.ndarray, new_px: bool) -> bool:
        """
        Hand OSQP the QP's values: set it up if it is not, else update them in place.

        px, ax: the CSC values of P and A in the session's patterns; P's are sent only
        when ``new_px`` (each new P costs a refactorisation). Return whether OSQP was set up
        afresh (then it has no warm start).
        """
        if self._solver is None:
            self._setup(px, q, ax, lower, upper)
            return True
        self._solver.update_data_vec(q, lower, upper)
        self._solver.update_data_mat(P_x=px if new_px else None, P_i=None, A_x=ax, A_i=None)
        self._data = (px if new_px else self._data[0], q, ax, lower, upper)
        return False

    def warm_start(self, x: np.ndarray) -> None:
        """Start the next solve at primal x (the duals stay those of the last solve)."""
        self._solver.warm_start(x)

    def solve(self) -> OSQPAnswer:
        """
        Run OSQP on the values loaded last.

        A Ctrl-C that OSQP's own SIGINT handler took during the solve is handed on. A solve
        that did not reach a solved status with a finite answer (status 'non-finite
        solution' if OSQP called it solved) makes the next ``load`` set up afresh, unless
        its time limit stopped it (its iterate is a sound warm start).
        """
        solver = self._solver
        limit = NO_TIME_LIMIT_S if self.stop_at is None else \
            max(self.stop_at - time.perf_counter(), SHORTEST_TIME_LIMIT_S)
        if self.tolerance != self._solver_tolerance or limit != self._solver_time_limit:
            eps = self.tolerance
            solver.update_settings(self.settings.eps_abs if eps is None else eps,
                                   self.settings.eps_rel if eps is None else eps, limit)
            self._solver_tolerance, self._solver_time_limit = eps, limit
        solver.solve()
        info = solver.info
        status = str(info.status)
        if status == 'interrupted':
            # OSQP's own SIGINT handler, active during a solve, took a Ctrl-C meant for the
            # program; OSQP has put the program's handler back, so hand the signal on
            # (KeyboardInterrupt in plain Python, shutdown in a ROS node).
            signal.raise_signal(signal.SIGINT)
        x = solver.solution.x
        # (a sum is finite iff every entry is: solutions are far below overflow)
        ok = status in SOLVED_STATUSES and x is not None and math.isfinite(float(x.sum()))
        if not ok:
            if status in SOLVED_STATUSES:
                status = 'non-finite solution'
            if status != TIME_LIMIT_STATUS:
                self._solver = None
        return OSQPAnswer(status=status, x=x if ok else None,
                          y=solver.solution.y if ok else None,
                          iterations=int(info.iter), solve_ms=1e3 * info.run_time)

    @property
    def info(self):
        """Return OSQP's report of the last solve (clocks, iterations, status), while ready."""
        return self._solver.info

    @property
    def solution(self):
        """Return OSQP's solution of the last solve (``x``, ``y``), while ready."""
        return self._solver.solution

    def problem(self) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray,
                               np.ndarray]:
        """
        Return copies of the values loaded last: (P, q, A, l, u), for inspection.

        q, l, u and A are read from the caller's arrays at this call, so ask right after the
        solve they belong to.
        """
        px, q, ax, lower, upper = (v.copy() for v in self._data)
        return self.p_pattern.matrix(px), q, self.a_pattern.matrix(ax), lower, upper

    def _setup(self, px: np.ndarray, q: np.ndarray, ax: np.ndarray, lower: np.ndarray,
               upper: np.ndarray) -> None:
        p_mat = self.p_pattern.matrix(px)
        a_mat = self.a_pattern.matrix(ax)
        assert p_mat.nnz == len(self.p_pattern.indices)
        assert a_mat.nnz == len(self.a_pattern.indices)
        s = self.settings
        wrapper = osqp.OSQP()
        wrapper.setup(p_mat, q, a_mat, lower, upper, verbose=False,
                      eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                      check_termination=s.check_termination, polishing=s.polishing,
                      warm_starting=True, eps_prim_inf=1e-6, eps_dual_inf=1e-6, rho=OSQP_RHO,
                      alpha=OSQP_ALPHA, adaptive_rho_interval=OSQP_RHO_INTERVAL,
                      scaling=self.scaling)
        # The compiled solver behind the Python wrapper: its update/solve calls skip the
        # wrapper's per-call checks and result objects (docs/performance.md).
        self._solver = _CompiledSolver(wrapper)
        self._solver_tolerance = None
        self._solver_time_limit = NO_TIME_LIMIT_S
        self._data = (px, q, ax, lower, upper)


def _compiled(wrapper: osqp.OSQP):
    """
    Return the compiled solver the wrapper keeps, or None where it does not expose one.

    osqp 1.x keeps it as the private ``_solver`` (hence the pinned osqp range in setup.py).
    """
    inner = getattr(wrapper, '_solver', None)
    return inner if inner is not None and hasattr(inner, 'update_data_mat') else None


class _CompiledSolver:
    """
    OSQP's compiled solver object, or the Python wrapper where that is not exposed.

    Both offer update_data_vec, update_data_mat, warm_start, solve, info and solution.
    """

    def __init__(self, wrapper: osqp.OSQP) -> None:
        self._inner = _compiled(wrapper)
        self._wrapper = wrapper
        self._info = self._solution = None       # the wrapper's, of its last solve

    def update_data_vec(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """Replace q, l and u."""
        if self._inner is not None:
            self._inner.update_data_vec(q=q, l=lower, u=upper)
        else:
            self._wrapper.update(q=q, l=lower, u=upper)

    def update_data_mat(self, P_x, P_i, A_x, A_i) -> None:   # noqa: N803 (OSQP's names)
        """Replace the values of P (unless P_x is None) and A; the patterns stay."""
        if self._inner is not None:
            self._inner.update_data_mat(P_x=P_x, P_i=P_i, A_x=A_x, A_i=A_i)
        elif P_x is not None:
            self._wrapper.update(Px=P_x, Ax=A_x)
        else:
            self._wrapper.update(Ax=A_x)

    def update_settings(self, eps_abs: float, eps_rel: float, time_limit: float) -> None:
        """Solve to these tolerances, each solve stopping after time_limit s, from now on."""
        settings = getattr(self._wrapper, 'settings', None)
        if self._inner is not None and settings is not None:
            # what the wrapper's update_settings does for these, without its scan of every
            # setting name (it runs twice per IBR round among obstacles, and at every
            # follower solve under a deadline)
            settings.eps_abs, settings.eps_rel = eps_abs, eps_rel
            settings.time_limit = time_limit
            self._wrapper.raises_error(self._inner.update_settings, settings)
        else:
            self._wrapper.update_settings(eps_abs=eps_abs, eps_rel=eps_rel,
                                          time_limit=time_limit)

    def warm_start(self, x: np.ndarray) -> None:
        """Start the next solve at primal x (the duals stay those of the last solve)."""
        if self._inner is not None:
            self._inner.warm_start(x, None)
        else:
            self._wrapper.warm_start(x=x)

    def solve(self) -> None:
        """Run ADMM from the current iterate."""
        if self._inner is not None:
            self._inner.solve()
        else:
            res = self._wrapper.solve(raise_error=False)
            self._info, self._solution = res.info, res

    @property
    def info(self):
        """Return the report of the last solve."""
        return self._inner.info if self._inner is not None else self._info

    @property
    def solution(self):
        """Return the solution of the last solve (``x``, ``y``)."""
        return self._inner.solution if self._inner is not None else self._solution
