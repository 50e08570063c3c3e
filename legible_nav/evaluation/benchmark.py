"""
Planning-time benchmark: this package side by side with the modelling-language reference.

``python -m legible_nav bench [--quick] [--json] [--plot PNG] [--profile]``

1. Problems: robot observations recorded from seeded closed-loop episodes (head-on runs
   against simulated IBR humans, and every scenario file in ``config/scenarios/``). Each
   episode's observations are replayed in order by a fresh planner of each kind, so each
   planner sees exactly the closed loop's sequence of problems and keeps its own warm starts.
2. Side by side: this package (``planner.Planner``: OSQP, fixed sparsity, SQP on the budget)
   and ``reference_planner.ReferencePlanner`` (the same IBR schedule, every subproblem a
   compiled CVXPY problem with Parameters solved by ECOS, the budget the exact quadratic
   constraint). Per planning step: wall time of ``plan()`` for both, their ratio, the largest
   difference of the two robot plans over the horizon and of the first commands, and
   ``osqp_fraction``: OSQP's own time in the step (update + solve, ``info.run_time``) over
   the step's wall time.
3. Scaling: this package alone on closed-loop episodes with 1, 2, 4 interacting humans
   (constant-velocity simulated humans, so the episodes stay cheap), 0, 4, 16 peripheral
   agents and horizons 25 and 50: one row per case.

Heavy imports (CVXPY, matplotlib) happen only inside functions.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import platform
import time
from typing import Any, Callable, Iterator

from legible_nav.core.datatypes import Observation, PlanResult
from legible_nav.core.params import method_preset, PlannerParams, with_overrides
from legible_nav.core.planner import Planner
from legible_nav.evaluation.store import json_ready
from legible_nav.sim.scenarios import AgentSpec, head_on, load_scenario_file, Scenario
import numpy as np


# Seeded problem set. Head-on runs: both rotation signs, small and large angles.
HEAD_ON_RUNS = (0, 25, 60, 100, 140, 175)
QUICK_HEAD_ON_RUNS = (25, 140)
QUICK_STEPS = 12                   # steps per episode with --quick
SCALING_HUMANS = (1, 2, 4)
SCALING_PERIPHERAL = (0, 4, 16)
SCALING_HORIZONS = (25, 50)
SCALING_STEPS = 30                 # closed-loop steps per scaling case
QUICK_SCALING_STEPS = 3
SCENARIO_DIR = Path(__file__).resolve().parents[1] / 'config' / 'scenarios'


@dataclass
class StepRecord:
    """One planning step of one planner."""

    wall_ms: float
    cpu_ms: float          # this thread's CPU time: what the step costs on a quiet machine
    osqp_ms: float
    states: np.ndarray
    control: np.ndarray
    mode: str


@dataclass
class Episode:
    """The recorded observations of one closed-loop episode."""

    name: str
    observations: list[Observation] = field(default_factory=list)


class _Recorder:
    """A robot policy that plans with ``inner`` and keeps a copy of every observation."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.observations: list[Observation] = []

    def reset(self) -> None:
        self.inner.reset()
        self.observations = []

    def plan(self, obs: Observation) -> PlanResult:
        self.observations.append(dataclasses.replace(
            obs, robot_state=obs.robot_state.copy(), robot_goal=obs.robot_goal.copy(),
            human_states=obs.human_states.copy(),
            human_goals=None if obs.human_goals is None else obs.human_goals.copy(),
            peripheral_states=obs.peripheral_states.copy()))
        return self.inner.plan(obs)


