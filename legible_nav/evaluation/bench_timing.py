"""
The benchmark's timing: both planners on the recorded problems, and the scaling cases.

``compare`` replays every recorded episode with a fresh planner of each kind and times each
``plan()`` (wall and this thread's CPU time); ``scaling`` times this package closed loop on
the scaling cases. Every median / p95 / max is ``metrics.timing_stats``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Callable

from legible_nav.core.datatypes import Observation, PlanResult
from legible_nav.core.params import method_preset
from legible_nav.core.planner import Planner
from legible_nav.evaluation.bench_problems import Episode, scaling_cases
from legible_nav.evaluation.metrics import timing_stats
from legible_nav.sim.world import run_episode
import numpy as np


@dataclass
class StepRecord:
    """One planning step of one planner."""

    wall_ms: float
    cpu_ms: float          # this thread's CPU time: what the step costs on a quiet machine
    osqp_ms: float
    states: np.ndarray
    control: np.ndarray
    mode: str


class _StepTimer:
    """A robot policy that plans with ``inner`` and keeps each step's wall and CPU time."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.wall_ms: list[float] = []
        self.cpu_ms: list[float] = []
        self.cut: list[bool] = []       # whether the deadline cut the step's IBR short

    def reset(self) -> None:
        self.inner.reset()

    def plan(self, obs: Observation) -> PlanResult:
        cpu = time.thread_time()
        tic = time.perf_counter()
        result = self.inner.plan(obs)
        self.wall_ms.append(1e3 * (time.perf_counter() - tic))
        self.cpu_ms.append(1e3 * (time.thread_time() - cpu))
        self.cut.append(result.diagnostics.deadline_cut)
        return result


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


def ms_stats(values: list[float] | np.ndarray) -> dict[str, float]:
    """Median, p95 and max (ms) as 'median_ms', 'p95_ms', 'max_ms' (NaN without values)."""
    return timing_stats(values, '{}_ms', math.nan)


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
        'ours': {**ms_stats(ours_ms),
                 'cpu': ms_stats([s.cpu_ms for s in ours_steps]),
                 'osqp_fraction': float(np.median(osqp_ms / ours_ms)),
                 'osqp_fraction_total': float(osqp_ms.sum() / ours_ms.sum()),
                 'osqp_median_ms': float(np.median(osqp_ms)),
                 'fallback_steps': sum(s.mode != 'planning' for s in ours_steps)},
        '_ours_ms': ours_ms,
        '_ours_cpu': np.array([s.cpu_ms for s in ours_steps]),
    }
    if ref is not None:
        out.update(_against_reference(ours_steps, ours_ms, osqp_ms, ref_steps, names,
                                      compile_s))
    return out


def compare_safety(episodes: list[Episode]) -> dict[str, Any]:
    """
    Replay every episode with ``ours`` and ``ours_safe`` (the safety behaviour on).

    The two alternate, episode by episode and which goes first, so that the machine's drift
    falls on both. Returns both planners' times, overall and for the head-on runs, and how
    often the safety behaviour acted.
    """
    planners = {'off': Planner(method_preset('ours')), 'on': Planner(method_preset('ours_safe'))}
    steps: dict[str, list[StepRecord]] = {'off': [], 'on': []}
    names: list[str] = []
    acted = {'replanned': 0, 'guard_brake': 0, 'guard_stopped': 0}
    for k, ep in enumerate(episodes):
        for key in (('off', 'on') if k % 2 == 0 else ('on', 'off')):
            steps[key] += replay(planners[key], ep)
        names += [ep.name] * len(ep.observations)
        on = planners['on']
        on.reset()
        for obs in ep.observations:
            diag = on.plan(obs).diagnostics
            acted['replanned'] += diag.safety == 'replanned'
            acted['guard_brake'] += diag.guard == 'brake'
            acted['guard_stopped'] += diag.guard == 'stopped'
    head_on = np.array([n.startswith('head-on') for n in names])
    out: dict[str, Any] = {'steps': len(names), 'acted_steps': acted}
    for key, records in steps.items():
        ms = np.array([s.wall_ms for s in records])
        out[key] = {**ms_stats(ms), 'cpu': ms_stats([s.cpu_ms for s in records]),
                    'head_on': ms_stats(ms[head_on]), 'scenario_files': ms_stats(ms[~head_on])}
    return out


def _against_reference(ours_steps: list[StepRecord], ours_ms: np.ndarray,
                       osqp_ms: np.ndarray, ref_steps: list[StepRecord], names: list[str],
                       compile_s: float) -> dict[str, Any]:
    """
    Return the reference's times, the speed-up and the plans' differences, by group too.

    ``ours_ms`` and ``osqp_ms``: the wall and OSQP times of ``ours_steps``; ``names``: each
    step's episode name.
    """
    ref_ms = np.array([s.wall_ms for s in ref_steps])
    plan_diff = np.array([float(np.max(np.hypot(*(a.states[:, :2] - b.states[:, :2]).T)))
                          for a, b in zip(ours_steps, ref_steps)])
    cmd_diff = np.array([float(np.max(np.abs(a.control - b.control)))
                         for a, b in zip(ours_steps, ref_steps)])
    out: dict[str, Any] = {}
    out['reference'] = {**ms_stats(ref_ms), 'cpu': ms_stats([s.cpu_ms for s in ref_steps]),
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
         **timing_stats(ours_ms[mask], 'ours_{}_ms'),
         'ours_cpu_median_ms': float(np.median([s.cpu_ms for s, m in zip(ours_steps, mask)
                                                if m])),
         'osqp_fraction': float(np.median(osqp_ms[mask] / ours_ms[mask])),
         'reference_median_ms': float(np.median(ref_ms[mask])),
         'speedup': float(np.median(ref_ms[mask]) / np.median(ours_ms[mask])),
         'max_plan_diff_m': float(np.max(plan_diff[mask])),
         'max_first_command_diff': float(np.max(cmd_diff[mask]))}
        for name, mask in groups.items() if mask.any()]
    return out


def scaling(quick: bool, seed: int, cases: Callable = scaling_cases) -> list[dict[str, Any]]:
    """
    Closed-loop planning time of this package per (humans, peripheral, horizon) case.

    cases: ``scaling_cases`` or ``crowd_cases`` (bench_problems); the people walk at constant
    velocity.
    """
    rows = []
    for n_h, n_p, horizon, params, scenario in cases(quick, seed):
        policy = _StepTimer(Planner(params))
        run_episode(scenario, policy, 'constant_velocity', seed=seed, method='ours')
        # the first step sets up every QP (a one-off per episode): not a typical step
        rows.append({'humans': n_h, 'peripheral': n_p, 'horizon': horizon,
                     **ms_stats(policy.wall_ms[1:]),
                     **timing_stats(policy.cpu_ms[1:], 'cpu_{}_ms', math.nan),
                     'first_step_ms': float(policy.wall_ms[0]),
                     'steps': len(policy.wall_ms) - 1,
                     'deadline_ms': params.max_planning_ms,
                     'cut_steps': int(sum(policy.cut[1:]))})
    return rows
