"""
Inside this package's planning step: where its time goes, and how exact its QP answers are.

``observed_solves`` calls a function after every ``TrajectoryQP`` solve of the planner;
``split_ours`` reads OSQP's own clocks there (no profiler), ``qp_accuracy`` solves the same QP
again to 1e-10, and ``profile_ours`` groups a cProfile run by module. All three replay the
recorded episodes of ``bench_problems``.

``observed_solves`` wraps only TrajectoryQP's public ``solve`` and ``solve_blocks``. What is
read of a QP after its solve is in ``_osqp_info``, ``_qp_data`` and ``_osqp_primal``, the only
places that read the QP's OSQP session (``TrajectoryQP.session``).
"""

from __future__ import annotations

import contextlib
import cProfile
import math
from pathlib import Path
import pstats
import time
from typing import Any, Callable, Iterator

from legible_nav.core.datatypes import SOLVED_STATUSES
from legible_nav.core.qp import QPSolution, TrajectoryQP
from legible_nav.evaluation.bench_problems import Episode
from legible_nav.evaluation.bench_timing import replay
import numpy as np
import osqp
import scipy.sparse as sp


SolveObserver = Callable[[TrajectoryQP, QPSolution, float], None]


@contextlib.contextmanager
def observed_solves(after: SolveObserver) -> Iterator[None]:
    """
    Call ``after(qp, solution, seconds)`` after every QP solve in the block.

    Every solve, of one agent (``TrajectoryQP.solve``) or of agents side by side
    (``solve_blocks``), is observed once; the solution passed on is the first block's
    (status and OSQP's counts are the QP's).
    """
    originals = {'solve': TrajectoryQP.solve, 'solve_blocks': TrajectoryQP.solve_blocks}
    first_block = {'solve': lambda result: result,
                   'solve_blocks': lambda result: result[2][0]}

    def observed(name: str) -> Callable[..., Any]:
        original, solution = originals[name], first_block[name]

        def solve(self: TrajectoryQP, *args: Any, **kwargs: Any) -> Any:
            tic = time.perf_counter()
            result = original(self, *args, **kwargs)
            after(self, solution(result), time.perf_counter() - tic)
            return result
        return solve

    for name in originals:
        setattr(TrajectoryQP, name, observed(name))
    try:
        yield
    finally:
        for name, original in originals.items():
            setattr(TrajectoryQP, name, original)


def _osqp_info(qp: TrajectoryQP) -> Any | None:
    """Return OSQP's info of the last solve (None when the QP dropped its solver: a failure)."""
    return qp.session.info if qp.session.ready else None


def _qp_data(qp: TrajectoryQP) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix,
                                        np.ndarray, np.ndarray]:
    """Return (P, q, A, l, u) of the QP's last solve (the vectors copied)."""
    return qp.session.problem()


def _osqp_primal(qp: TrajectoryQP) -> np.ndarray:
    """Return OSQP's primal answer of the last solve (before the exact plan clean-up)."""
    return qp.session.solution.x


def split_ours(episodes: list[Episode], make_ours: Callable[[], Any]) -> dict[str, float]:
    """
    Split this package's step time (ms per step, median over steps) without a profiler.

    After each QP solve OSQP's own clocks are read (its ADMM iterations, ``solve_time``; its
    KKT refactorisation on a matrix update, ``update_time``), and the time spent in the
    solve around them (numpy assembly of the QP data and the exact plan clean-up); the rest
    of ``plan()`` is the SCP/IBR/planner logic.
    """
    acc = {'solve': 0.0, 'osqp_solve': 0.0, 'osqp_update': 0.0, 'qps': 0, 'iterations': 0}

    def timed(qp: TrajectoryQP, sol: QPSolution, seconds: float) -> None:
        acc['solve'] += seconds
        info = _osqp_info(qp)
        if info is not None:
            acc['osqp_solve'] += info.solve_time
            acc['osqp_update'] += info.update_time
        acc['qps'] += 1
        acc['iterations'] += sol.iterations

    rows = []
    with observed_solves(timed):
        planner = make_ours()
        for ep in episodes:
            planner.reset()
            for obs in ep.observations:
                for key in acc:
                    acc[key] = 0
                tic = time.perf_counter()
                planner.plan(obs)
                total = time.perf_counter() - tic
                rows.append([1e3 * total, 1e3 * acc['osqp_solve'], 1e3 * acc['osqp_update'],
                             1e3 * (acc['solve'] - acc['osqp_solve'] - acc['osqp_update']),
                             1e3 * (total - acc['solve']), acc['qps'], acc['iterations']])
    med = np.median(np.array(rows), axis=0)
    return {'step total': float(med[0]),
            'OSQP solve (ADMM iterations)': float(med[1]),
            'OSQP update (KKT refactorisation after new matrix values)': float(med[2]),
            'Python/numpy in qp.TrajectoryQP._solve (QP data, exact plan)': float(med[3]),
            'Python/numpy outside the QPs (SCP, SQP, IBR, planner)': float(med[4]),
            'QPs per step': float(med[5]), 'OSQP iterations per step': float(med[6])}