class _Timed:
    """A robot policy that plans with ``inner`` and keeps each step's wall and CPU time."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.wall_ms: list[float] = []
        self.cpu_ms: list[float] = []

    def reset(self) -> None:
        self.inner.reset()

    def plan(self, obs: Observation) -> PlanResult:
        cpu = time.thread_time()
        tic = time.perf_counter()
        result = self.inner.plan(obs)
        self.wall_ms.append(1e3 * (time.perf_counter() - tic))
        self.cpu_ms.append(1e3 * (time.thread_time() - cpu))
        return result


def record_episode(scenario: Scenario, human_model: str, seed: int,
                   steps: int | None = None, params: PlannerParams | None = None) -> Episode:
    """Run a closed-loop episode (robot: this package) and keep the robot's observations."""
    from legible_nav.sim.world import run_episode
    if steps is not None:
        scenario = dataclasses.replace(scenario, duration=steps * 0.1)
    recorder = _Recorder(Planner(params or method_preset('ours')))
    run_episode(scenario, recorder, human_model, seed=seed, method='ours')
    return Episode(scenario.name, recorder.observations)


def replay(planner: Any, episode: Episode) -> list[StepRecord]:
    """Plan every observation of ``episode`` in order with a reset ``planner``."""
    planner.reset()
    out = []
    for obs in episode.observations:
        cpu = time.thread_time()
        tic = time.perf_counter()
        result = planner.plan(obs)
        wall = 1e3 * (time.perf_counter() - tic)
        cpu = 1e3 * (time.thread_time() - cpu)
        out.append(StepRecord(wall, cpu, float(result.diagnostics.osqp_ms),
                              result.robot_states.copy(), result.control.copy(),
                              result.diagnostics.mode))
    return out


def stats(values: list[float] | np.ndarray) -> dict[str, float]:
    """Median, p95 and max (ms)."""
    v = np.asarray(values, float)
    if not v.size:
        return {'median_ms': math.nan, 'p95_ms': math.nan, 'max_ms': math.nan}
    return {'median_ms': float(np.median(v)), 'p95_ms': float(np.percentile(v, 95)),
            'max_ms': float(np.max(v))}


def problem_set(quick: bool, seed: int) -> list[tuple[Scenario, str, int, int | None]]:
    """(scenario, human model, seed, steps) of every episode to record."""
    runs = QUICK_HEAD_ON_RUNS if quick else HEAD_ON_RUNS
    steps = QUICK_STEPS if quick else None
    cases = [(head_on(i), 'ibr', seed + i, steps) for i in runs]
    # the scenario files bring new problem shapes, which the reference compiles anew (~1 s
    # each): left out of the quick set
    files = sorted(SCENARIO_DIR.glob('*.yaml')) if SCENARIO_DIR.is_dir() and not quick else []
    for k, path in enumerate(files):
        cases.append((load_scenario_file(path), 'ibr', seed + 1000 + k, None))
    return cases


def compare(episodes: list[Episode], make_ours: Callable[[], Any],
            make_reference: Callable[[], Any] | None) -> dict[str, Any]:
    """Replay every episode with both planners; return per-step arrays and summaries."""
    ours_steps: list[StepRecord] = []
    ref_steps: list[StepRecord] = []
    names: list[str] = []
    compile_s = 0.0
    ours, ref = make_ours(), (make_reference() if make_reference else None)
    for ep in episodes:
        ours_steps += replay(ours, ep)
        names += [ep.name] * len(ep.observations)
        if ref is not None:
            compile_s += ref.warm_up(ep.observations[0])
            ref_steps += replay(ref, ep)
    ours_ms = np.array([s.wall_ms for s in ours_steps])
    osqp_ms = np.array([s.osqp_ms for s in ours_steps])
    out: dict[str, Any] = {
        'steps': len(ours_steps),
        'ours': {**stats(ours_ms),
                 'cpu': stats([s.cpu_ms for s in ours_steps]),
                 'osqp_fraction': float(np.median(osqp_ms / ours_ms)),
                 'osqp_fraction_total': float(osqp_ms.sum() / ours_ms.sum()),
                 'osqp_median_ms': float(np.median(osqp_ms)),
                 'fallback_steps': sum(s.mode != 'planning' for s in ours_steps)},
        '_ours_ms': ours_ms,
        '_ours_cpu': np.array([s.cpu_ms for s in ours_steps]),
    }
    if ref is not None:
        ref_ms = np.array([s.wall_ms for s in ref_steps])
        plan_diff = np.array([float(np.max(np.hypot(*(a.states[:, :2] - b.states[:, :2]).T)))
                              for a, b in zip(ours_steps, ref_steps)])
        cmd_diff = np.array([float(np.max(np.abs(a.control - b.control)))
                             for a, b in zip(ours_steps, ref_steps)])
        out['reference'] = {**stats(ref_ms), 'cpu': stats([s.cpu_ms for s in ref_steps]),
                            'solver': 'ECOS via CVXPY (Parameters, DPP)',
                            'compile_s': compile_s,
                            'fallback_steps': sum(s.mode != 'planning' for s in ref_steps)}
        out['speedup'] = float(np.median(ref_ms) / np.median(ours_ms))
        ratio = ref_ms / ours_ms
        out['ratio'] = {'median': float(np.median(ratio)), 'p5': float(np.percentile(ratio, 5)),
                        'min': float(np.min(ratio))}
        out['max_plan_diff_m'] = float(np.max(plan_diff))
        out['median_plan_diff_m'] = float(np.median(plan_diff))
        out['p95_plan_diff_m'] = float(np.percentile(plan_diff, 95))
        out['max_first_command_diff'] = float(np.max(cmd_diff))
        out['median_first_command_diff'] = float(np.median(cmd_diff))
        out['_ref_ms'] = ref_ms
        out['_ref_cpu'] = np.array([s.cpu_ms for s in ref_steps])
        # per group: the head-on runs (one human, the paper's setting) and each scenario file
        groups = {'head-on (1 human)': np.array([n.startswith('head-on') for n in names])}
        for name in dict.fromkeys(n for n in names if not n.startswith('head-on')):
            groups[name] = np.array([n == name for n in names])
        out['by_problem'] = [
            {'problems': name, 'steps': int(mask.sum()),
             'ours_median_ms': float(np.median(ours_ms[mask])),
             'ours_p95_ms': float(np.percentile(ours_ms[mask], 95)),
             'ours_max_ms': float(np.max(ours_ms[mask])),
             'ours_cpu_median_ms': float(np.median([s.cpu_ms for s, m in zip(ours_steps, mask)
                                                    if m])),
             'osqp_fraction': float(np.median(osqp_ms[mask] / ours_ms[mask])),
             'reference_median_ms': float(np.median(ref_ms[mask])),
             'speedup': float(np.median(ref_ms[mask]) / np.median(ours_ms[mask])),
             'max_plan_diff_m': float(np.max(plan_diff[mask])),
             'max_first_command_diff': float(np.max(cmd_diff[mask]))}
            for name, mask in groups.items() if mask.any()]
    return out


def scaling_scenario(humans: int, peripheral: int, seed: int) -> Scenario:
    """
    Build a scaling case: the robot among walking humans and peripheral agents.

    Robot from (0, 0) to (10, 0) among ``humans`` walking across its path and ``peripheral``
    agents at seeded places and headings, all already moving.
    """
    rng = np.random.default_rng(seed)
    layouts = [((10.0, 0.2, math.pi, 1.0), (0.0, 0.2)),          # head-on
               ((6.0, -5.0, math.pi / 2, 1.0), (6.0, 5.0)),      # crossing from the right
               ((4.0, 5.0, -math.pi / 2, 1.0), (4.0, -5.0)),     # crossing from the left
               ((9.0, 3.0, -2.6, 1.0), (1.0, -2.0))]             # diagonal
    specs = tuple(AgentSpec.make(s, g) for s, g in layouts[:humans])
    periph = []
    while len(periph) < peripheral:
        p = rng.uniform([-2.0, -7.0], [12.0, 7.0])
        if np.hypot(*p) < 2.5:
            continue        # not on top of the robot's start
        periph.append(AgentSpec.make([p[0], p[1], rng.uniform(-math.pi, math.pi),
                                      rng.uniform(0.3, 1.2)]))
    return Scenario(name=f'scaling h{humans} p{peripheral}',
                    robot=AgentSpec.make([0.0, 0.0, 0.0, 0.5], [10.0, 0.0]),
                    humans=specs, peripheral=tuple(periph), duration=5.0)