def qp_accuracy(episodes: list[Episode], make_ours: Callable[[], Any]) -> dict[str, float]:
    """
    How close every QP answer of the replayed steps is to the same QP solved exactly.

    After each successful solve the same data (P, q, A, l, u) go to a fresh OSQP at eps
    1e-10 with polishing, and the largest position difference of the two answers over the
    horizon is kept (mm).
    """
    errors: list[float] = []
    unsolved = [0]

    def checked(qp: TrajectoryQP, sol: QPSolution, _seconds: float) -> None:
        if sol.status not in SOLVED_STATUSES or _osqp_info(qp) is None:
            return
        p_mat, q, a_mat, lo, hi = _qp_data(qp)
        exact = osqp.OSQP()
        exact.setup(p_mat, q, a_mat, lo, hi, verbose=False, eps_abs=1e-10, eps_rel=1e-10,
                    max_iter=200000, polishing=True)
        res = exact.solve(raise_error=False)
        if res.info.status != 'solved':
            unsolved[0] += 1
            return
        n_pos = 4 * qp.N        # each block's states come first in its variables
        ours = _osqp_primal(qp).reshape(qp.B, -1)[:, :n_pos].reshape(qp.B, qp.N, 4)
        ref = res.x.reshape(qp.B, -1)[:, :n_pos].reshape(qp.B, qp.N, 4)
        errors.append(1e3 * float(np.abs(ours[..., :2] - ref[..., :2]).max()))

    with observed_solves(checked):
        planner = make_ours()
        for ep in episodes:
            replay(planner, ep)
    e = np.asarray(errors)
    return {'qps': int(e.size), 'exact_unsolved': unsolved[0],
            'max_mm': float(e.max()) if e.size else math.nan,
            'p99_mm': float(np.percentile(e, 99)) if e.size else math.nan,
            'median_mm': float(np.median(e)) if e.size else math.nan}


def profile_ours(episodes: list[Episode], make_ours: Callable[[], Any]) -> dict[str, float]:
    """Where one step's time goes (ms per step), from cProfile over every replayed step."""
    planner = make_ours()
    for ep in episodes[:1]:
        replay(planner, ep)          # OSQP set-up out of the way
    prof = cProfile.Profile()
    prof.enable()
    n_steps = 0
    for ep in episodes:
        replay(planner, ep)
        n_steps += len(ep.observations)
    prof.disable()
    groups = _profile_groups(pstats.Stats(prof))
    total = sum(groups.values())
    out = {k: 1e3 * v / n_steps for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}
    out['total (under cProfile)'] = 1e3 * total / n_steps
    return out


def _profile_groups(stats: pstats.Stats) -> dict[str, float]:
    """Own time (s) per group: OSQP's solve and updates, each legible_nav module, numpy."""
    groups = {'OSQP solve (ADMM iterations)': 0.0,
              'OSQP update (KKT refactorisation)': 0.0,
              'OSQP update (vectors)': 0.0}
    own: dict[str, float] = {}
    for (filename, _line, name), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():
        if 'osqp' in filename or name.startswith('<built-in method osqp'):
            if 'update_data_mat' in name:
                groups['OSQP update (KKT refactorisation)'] += tottime
            elif 'update_data_vec' in name:
                groups['OSQP update (vectors)'] += tottime
            elif 'solve' in name:
                groups['OSQP solve (ADMM iterations)'] += tottime
            continue
        if 'legible_nav' in filename:
            key = f'Python: {Path(filename).stem}.py'
        elif 'numpy' in filename or name.startswith(('<method', '<built-in method numpy')):
            key = 'numpy internals (called from the Python above)'
        else:
            key = 'other Python'
        own[key] = own.get(key, 0.0) + tottime
    groups.update(own)
    return groups