def scaling(quick: bool, seed: int) -> list[dict[str, Any]]:
    """Closed-loop planning time of this package per (humans, peripheral, horizon) case."""
    from legible_nav.sim.world import run_episode
    steps = QUICK_SCALING_STEPS if quick else SCALING_STEPS
    rows = []
    for horizon in SCALING_HORIZONS:
        params = with_overrides(method_preset('ours'), {'horizon': horizon})
        for n_h in SCALING_HUMANS:
            for n_p in SCALING_PERIPHERAL:
                scenario = dataclasses.replace(scaling_scenario(n_h, n_p, seed),
                                               duration=(steps + 1) * params.dt)
                policy = _Timed(Planner(params))
                run_episode(scenario, policy, 'constant_velocity', seed=seed, method='ours')
                # the first step sets up every QP (a one-off per episode): not a typical step
                cpu = stats(policy.cpu_ms[1:])
                rows.append({'humans': n_h, 'peripheral': n_p, 'horizon': horizon,
                             **stats(policy.wall_ms[1:]),
                             'cpu_median_ms': cpu['median_ms'], 'cpu_p95_ms': cpu['p95_ms'],
                             'cpu_max_ms': cpu['max_ms'],
                             'first_step_ms': float(policy.wall_ms[0]),
                             'steps': len(policy.wall_ms) - 1})
    return rows


@contextlib.contextmanager
def _observed_solves(after: Callable[[Any, Any, float], None]) -> Iterator[None]:
    """
    Call ``after(qp, solution, seconds)`` after every QP solve in the block.

    Every solve, of one agent or of agents side by side, runs ``TrajectoryQP._solve``; the
    solution passed on is the first block's (status and OSQP's counts are the QP's).
    """
    from legible_nav.core import qp as qp_module
    original = qp_module.TrajectoryQP._solve

    def observed(self, *args, **kwargs):
        tic = time.perf_counter()
        result = original(self, *args, **kwargs)
        after(self, result[2][0], time.perf_counter() - tic)
        return result

    qp_module.TrajectoryQP._solve = observed
    try:
        yield
    finally:
        qp_module.TrajectoryQP._solve = original


def split_ours(episodes: list[Episode], make_ours: Callable[[], Any]) -> dict[str, float]:
    """
    Split this package's step time (ms per step, median over steps) without a profiler.

    ``TrajectoryQP._solve`` is wrapped to read OSQP's own clocks after each solve (its ADMM
    iterations, ``solve_time``; its KKT refactorisation on a matrix update, ``update_time``)
    and the time spent in ``solve`` around them (numpy assembly of the QP data and the exact
    plan clean-up); the rest of ``plan()`` is the SCP/IBR/planner logic.
    """
    acc = {'solve': 0.0, 'osqp_solve': 0.0, 'osqp_update': 0.0, 'qps': 0, 'iterations': 0}

    def timed(qp, sol, seconds: float) -> None:
        acc['solve'] += seconds
        if qp._solver is not None:
            info = qp._solver.info
            acc['osqp_solve'] += info.solve_time
            acc['osqp_update'] += info.update_time
        acc['qps'] += 1
        acc['iterations'] += sol.iterations

    rows = []
    with _observed_solves(timed):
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
    import osqp
    import scipy.sparse as sp
    from legible_nav.core.datatypes import SOLVED_STATUSES
    errors: list[float] = []
    unsolved = [0]

    def checked(qp, sol, _seconds: float) -> None:
        if sol.status not in SOLVED_STATUSES or qp._solver is None:
            return
        lam = qp._last_lam
        px = qp.px_base + lam * qp.px_hess if lam > 0 else qp.px_base
        exact = osqp.OSQP()
        exact.setup(sp.csc_matrix((px, qp.p_indices, qp.p_indptr), shape=(qp.n, qp.n)),
                    qp.q.copy(), sp.csc_matrix((qp.ax, qp.a_indices, qp.a_indptr),
                                               shape=(qp.m, qp.n)),
                    qp.lo.copy(), qp.hi.copy(), verbose=False, eps_abs=1e-10,
                    eps_rel=1e-10, max_iter=200000, polishing=True)
        res = exact.solve(raise_error=False)
        if res.info.status != 'solved':
            unsolved[0] += 1
            return
        n_pos = 4 * qp.N        # each block's states come first in its variables
        ours = qp._solver.solution.x.reshape(qp.B, -1)[:, :n_pos].reshape(qp.B, qp.N, 4)
        ref = res.x.reshape(qp.B, -1)[:, :n_pos].reshape(qp.B, qp.N, 4)
        errors.append(1e3 * float(np.abs(ours[..., :2] - ref[..., :2]).max()))

    with _observed_solves(checked):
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
    import cProfile
    import pstats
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
    st = pstats.Stats(prof)
    groups = {'OSQP solve (ADMM iterations)': 0.0,
              'OSQP update (KKT refactorisation)': 0.0,
              'OSQP update (vectors)': 0.0}
    own: dict[str, float] = {}
    for (filename, _line, name), (_cc, _nc, tottime, _ct, _callers) in st.stats.items():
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
    total = sum(groups.values())
    out = {k: 1e3 * v / n_steps for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}
    out['total (under cProfile)'] = 1e3 * total / n_steps
    return out


def machine() -> dict[str, Any]:
    """Describe the machine the numbers were measured on."""
    model = platform.processor() or ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpu': model, 'cores': os.cpu_count(), 'python': platform.python_version(),
            'load_avg_1m': os.getloadavg()[0]}


def plot_distribution(ours_ms: np.ndarray, ref_ms: np.ndarray | None, path: str,
                      ours_cpu: np.ndarray | None = None, ref_cpu: np.ndarray | None = None,
                      note: str = '') -> str:
    """Histograms (log time axis) of both planners' per-step wall time, CPU time outlined."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    data = [d for d in (ours_ms, ref_ms, ours_cpu, ref_cpu) if d is not None]
    lo = max(min(float(np.min(d)) for d in data) * 0.8, 1e-2)
    hi = max(float(np.max(d)) for d in data) * 1.25
    bins = np.geomspace(lo, hi, 70)
    ax.hist(ours_ms, bins=bins, alpha=0.6, color='C0', label=f'legible_nav (OSQP), wall: '
            f'median {np.median(ours_ms):.1f} ms')
    if ours_cpu is not None:
        ax.hist(ours_cpu, bins=bins, histtype='step', color='C0', lw=1.5,
                label=f'legible_nav, CPU time: median {np.median(ours_cpu):.1f} ms')
    if ref_ms is not None:
        ax.hist(ref_ms, bins=bins, alpha=0.6, color='C1', label=f'reference (CVXPY + ECOS), '
                f'wall: median {np.median(ref_ms):.0f} ms')
    if ref_cpu is not None:
        ax.hist(ref_cpu, bins=bins, histtype='step', color='C1', lw=1.5,
                label=f'reference, CPU time: median {np.median(ref_cpu):.0f} ms')
    ax.set_xscale('log')
    ax.set_xlabel('planning time per MPC step (ms)')
    ax.set_ylabel('steps')
    ax.set_title(f'{len(ours_ms)} planning steps, each solved by both planners{note}',
                 fontsize=9)
    ax.legend(loc='upper center', fontsize=7.5)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return str(path)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `bench`."""
    parser.add_argument('--quick', action='store_true',
                        help=f'a small problem set ({len(QUICK_HEAD_ON_RUNS)} head-on runs x '
                        f'{QUICK_STEPS} steps, no scenario files, {QUICK_SCALING_STEPS} '
                        'steps per scaling case): under a minute')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--seed', type=int, default=0, help='base seed of the episodes')
    parser.add_argument('--no-reference', action='store_true',
                        help='skip the CVXPY + ECOS reference planner')
    parser.add_argument('--no-scaling', action='store_true', help='skip the scaling table')
    parser.add_argument('--plot', metavar='PNG',
                        help='write the planning-time distribution of both planners here')
    parser.add_argument('--profile', action='store_true',
                        help='add where one step of this package spends its time (cProfile)')
    parser.add_argument('--accuracy', action='store_true',
                        help='add how close every QP answer is to the same QP solved to 1e-10')
    parser.add_argument('--node', type=int, default=0, metavar='STEPS',
                        help='also time the ROS planner node end to end (timer to cmd_vel) '
                        'for this many planning steps against the simulator node (needs '
                        'rclpy; 1000 steps take about 3 minutes)')


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print a report (or JSON)."""
    tic = time.perf_counter()
    load_start = os.getloadavg()[0]
    cases = problem_set(args.quick, args.seed)
    episodes = [record_episode(sc, model, seed, steps) for sc, model, seed, steps in cases]
    make_reference = None
    if not args.no_reference:
        from legible_nav.evaluation.reference_planner import ReferencePlanner
        make_reference = ReferencePlanner
    result = compare(episodes, Planner, make_reference)
    ours_ms, ref_ms = result.pop('_ours_ms'), result.pop('_ref_ms', None)
    ours_cpu, ref_cpu = result.pop('_ours_cpu'), result.pop('_ref_cpu', None)
    if not args.no_scaling:
        result['scaling'] = scaling(args.quick, args.seed)
    if args.profile:
        result['split_ms_per_step'] = split_ours(episodes, Planner)
        result['profile_ms_per_step'] = profile_ours(episodes, Planner)
    if args.accuracy:
        result['qp_accuracy'] = qp_accuracy(episodes, Planner)
    if args.plot:
        result['plot'] = plot_distribution(
            ours_ms, ref_ms, args.plot, ours_cpu, ref_cpu,
            f' (load {load_start:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)')
    if args.node > 0:
        from legible_nav.nodes.bench_node import node_benchmark
        result['node'] = node_benchmark(args.node)
    info = machine()
    info['load_avg_1m_start'] = load_start
    result['machine'] = info
    result['problems'] = [f'{ep.name} ({len(ep.observations)} steps)' for ep in episodes]
    result['quick'] = bool(args.quick)
    result['wall_s'] = time.perf_counter() - tic
    if args.json:
        print(json.dumps(json_ready(result)))
    else:
        print(report(result))
    return 0


def report(r: dict[str, Any]) -> str:
    """Format the human-readable tables."""
    m = r['machine']
    lines = [f"legible_nav planning-time benchmark ({'quick' if r['quick'] else 'full'}): "
             f"{r['steps']} planning steps from {len(r['problems'])} episodes",
             f"machine: {m['cpu']}, {m['cores']} cores, load {m['load_avg_1m_start']:.2f} "
             f"-> {m['load_avg_1m']:.2f}", '',
             '| planner | median ms | p95 ms | max ms |', '|---|---|---|---|']
    o = r['ours']
    lines.append(f"| legible_nav (OSQP) | {o['median_ms']:.2f} | {o['p95_ms']:.2f} | "
                 f"{o['max_ms']:.2f} |")
    lines.append(f"| legible_nav, CPU time | {o['cpu']['median_ms']:.2f} | "
                 f"{o['cpu']['p95_ms']:.2f} | {o['cpu']['max_ms']:.2f} |")
    if 'reference' in r:
        f = r['reference']
        lines.append(f"| reference (CVXPY + ECOS) | {f['median_ms']:.1f} | {f['p95_ms']:.1f} | "
                     f"{f['max_ms']:.1f} |")
        lines.append(f"| reference, CPU time | {f['cpu']['median_ms']:.1f} | "
                     f"{f['cpu']['p95_ms']:.1f} | {f['cpu']['max_ms']:.1f} |")
        lines += ['', f"speedup (reference median / ours median): {r['speedup']:.1f}; "
                  f"per-step ratio median {r['ratio']['median']:.1f}, "
                  f"min {r['ratio']['min']:.1f}",
                  f"plan difference: max {1e3 * r['max_plan_diff_m']:.2f} mm, p95 "
                  f"{1e3 * r['p95_plan_diff_m']:.3f} mm, median "
                  f"{1e3 * r['median_plan_diff_m']:.3f} mm; first command: max "
                  f"{r['max_first_command_diff']:.2e}",
                  f"reference compile time: {f['compile_s']:.1f} s (once per shape)"]
    lines.append(f"osqp_fraction (OSQP's own time / step time): median "
                 f"{o['osqp_fraction']:.2f}, total {o['osqp_fraction_total']:.2f}")
    if 'by_problem' in r:
        lines += ['', '| problems | steps | ours median / p95 / max ms | ours CPU median ms | '
                  'osqp_fraction | reference median ms | speedup | max plan diff mm |',
                  '|---|---|---|---|---|---|---|---|']
        for g in r['by_problem']:
            lines.append(f"| {g['problems']} | {g['steps']} | {g['ours_median_ms']:.2f} / "
                         f"{g['ours_p95_ms']:.2f} / {g['ours_max_ms']:.2f} | "
                         f"{g['ours_cpu_median_ms']:.2f} | {g['osqp_fraction']:.2f} | "
                         f"{g['reference_median_ms']:.1f} | {g['speedup']:.1f} | "
                         f"{1e3 * g['max_plan_diff_m']:.2f} |")
    if 'scaling' in r:
        lines += ['', '| humans | peripheral | horizon | median ms | p95 ms | max ms | '
                  'CPU median ms | CPU p95 ms | CPU max ms |',
                  '|---|---|---|---|---|---|---|---|---|']
        for row in r['scaling']:
            lines.append(f"| {row['humans']} | {row['peripheral']} | {row['horizon']} | "
                         f"{row['median_ms']:.2f} | {row['p95_ms']:.2f} | "
                         f"{row['max_ms']:.2f} | {row['cpu_median_ms']:.2f} | "
                         f"{row['cpu_p95_ms']:.2f} | {row['cpu_max_ms']:.2f} |")
    if 'split_ms_per_step' in r:
        lines += ['', '| where a step goes (OSQP clocks, no profiler; medians) | ms per step |',
                  '|---|---|']
        for k, v in r['split_ms_per_step'].items():
            lines.append(f'| {k} | {v:.2f} |')
    if 'profile_ms_per_step' in r:
        lines += ['', '| where a step goes (cProfile) | ms per step |', '|---|---|']
        for k, v in r['profile_ms_per_step'].items():
            lines.append(f'| {k} | {v:.3f} |')
    if 'qp_accuracy' in r:
        a = r['qp_accuracy']
        lines += ['', f"every QP answer against the same QP solved to 1e-10 ({a['qps']} QPs, "
                  f"{a['exact_unsolved']} not solved exactly): position difference max "
                  f"{a['max_mm']:.3f} mm, p99 {a['p99_mm']:.3f} mm, "
                  f"median {a['median_mm']:.4f} mm"]
    if 'node' in r:
        n = r['node']
        t = n['timer_to_cmd_vel']
        lines += ['', f"planner node end to end ({n['steps']} steps, {n['episodes']} simulator "
                  f"episodes, {n['rate_hz']:g} Hz): timer to cmd_vel median {t['median_ms']:.2f} "
                  f"ms, p95 {t['p95_ms']:.2f} ms, max {t['max_ms']:.2f} ms; deadline "
                  f"({n['deadline_ms']:g} ms) overruns {n['deadline_overruns']} "
                  f"({n['overruns_per_1000_steps']:.1f} per 1,000 steps); timer start jitter "
                  f"p95 {n['timer_start_jitter_ms']['p95']:.2f} ms",
                  f"  CPU time of the callback: median {n['callback_cpu']['median_ms']:.2f} ms, "
                  f"p95 {n['callback_cpu']['p95_ms']:.2f} ms, max "
                  f"{n['callback_cpu']['max_ms']:.2f} ms; CPU above the deadline: "
                  f"{n['cpu_overruns']}"]
    if 'plot' in r:
        lines.append(f"\nplot: {r['plot']}")
    lines.append(f"wall time {r['wall_s']:.1f} s")
    return '\n'.join(lines)
