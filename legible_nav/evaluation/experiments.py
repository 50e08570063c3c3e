"""
The paper's batch experiments (§V): many closed-loop episodes in parallel processes.

``python -m legible_nav experiment --methods ours,oc,vibr,sfm,hj --humans ibr,oc --runs 199
--jobs 2 --out DIR`` simulates every method against every human model and writes into DIR:

- ``runs.csv``: one row per episode (method, human model, run, scenario, seed, every metric of
  algorithm.md §8 for robot and human, planning-time stats), appended and flushed as each
  episode finishes. With several humans the ``human_*`` columns are the first human's (as
  ``episode_metrics``'s 'human'); MinDist is over all of them. Rerunning the same command
  resumes: rows already there are skipped, never duplicated (a half-written last line from a
  kill is dropped and its run redone).
- ``config.json``: every parameter of every planner, the seed, the package version and each
  command line that wrote to DIR (with its wall time and the machine load).
- ``traj/<group>.npz``: the executed trajectories of each (study, method, variant, human)
  group, so figures can be redrawn without rerunning (``--redraw``). While a batch runs they
  are kept one file per episode under ``traj/parts/`` and merged at the end.
- ``summary.md``: per method and human model the median and IQR of each metric next to the
  paper's values (``PAPER``), the heading and markup analyses and the timing.
- ``figures/``: the paper's Fig. 4, 5a, 5b and 6 (``legible_nav.evaluation.figures``).

Seeds and scenarios: run i (0-based) of a batch started with ``--seed S`` uses noise seed
S + i for every method and human model; without ``--scenario-file`` it is head-on scenario i
(``scenarios.head_on``, the reference CSV's order), so ``--runs`` is at most 199. With
``--scenario-file`` every run simulates that file's scenario with its own seed.

Markup study (Fig. 5a left): ``ours`` with ``ego.markup`` = 0.9, 1.0, 1.1 and
``ego.control_weights`` = (20, 20) (the robot's model of the human keeps the preset), on the
first ``--markup-runs`` runs of the main batch, same scenarios and seeds (default 50), against
the first human model listed (``--markup-human``).

Workers are spawned processes (spawn-safe: nothing but this module's top-level function
crosses the boundary). Work is handed out one run index at a time (all of that run's
episodes), so each worker builds one policy per (method, variant) and reuses it with
``reset()``, and computes each scenario's solo yardstick (``metrics.solo_convenience``) once.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from dataclasses import dataclass
import io
import json
import math
import os
from pathlib import Path
import platform
import queue
import shlex
import sys
import time
import traceback
from typing import Any, Iterable

import numpy as np


MAIN = 'main'
MARKUP = 'markup'
MARKUP_VALUES = (0.9, 1.0, 1.1)
MARKUP_CONTROL_WEIGHTS = (20.0, 20.0)
# The markup study's default: the batch's first 50 runs (same scenarios and seeds). The mean
# |dtheta/dt| curve is already smooth at 10 runs; 50 keeps the study at 150 episodes, a
# fraction of the main batch's 1990.
DEFAULT_MARKUP_RUNS = 50
HEAD_ON = 'head-on'

AGENT_METRICS = ('pi', 'd2g', 'acc', 'path_length', 'inconvenience', 'jerk',
                 'intent_reveal_time', 'time_to_goal')
ID_FIELDS = ('study', 'method', 'variant', 'human', 'run', 'scenario', 'seed')
KEY_FIELDS = ('study', 'method', 'variant', 'human', 'run', 'seed')
EPISODE_FIELDS = ('steps', 'n_humans', 'min_dist', 'min_ttc', 'equity_ratio')
TIMING_FIELDS = ('plan_ms_mean', 'plan_ms_median', 'plan_ms_p95', 'plan_ms_max',
                 'fallback_steps', 'episode_s')
FIELDS = (ID_FIELDS + EPISODE_FIELDS
          + tuple(f'{agent}_{m}' for agent in ('robot', 'human') for m in AGENT_METRICS)
          + TIMING_FIELDS)

# The paper's results (paper_results.md), READ OFF THE PAPER'S FIGURES: approximate (about
# +-10 % on medians, +-0.01 m on MinDist). Each entry is (median, q1, q3, min, max), None where
# the figure gives nothing readable. Keys: (human model, method) -> metric -> value.
PAPER: dict[tuple[str, str], dict[str, tuple]] = {
    ('ibr', 'sfm'): {'robot_pi': (1.3, 1.1, 1.8, 0.9, 2.8),
                     'human_pi': (12.6, 11.8, 13.7, 7.5, 21.3),
                     'robot_d2g': (4.07, None, None, 4.01, 4.19),
                     'human_d2g': (3.51, None, None, 3.32, 4.67),
                     'min_dist': (1.00, 0.96, 1.04, 0.17, None)},
    ('ibr', 'hj'): {'robot_pi': (10.5, 5.7, 15.0, 0.2, 28.7),
                    'human_pi': (8.5, 7.9, 9.1, 3.5, 12.4),
                    'robot_d2g': (7.2, None, None, 6.44, 7.82),
                    'human_d2g': (3.47, None, None, 3.38, 3.76),
                    'min_dist': (1.31, 1.14, 1.42, 0.94, 1.72)},
    ('ibr', 'oc'): {'robot_pi': (5.3, 4.9, 5.8, 4.3, 17.9),
                    'human_pi': (6.1, 5.9, 6.3, 4.2, 33.4),
                    'robot_d2g': (3.32, None, None, 3.29, 5.04),
                    'human_d2g': (3.38, None, None, 3.33, 6.03),
                    'min_dist': (1.00, None, None, 0.80, 1.08)},
    ('ibr', 'ours'): {'robot_pi': (5.0, 4.75, 5.4, 4.2, 7.9),
                      'human_pi': (5.4, 5.2, 5.7, 4.7, 7.4),
                      'robot_d2g': (3.38, None, None, 3.32, 3.54),
                      'human_d2g': (3.36, None, None, 3.32, 3.46),
                      'min_dist': (0.998, None, None, 0.97, 1.07)},
    ('oc', 'sfm'): {'robot_pi': (1.3, 1.1, 1.8, 0.8, 3.1),
                    'human_pi': (14.9, 14.1, 15.7, 10.0, 18.8),
                    'robot_d2g': (4.10, None, None, 3.92, 4.23),
                    'human_d2g': (3.65, None, None, 3.46, 4.79),
                    'min_dist': (1.00, None, None, 0.14, None)},
    ('oc', 'hj'): {'robot_pi': (10.3, 5.5, 14.7, 0.15, 19.5),
                   'human_pi': (10.3, 9.6, 10.9, 5.5, 18.3),
                   'robot_d2g': (7.24, None, None, 6.45, 7.82),
                   'human_d2g': (3.58, None, None, 3.45, 4.26),
                   'min_dist': (1.28, 1.00, 1.50, 0.98, 1.70)},
    ('oc', 'oc'): {'robot_pi': (5.9, 5.4, 6.5, 3.2, 29.0),
                   'human_pi': (6.3, 5.8, 6.7, 4.0, 13.6),
                   'robot_d2g': (3.35, None, None, 3.28, 5.57),
                   'human_d2g': (3.38, None, None, 3.30, 4.33),
                   'min_dist': (1.00, None, None, 0.98, 1.44)},
    ('oc', 'ours'): {'robot_pi': (5.6, 5.0, 6.1, 0.1, 7.9),
                     'human_pi': (6.3, 5.3, 7.6, 4.3, 18.7),
                     'robot_d2g': (3.38, None, None, 3.27, 3.50),
                     'human_d2g': (3.40, None, None, 3.28, 4.03),
                     'min_dist': (1.00, None, None, 1.00, 1.55)},
}
# Fig. 5a right, IBR human (also read off the figure): method -> (peak mean heading change
# (rad), time of the peak (s)); None where the paper gives no number.
PAPER_HEADING = {'ours': (0.107, 2.3), 'hj': (0.23, 2.8)}
# Fig. 5a left, R = diag(20, 20): markup -> (turning starts (s), peak |dtheta/dt| (rad/s),
# time of the peak (s)), read off the figure.
PAPER_MARKUP = {1.1: (1.1, 0.245, 1.65), 1.0: (1.1, 0.197, 1.6), 0.9: (1.3, 0.138, 2.0)}
# The authors' logged mean planning time per robot step (Julia, JuMP + ECOS), ms.
PAPER_PLANNING_MS = (82.0, 100.0)


@dataclass(frozen=True)
class RunSpec:
    """One episode of a batch: which policy, against which human, which run and seed."""

    study: str
    method: str
    variant: str          # canonical text of the planner overrides, '' for none
    overrides: tuple      # ((key, value), ...) the variant stands for
    human: str
    run: int
    seed: int

    @property
    def key(self) -> tuple[str, ...]:
        """Return what identifies the row in runs.csv."""
        return (self.study, self.method, self.variant, self.human, str(self.run),
                str(self.seed))


def variant_text(overrides: dict[str, Any]) -> str:
    """Canonical, readable text of planner overrides: 'k=v;k=v' with sorted keys."""
    return ';'.join(f'{k}={json.dumps(v)}' for k, v in sorted(overrides.items()))


def group_name(study: str, method: str, variant: str, human: str) -> str:
    """File-name-safe name of a (study, method, variant, human) group."""
    slug = ''.join(c if c.isalnum() or c in '.-' else '-' for c in variant).strip('-')
    return '__'.join(x for x in (study, method, slug, human) if x)


# ----------------------------------------------------------------------------- episodes

def build_scenario(settings: dict[str, Any], run: int):
    """Return the scenario of run ``run``: head-on scenario ``run`` or the file's."""
    from legible_nav.sim import scenarios
    if settings['scenario'] is None:
        scenario = scenarios.head_on(run)
    else:
        scenario = scenarios.scenario_from_dict(dict(settings['scenario']),
                                                name=settings['scenario'].get('name', 'file'))
    if settings.get('duration'):
        scenario = dataclasses.replace(scenario, duration=float(settings['duration']))
    return scenario


def robot_overrides(method: str, settings: dict[str, Any],
                    extra: Iterable[tuple[str, Any]] = ()) -> dict[str, Any]:
    """Return the overrides of ``method``: --set (IBR-planner methods only) and ``extra``."""
    from legible_nav.core.params import METHODS
    out: dict[str, Any] = {}
    if method in METHODS:
        out.update(settings.get('robot_overrides') or {})
    out.update(dict(extra))
    return out


def execute_run(spec: RunSpec, settings: dict[str, Any],
                policies: dict[tuple[str, str], Any]) -> tuple[dict[str, Any], dict]:
    """
    Simulate one episode; return its CSV row and its trajectories.

    ``policies`` caches one robot policy per (method, variant) across calls; run_episode
    resets it before every episode.
    """
    from legible_nav.evaluation.metrics import episode_metrics
    from legible_nav.sim.policies import make_robot_policy
    from legible_nav.sim.world import run_episode

    scenario = build_scenario(settings, spec.run)
    policy = policies.get((spec.method, spec.variant))
    if policy is None:
        policy = make_robot_policy(spec.method, dict(spec.overrides) or None)
        policies[(spec.method, spec.variant)] = policy
    start = time.perf_counter()
    result = run_episode(scenario, policy, spec.human, seed=spec.seed, method=spec.method,
                         noise=settings['noise'])
    metrics = episode_metrics(result)
    elapsed = time.perf_counter() - start
    row: dict[str, Any] = {
        'study': spec.study, 'method': spec.method, 'variant': spec.variant,
        'human': spec.human, 'run': spec.run, 'scenario': scenario.name, 'seed': spec.seed,
        'steps': metrics['steps'], 'n_humans': len(result.human_states),
        'min_dist': metrics['min_dist'], 'min_ttc': metrics['min_ttc'],
        'equity_ratio': metrics['equity_ratio'],
        'fallback_steps': metrics['fallback_steps'], 'episode_s': elapsed,
    }
    for agent in ('robot', 'human'):
        for name in AGENT_METRICS:
            row[f'{agent}_{name}'] = (metrics[agent] or {}).get(name)
    times = np.asarray(result.planning_ms, float)
    row['plan_ms_mean'] = float(times.mean()) if times.size else None
    row['plan_ms_median'] = metrics['planning_ms']['median']
    row['plan_ms_p95'] = metrics['planning_ms']['p95']
    row['plan_ms_max'] = metrics['planning_ms']['max']
    traj = {'robot_states': result.robot_states, 'human_states': result.human_states,
            'robot_controls': result.robot_controls, 'robot_goal': result.robot_goal,
            'human_goals': result.human_goals, 'dt': result.dt}
    return row, traj


def _worker_main(settings: dict[str, Any], tasks, results) -> None:
    """
    Spawned worker: run bundles of RunSpecs from ``tasks``, put each outcome on ``results``.

    Outcomes are ('ok', spec, (row, traj)), ('error', spec, traceback text) and, last,
    ('done', None, None).
    """
    policies: dict[tuple[str, str], Any] = {}
    try:
        while True:
            bundle = tasks.get()
            if bundle is None:
                break
            for spec in bundle:
                try:
                    results.put(('ok', spec, execute_run(spec, settings, policies)))
                except Exception:    # one bad run must not lose the others: report it
                    results.put(('error', spec, traceback.format_exc()))
    finally:
        results.put(('done', None, None))


# ----------------------------------------------------------------------------- storage

def cell(value: Any) -> str:
    """Format a CSV cell: '' for None and non-finite numbers, exact repr for floats."""
    if value is None:
        return ''
    if isinstance(value, (float, np.floating)):
        return repr(float(value)) if math.isfinite(value) else ''
    return str(value)


class RunsTable:
    """runs.csv: append one flushed row per episode; knows which runs are already done."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.done: set[tuple[str, ...]] = set()
        if path.exists():
            self._load()
        self._file = None

    def _load(self) -> None:
        raw = self.path.read_text()
        if raw and not raw.endswith('\n'):
            # A kill mid-write leaves a partial last line: drop it, that run is redone.
            raw = raw[:raw.rfind('\n') + 1]
            self.path.write_text(raw)
        reader = csv.DictReader(io.StringIO(raw))
        if reader.fieldnames is None:
            return
        if tuple(reader.fieldnames) != FIELDS:
            raise ValueError(f'{self.path} has other columns than this version writes '
                             f'({len(reader.fieldnames)} vs {len(FIELDS)}); use a new --out')
        for row in reader:
            self.done.add(tuple(row[k] for k in KEY_FIELDS))

    def append(self, row: dict[str, Any]) -> bool:
        """Write the row unless its run is already there; return whether it was written."""
        key = tuple(cell(row[k]) for k in KEY_FIELDS)
        if key in self.done:
            return False
        if self._file is None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            self._file = open(self.path, 'a', newline='')
            self._writer = csv.writer(self._file)
            if new:
                self._writer.writerow(FIELDS)
        self._writer.writerow([cell(row.get(k)) for k in FIELDS])
        self._file.flush()
        self.done.add(key)
        return True

    def close(self) -> None:
        """Close the file."""
        if self._file is not None:
            self._file.close()
            self._file = None


def read_runs(path: Path) -> list[dict[str, Any]]:
    """Rows of runs.csv with numbers parsed (None for empty cells)."""
    text_fields = {'study', 'method', 'variant', 'human', 'scenario'}
    rows = []
    with open(path, newline='') as f:
        for raw in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in raw.items():
                if k in text_fields:
                    row[k] = v
                elif v == '' or v is None:
                    row[k] = None
                else:
                    row[k] = float(v)
            for k in ('run', 'seed', 'steps', 'n_humans', 'fallback_steps'):
                if row.get(k) is not None:
                    row[k] = int(row[k])
            rows.append(row)
    return rows


def part_path(out: Path, spec: RunSpec) -> Path:
    """Where one episode's trajectories wait to be merged."""
    name = group_name(spec.study, spec.method, spec.variant, spec.human)
    return out / 'traj' / 'parts' / f'{name}__run{spec.run}__seed{spec.seed}.npz'


def save_part(out: Path, spec: RunSpec, traj: dict[str, Any]) -> None:
    """Write one episode's trajectories (atomically: a kill leaves no half file)."""
    path = part_path(out, spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.tmp.npz')
    np.savez_compressed(tmp, run=spec.run, seed=spec.seed, study=spec.study,
                        method=spec.method, variant=spec.variant, human=spec.human,
                        **{k: np.asarray(v) for k, v in traj.items()})
    os.replace(tmp, path)


def _stack_padded(arrays: list[np.ndarray], axis: int) -> np.ndarray:
    """Stack arrays that may differ in length along ``axis``, padding with NaN."""
    n = max(a.shape[axis] for a in arrays)
    out = []
    for a in arrays:
        pad = [(0, 0)] * a.ndim
        pad[axis] = (0, n - a.shape[axis])
        out.append(np.pad(a.astype(float), pad, constant_values=np.nan))
    return np.stack(out)


def merge_parts(out: Path) -> list[Path]:
    """
    Merge traj/parts/*.npz into one traj/<group>.npz per group; return the group files.

    Each group file holds runs (n,), seeds (n,), lengths (n,) (states per run), robot_states
    (n, T+1, 4), human_states (n, H, T+1, 4), robot_controls (n, T, 2), robot_goal (n, 3),
    human_goals (n, H, 3), dt, and the group's study, method, variant and human; runs shorter
    than the longest (a scenario with a goal tolerance) are NaN-padded.
    """
    parts_dir = out / 'traj' / 'parts'
    groups: dict[str, dict[tuple[int, int], dict[str, np.ndarray]]] = {}
    meta: dict[str, dict[str, str]] = {}
    part_files = sorted(parts_dir.glob('*.npz')) if parts_dir.exists() else []
    for f in part_files:
        if f.name.endswith('.tmp.npz'):
            continue
        with np.load(f) as z:
            data = {k: z[k] for k in z.files}
        name = group_name(str(data['study']), str(data['method']), str(data['variant']),
                          str(data['human']))
        meta[name] = {k: str(data[k]) for k in ('study', 'method', 'variant', 'human')}
        groups.setdefault(name, {})[(int(data['run']), int(data['seed']))] = data
    written = []
    for name, runs in groups.items():
        target = out / 'traj' / f'{name}.npz'
        if target.exists():
            for run_key, data in load_group_runs(target).items():
                runs.setdefault(run_key, data)
        keys = sorted(runs)
        items = [runs[k] for k in keys]
        tmp = target.with_suffix('.tmp.npz')
        np.savez_compressed(
            tmp, runs=np.array([k[0] for k in keys]), seeds=np.array([k[1] for k in keys]),
            lengths=np.array([len(d['robot_states']) for d in items]),
            robot_states=_stack_padded([d['robot_states'] for d in items], 0),
            human_states=_stack_padded([d['human_states'] for d in items], 1),
            robot_controls=_stack_padded([d['robot_controls'] for d in items], 0),
            robot_goal=np.stack([d['robot_goal'] for d in items]),
            human_goals=np.stack([d['human_goals'] for d in items]),
            dt=float(items[0]['dt']), **meta[name])
        os.replace(tmp, target)
        written.append(target)
    for f in part_files:
        f.unlink(missing_ok=True)
    if parts_dir.exists() and not any(parts_dir.iterdir()):
        parts_dir.rmdir()
    return written


def load_group_runs(path: Path) -> dict[tuple[int, int], dict[str, np.ndarray]]:
    """Read a group file back as {(run, seed): per-run arrays}, padding removed."""
    out = {}
    with np.load(path) as z:
        g = {k: z[k] for k in z.files}
    for i, (run, seed) in enumerate(zip(g['runs'], g['seeds'])):
        n = int(g['lengths'][i])
        out[(int(run), int(seed))] = {
            'run': run, 'seed': seed, 'dt': g['dt'],
            'robot_states': g['robot_states'][i, :n],
            'human_states': g['human_states'][i, :, :n],
            'robot_controls': g['robot_controls'][i, :n - 1],
            'robot_goal': g['robot_goal'][i], 'human_goals': g['human_goals'][i],
            **{k: g[k] for k in ('study', 'method', 'variant', 'human')}}
    return out


def load_trajectories(out: Path) -> dict[tuple[str, str, str, str], dict[str, Any]]:
    """
    Every stored episode: {(study, method, variant, human): {'runs': [...], ...}}.

    Reads the merged group files and any parts not merged yet (an interrupted batch).
    Values: dict with lists 'runs', 'seeds', 'robot_states', 'human_states', 'robot_goal',
    'human_goals' (ordered by run) and 'dt'.
    """
    per_group: dict[tuple[str, str, str, str], dict[tuple[int, int], dict]] = {}
    traj_dir = out / 'traj'
    files = sorted(traj_dir.glob('*.npz')) if traj_dir.exists() else []
    for f in files:
        if f.name.endswith('.tmp.npz'):
            continue
        for run_key, d in load_group_runs(f).items():
            g = tuple(str(d[k]) for k in ('study', 'method', 'variant', 'human'))
            per_group.setdefault(g, {})[run_key] = d
    parts = traj_dir / 'parts'
    for f in sorted(parts.glob('*.npz')) if parts.exists() else []:
        if f.name.endswith('.tmp.npz'):
            continue
        with np.load(f) as z:
            d = {k: z[k] for k in z.files}
        g = tuple(str(d[k]) for k in ('study', 'method', 'variant', 'human'))
        per_group.setdefault(g, {})[(int(d['run']), int(d['seed']))] = d
    result = {}
    for g, runs in per_group.items():
        keys = sorted(runs)
        result[g] = {
            'runs': [k[0] for k in keys], 'seeds': [k[1] for k in keys],
            'robot_states': [np.asarray(runs[k]['robot_states']) for k in keys],
            'human_states': [np.asarray(runs[k]['human_states']) for k in keys],
            'robot_goal': [np.asarray(runs[k]['robot_goal']) for k in keys],
            'human_goals': [np.asarray(runs[k]['human_goals']) for k in keys],
            'dt': float(runs[keys[0]]['dt'])}
    return result


# ----------------------------------------------------------------------------- config

def _describe_policy(method: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of a robot policy, for config.json."""
    from legible_nav.core.params import method_preset, METHODS, to_dict, with_overrides
    if method in METHODS:
        params = method_preset(method)
        if overrides:
            params = with_overrides(params, overrides)
        return {'planner': to_dict(params)}
    from legible_nav.sim.policies import make_robot_policy
    described: dict[str, Any] = {'overrides': overrides}
    try:
        policy = make_robot_policy(method, overrides or None)
    except ImportError as err:
        described['error'] = f'baseline not importable: {err}'
        return described
    described['class'] = type(policy).__name__
    for name in ('params', 'nominal'):
        value = getattr(policy, name, None)
        value = getattr(value, 'params', value)          # a Planner holds its params
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            described[name] = dataclasses.asdict(value)
    return described


def _describe_human(model: str) -> dict[str, Any]:
    from legible_nav.core.params import HUMAN_PLANNER_MODELS, human_preset, to_dict
    if model in HUMAN_PLANNER_MODELS:
        return {'planner': to_dict(human_preset(model))}
    return {'model': model}


def _versions() -> dict[str, str]:
    from legible_nav import __version__
    out = {'legible_nav': __version__, 'python': platform.python_version(),
           'numpy': np.__version__}
    for mod in ('scipy', 'osqp'):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:     # a missing version attribute must not stop a batch
            out[mod] = 'unknown'
    return out


def batch_settings(args: argparse.Namespace) -> dict[str, Any]:
    """Return what must be the same for every row of one DIR (checked when resuming)."""
    from legible_nav.sim.policies import parse_overrides
    from legible_nav.sim.scenarios import load_scenario_file
    scenario = None
    if args.scenario_file:
        scenario = load_scenario_file(args.scenario_file).to_dict()
    overrides = parse_overrides(args.set) if args.set else {}
    return {'scenario': scenario, 'seed': int(args.seed), 'noise': float(args.noise),
            'duration': float(args.duration) if args.duration else None,
            'robot_overrides': overrides,
            'markup_values': list(MARKUP_VALUES),
            'markup_control_weights': list(MARKUP_CONTROL_WEIGHTS)}


def write_config(out: Path, settings: dict[str, Any], specs: list[RunSpec],
                 invocation: dict[str, Any]) -> dict[str, Any]:
    """Create or extend config.json; refuse a DIR whose batch settings differ."""
    path = out / 'config.json'
    config: dict[str, Any] = {}
    if path.exists():
        try:
            config = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f'{path} is not valid JSON ({err}); use a new --out') from None
        old = config.get('batch', {})
        diff = [k for k in settings if json.dumps(old.get(k), sort_keys=True)
                != json.dumps(settings[k], sort_keys=True)]
        if diff:
            k = diff[0]
            raise ValueError(f'{out} holds a batch with other settings ({k}: '
                             f'{old.get(k)!r} there, {settings[k]!r} now); resume with the '
                             f'same settings or use a new --out')
    config['batch'] = settings
    config['seeds'] = ('run i uses noise seed seed + i; without a scenario file it is '
                       'head-on scenario i (scenarios.head_on, the reference CSV order)')
    policies = config.setdefault('policies', {})
    for spec in specs:
        name = spec.method + (f' [{spec.variant}]' if spec.variant else '')
        if name not in policies:
            policies[name] = _describe_policy(spec.method, dict(spec.overrides))
    humans = config.setdefault('humans', {})
    for model in sorted({s.human for s in specs}):
        humans.setdefault(model, _describe_human(model))
    config['versions'] = _versions()
    config.setdefault('invocations', []).append(invocation)
    _write_json(path, config)
    return config


def _write_json(path: Path, data: dict[str, Any]) -> None:
    from legible_nav.evaluation.store import json_ready
    tmp = path.with_suffix('.tmp')
    tmp.write_text(json.dumps(json_ready(data), indent=2, sort_keys=False) + '\n')
    os.replace(tmp, path)


def update_last_invocation(out: Path, fields: dict[str, Any]) -> None:
    """Add results (wall time, episodes, load) to the newest invocation in config.json."""
    path = out / 'config.json'
    config = json.loads(path.read_text())
    config['invocations'][-1].update(fields)
    _write_json(path, config)


# ----------------------------------------------------------------------------- batch

def plan_runs(methods: list[str], humans: list[str], runs: int, seed: int,
              settings: dict[str, Any], markup_runs: int = 0,
              markup_human: str | None = None) -> list[RunSpec]:
    """Every episode of the batch, main study first, in run order."""
    specs = []
    for i in range(runs):
        for method in methods:
            overrides = robot_overrides(method, settings)
            for human in humans:
                specs.append(RunSpec(MAIN, method, variant_text(overrides),
                                     tuple(sorted(overrides.items())), human, i, seed + i))
    for i in range(markup_runs):
        for mu in MARKUP_VALUES:
            overrides = robot_overrides('ours', settings, (
                ('ego.markup', mu), ('ego.control_weights', list(MARKUP_CONTROL_WEIGHTS))))
            specs.append(RunSpec(MARKUP, 'ours', variant_text(overrides),
                                 tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                                              for k, v in overrides.items())),
                                 markup_human or humans[0], i, seed + i))
    return specs


def _bundles(specs: list[RunSpec]) -> list[list[RunSpec]]:
    """Specs grouped by (study, run): one worker runs all episodes of a run index."""
    out: dict[tuple[str, int], list[RunSpec]] = {}
    for s in specs:
        out.setdefault((s.study, s.run), []).append(s)
    return list(out.values())


def prepare_baselines(methods: list[str]) -> None:
    """
    Build what a baseline needs once, before workers start (the HJ value table).

    Done in the parent so two workers never solve the same table at once; the workers then
    load it from the disk cache.
    """
    if 'hj' not in methods:
        return
    from legible_nav.sim.policies import make_robot_policy
    policy = make_robot_policy('hj')
    getattr(policy, 'table', None)      # loads the cached table, solving it first if missing


def run_batch(out: Path, specs: list[RunSpec], settings: dict[str, Any], jobs: int,
              progress: bool = True) -> dict[str, Any]:
    """Run every spec not yet in out/runs.csv; return counts, errors and wall times."""
    from tqdm import tqdm

    table = RunsTable(out / 'runs.csv')
    todo = [s for s in specs if s.key not in table.done]
    errors: list[tuple[RunSpec, str]] = []
    n_main = sum(1 for s in todo if s.study == MAIN)
    stats = {'episodes_requested': len(specs), 'episodes_skipped': len(specs) - len(todo),
             'episodes_run': 0, 'errors': errors, 'main_wall_s': None}
    start = time.perf_counter()
    bar = tqdm(total=len(todo), desc='episodes', unit='ep', disable=not progress,
               dynamic_ncols=True, file=sys.stderr)
    main_done = 0

    def record(kind: str, spec: RunSpec, payload: Any) -> None:
        nonlocal main_done
        if kind == 'ok':
            row, traj = payload
            save_part(out, spec, traj)      # the trajectory first: a row implies its data
            if table.append(row):
                stats['episodes_run'] += 1
        else:
            errors.append((spec, payload))
            bar.write(f'run failed: {spec.method} vs {spec.human} run {spec.run} seed '
                      f'{spec.seed}:\n{payload}')
        if spec.study == MAIN:
            main_done += 1
            if main_done == n_main:
                stats['main_wall_s'] = time.perf_counter() - start
        bar.update(1)

    try:
        if todo:
            prepare_baselines(sorted({s.method for s in todo}))
        if todo and jobs > 1:
            _run_parallel(todo, settings, jobs, record)
        elif todo:
            policies: dict[tuple[str, str], Any] = {}
            for spec in todo:
                try:
                    record('ok', spec, execute_run(spec, settings, policies))
                except Exception:   # report, keep going, rerun on resume
                    record('error', spec, traceback.format_exc())
    finally:
        bar.close()
        table.close()
    stats['wall_s'] = time.perf_counter() - start
    return stats


def _run_parallel(todo: list[RunSpec], settings: dict[str, Any], jobs: int, record) -> None:
    """Spawned workers pull run bundles; the parent alone writes rows as results arrive."""
    import multiprocessing as mp
    ctx = mp.get_context('spawn')
    tasks = ctx.Queue()
    results = ctx.Queue()
    bundles = _bundles(todo)
    jobs = max(1, min(jobs, len(bundles)))
    for bundle in bundles:
        tasks.put(bundle)
    for _ in range(jobs):
        tasks.put(None)
    workers = [ctx.Process(target=_worker_main, args=(settings, tasks, results),
                           name=f'legible_nav-experiment-{i}', daemon=True)
               for i in range(jobs)]
    for w in workers:
        w.start()
    finished = 0
    try:
        while finished < jobs:
            try:
                kind, spec, payload = results.get(timeout=1.0)
            except queue.Empty:
                dead = [w for w in workers if not w.is_alive() and w.exitcode not in (0, None)]
                if dead:
                    raise RuntimeError(f'worker {dead[0].name} died (exit code '
                                       f'{dead[0].exitcode}); rows written so far are kept, '
                                       f'rerun the command to resume') from None
                continue
            if kind == 'done':
                finished += 1
            else:
                record(kind, spec, payload)
        for w in workers:
            w.join(timeout=10)
    finally:
        for w in workers:
            if w.is_alive():
                w.terminate()
                w.join(timeout=5)
        # Unread bundles must not keep this process alive at exit (interrupted batch).
        tasks.cancel_join_thread()
        results.cancel_join_thread()
        tasks.close()
        results.close()


# ----------------------------------------------------------------------------- summary

def _values(rows: list[dict[str, Any]], field: str) -> np.ndarray:
    return np.array([r[field] for r in rows if r.get(field) is not None], float)


def _stat(values: np.ndarray) -> tuple[float, float, float, float, float] | None:
    if values.size == 0:
        return None
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return float(med), float(q1), float(q3), float(values.min()), float(values.max())


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return '–'
    if abs(x) >= 10 ** digits:
        return f'{x:.0f}'
    return f'{x:#.{digits}g}'.rstrip('.')     # keep trailing zeros: 1.00, not 1


def fmt_stat(stat: tuple | None, digits: int = 3, extremes: bool = True) -> str:
    """Format 'median [q1–q3], min–max' with the parts that exist."""
    if stat is None:
        return '–'
    med, q1, q3, lo, hi = stat
    text = _fmt(med, digits)
    if q1 is not None and q3 is not None:
        text += f' [{_fmt(q1, digits)}–{_fmt(q3, digits)}]'
    if extremes and lo is not None and hi is not None:
        text += f', {_fmt(lo, digits)}–{_fmt(hi, digits)}'
    elif extremes and lo is not None:
        text += f', min {_fmt(lo, digits)}'
    elif extremes and hi is not None:
        text += f', max {_fmt(hi, digits)}'
    return text


def passing_sign(robot: np.ndarray, humans: np.ndarray) -> float:
    """
    Return +1 when the nearest human passes on the robot's left, -1 on its right.

    The side is that of the human at the closest approach, seen along the robot's heading at
    0.1 s; turning away from it (right for a human on the left) makes room.
    """
    d = np.min([np.hypot(*(h[:, :2] - robot[:, :2]).T) for h in humans], axis=0)
    k = int(np.argmin(d))
    nearest = min(humans, key=lambda h: float(np.hypot(*(h[k, :2] - robot[k, :2]))))
    rel = nearest[k, :2] - robot[k, :2]
    th = robot[min(1, len(robot) - 1), 2]
    cross = math.cos(th) * rel[1] - math.sin(th) * rel[0]
    return 1.0 if cross >= 0 else -1.0


def heading_curves(trajs: dict, human: str, study: str = MAIN) -> dict[str, dict[str, Any]]:
    """
    Per method: robot heading minus its heading at 0.1 s, mean over runs.

    'mean' is the plain signed mean; it cancels between mirrored runs (head-on runs k and -k
    are mirror images, and the robot passes on mirrored sides). 'aligned' multiplies each
    run by -passing_sign first, so a turn away from the passing human (making room) counts
    positive in every run: the curve shows when and how much the robot turns aside, and an
    early turn the wrong way shows as negative.
    """
    from legible_nav.core.dynamics import wrap_angle
    out = {}
    for (st, method, variant, hm), g in trajs.items():
        if st != study or hm != human:
            continue
        n = min(len(s) for s in g['robot_states'])
        dev = np.array([wrap_angle(s[:n, 2] - s[1, 2]) for s in g['robot_states']])
        signs = np.array([-passing_sign(r[:n], h[:, :n])
                          for r, h in zip(g['robot_states'], g['human_states'])])
        mean = dev.mean(axis=0)
        aligned = (signs[:, None] * dev).mean(axis=0)
        k = int(np.argmax(aligned))
        j = int(np.argmax(np.abs(mean)))
        out[method] = {'t': np.arange(n) * g['dt'], 'mean': mean, 'aligned': aligned,
                       'n': len(dev), 'peak': float(aligned[k]), 'peak_t': float(k * g['dt']),
                       'raw_peak': float(mean[j]), 'raw_peak_t': float(j * g['dt'])}
    return out


MARKUP_TURN_THRESHOLD = 0.02   # rad/s of mean |dtheta/dt| that counts as "turning started"


def markup_curves(trajs: dict) -> dict[float, dict[str, Any]]:
    """Per markup value: mean over runs of the robot's |dtheta/dt|, its peak and onset."""
    out = {}
    for (st, method, variant, hm), g in trajs.items():
        if st != MARKUP:
            continue
        mu = None
        for part in variant.split(';'):
            k, _, v = part.partition('=')
            if k == 'ego.markup':
                mu = float(json.loads(v))
        if mu is None:
            continue
        n = min(len(s) for s in g['robot_states'])
        rate = np.array([np.abs(np.diff(s[:n, 2])) / g['dt'] for s in g['robot_states']])
        mean = rate.mean(axis=0)
        t = (np.arange(n - 1) + 0.5) * g['dt']    # a difference belongs between two states
        k = int(np.argmax(mean))
        above = np.flatnonzero(mean > MARKUP_TURN_THRESHOLD)
        out[mu] = {'t': t, 'mean': mean, 'n': len(rate), 'peak': float(mean[k]),
                   'peak_t': float(t[k]), 'start_t': float(t[above[0]]) if above.size else None,
                   'human': hm}
    return dict(sorted(out.items()))


def write_summary(out: Path, rows: list[dict[str, Any]], trajs: dict,
                  config: dict[str, Any] | None = None) -> Path:
    """summary.md: medians and IQRs per method and human model next to the paper's values."""
    main = [r for r in rows if r['study'] == MAIN]
    humans = list(dict.fromkeys(r['human'] for r in main))
    methods = list(dict.fromkeys(r['method'] for r in main))
    lines = ['# Batch summary', '',
             f'{len(main)} main-study episodes ({len(rows) - len(main)} markup-study), '
             f'from `{out / "runs.csv"}`. Cells: median [Q1–Q3], min–max over runs. '
             '"paper" columns: values read off the paper\'s figures (approximate, about '
             '±10 % on medians, ±0.01 m on MinDist; `experiments.PAPER`). The paper has no '
             'vIBR numbers and no ACC numbers.', '']
    batch = (config or {}).get('batch', {})
    scen = batch.get('scenario')
    # The paper's numbers are for the 5 s head-on set: show them only next to that.
    paper = PAPER if scen is None and batch.get('duration') in (None, 5.0) else {}
    if scen is not None:
        lines += [f'Scenario file: {scen.get("name")} (the paper\'s values are for the '
                  'head-on set and are not shown).', '']
    elif not paper:
        lines += [f'Episodes of {batch.get("duration")} s instead of 5 s: the paper\'s '
                  'values are not shown.', '']
    for human in humans:
        group = {m: [r for r in main if r['human'] == human and r['method'] == m]
                 for m in methods}
        lines += [f'## Human model: {human}', '']
        for metric, title in (('pi', 'Path irregularity PI (rad)'),
                              ('d2g', 'Distance to goal D2G at the end (m)'),
                              ('acc', 'Total acceleration ACC (m/s², summed)')):
            lines += [f'### {title}', '',
                      '| method | n | robot | paper robot | human | paper human |',
                      '|---|---|---|---|---|---|']
            for m, g in group.items():
                ref = paper.get((human, m), {})
                lines.append(
                    f'| {m} | {len(g)} | {fmt_stat(_stat(_values(g, "robot_" + metric)))} '
                    f'| {fmt_stat(ref.get("robot_" + metric))} '
                    f'| {fmt_stat(_stat(_values(g, "human_" + metric)))} '
                    f'| {fmt_stat(ref.get("human_" + metric))} |')
            lines.append('')
        lines += ['### MinDist (m)', '',
                  '| method | n | MinDist | runs < 1.0 m | runs < 0.95 m | paper |',
                  '|---|---|---|---|---|---|']
        for m, g in group.items():
            md = _values(g, 'min_dist')
            lines.append(f'| {m} | {len(g)} | {fmt_stat(_stat(md), 4)} '
                         f'| {int(np.sum(md < 1.0))} | {int(np.sum(md < 0.95))} '
                         f'| {fmt_stat(paper.get((human, m), {}).get("min_dist"))} |')
        lines += ['', '### More metrics (median [Q1–Q3])', '',
                  '| method | path robot (m) | path human (m) | J_incon robot | J_incon human '
                  '| equity ratio | jerk robot | intent reveal robot (s) | plan ms median '
                  '| plan ms max | fallback steps |',
                  '|---|---|---|---|---|---|---|---|---|---|---|']
        for m, g in group.items():
            cells = [fmt_stat(_stat(_values(g, f)), 3, extremes=False) for f in (
                'robot_path_length', 'human_path_length', 'robot_inconvenience',
                'human_inconvenience', 'equity_ratio', 'robot_jerk',
                'robot_intent_reveal_time', 'plan_ms_median')]
            pmax = _values(g, 'plan_ms_max')
            cells.append(_fmt(float(pmax.max())) if pmax.size else '–')
            cells.append(str(int(_values(g, 'fallback_steps').sum())))
            lines.append(f'| {m} | ' + ' | '.join(cells) + ' |')
        lines.append('')
        curves = heading_curves(trajs, human)
        if curves:
            lines += ['### Robot heading change (Fig. 5a right)', '',
                      'θ(t) − θ(0.1 s), mean over runs, each run signed so that turning away '
                      'from the side the human passes on is positive ("aligned"; the plain '
                      'signed mean cancels between mirrored runs k and −k and is shown as '
                      '"plain").', '',
                      '| method | runs | aligned peak (rad) | at (s) | plain peak (rad) | at (s) '
                      '| paper peak | paper at |', '|---|---|---|---|---|---|---|---|']
            for m in methods:
                if m in curves:
                    c = curves[m]
                    ref = PAPER_HEADING.get(m) if human == 'ibr' and paper else None
                    lines.append(f'| {m} | {c["n"]} | {c["peak"]:.3f} | {c["peak_t"]:.1f} '
                                 f'| {c["raw_peak"]:.3f} | {c["raw_peak_t"]:.1f} '
                                 f'| {_fmt(ref[0]) if ref else "–"} '
                                 f'| {_fmt(ref[1]) if ref else "–"} |')
            lines.append('')
    mk = markup_curves(trajs)
    if mk:
        any_c = next(iter(mk.values()))
        lines += ['## Markup study (Fig. 5a left)', '',
                  f'`ours` with R = diag{MARKUP_CONTROL_WEIGHTS}, against the '
                  f'{any_c["human"]} human; mean over runs of the robot |dθ/dt|. Turning '
                  f'starts: first time the mean exceeds {MARKUP_TURN_THRESHOLD} rad/s.', '',
                  '| μ | runs | turning starts (s) | peak (rad/s) | at (s) | paper starts '
                  '| paper peak | paper at |', '|---|---|---|---|---|---|---|---|']
        for mu, c in mk.items():
            ref = PAPER_MARKUP.get(mu) if paper else None
            lines.append(f'| {mu} | {c["n"]} | {_fmt(c["start_t"])} | {c["peak"]:.3f} '
                         f'| {c["peak_t"]:.2f} | {_fmt(ref[0]) if ref else "–"} '
                         f'| {_fmt(ref[1]) if ref else "–"} | {_fmt(ref[2]) if ref else "–"} |')
        lines.append('')
    lines += ['## Planning time per robot step (ms)', '',
              '| method | mean of run means | median of run medians | worst p95 | worst max |',
              '|---|---|---|---|---|']
    for m in methods:
        g = [r for r in main if r['method'] == m]
        lines.append(f'| {m} | {_fmt(float(np.mean(_values(g, "plan_ms_mean"))))} '
                     f'| {_fmt(float(np.median(_values(g, "plan_ms_median"))))} '
                     f'| {_fmt(float(np.max(_values(g, "plan_ms_p95"))))} '
                     f'| {_fmt(float(np.max(_values(g, "plan_ms_max"))))} |')
    lines += ['', f"Paper (authors' logs, Julia + ECOS): {PAPER_PLANNING_MS[0]:.0f}–"
              f'{PAPER_PLANNING_MS[1]:.0f} ms mean per robot step.', '']
    for inv in (config or {}).get('invocations', []):
        if inv.get('wall_s') is not None:
            lines.append(f'- `{inv.get("command")}`: {inv.get("episodes_run")} episodes run in '
                         f'{inv["wall_s"]:.0f} s with {inv.get("jobs")} jobs (main study '
                         f'{_fmt(inv.get("main_wall_s"))} s), load average before/after '
                         f'{inv.get("loadavg_start")} / {inv.get("loadavg_end")}.')
    path = out / 'summary.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


# ----------------------------------------------------------------------------- CLI

def _csv_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(',') if x.strip()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `experiment`."""
    parser.add_argument('--methods', default='ours,oc,vibr,sfm,hj',
                        help='comma list of ours, oc, vibr, sfm, hj')
    parser.add_argument('--humans', default='ibr,oc',
                        help='comma list of ibr, oc, less_cooperative, unaware, '
                             'constant_velocity')
    parser.add_argument('--runs', type=int, default=199,
                        help='runs per method and human model (head-on: at most 199)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='worker processes (1: in this process)')
    parser.add_argument('--out', required=True, help='output directory (resumed if present)')
    parser.add_argument('--scenario-file',
                        help='simulate this scenario file in every run instead of the '
                             'head-on set')
    parser.add_argument('--seed', type=int, default=0, help='run i uses noise seed SEED + i')
    parser.add_argument('--noise', type=float, default=0.05, help='human control noise')
    parser.add_argument('--duration', type=float,
                        help="override every scenario's duration (s), e.g. for quick checks")
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='robot planner override for ours/oc/vibr, e.g. ego.markup=1.1')
    parser.add_argument('--markup-runs', type=int,
                        help=f'runs of the markup study: runs 0..N-1 of the batch (default: '
                             f'{DEFAULT_MARKUP_RUNS} or --runs if fewer; 0: none)')
    parser.add_argument('--markup-human',
                        help='human model of the markup study (default: first of --humans)')
    parser.add_argument('--redraw', action='store_true',
                        help='only rewrite summary.md and figures/ from what DIR holds')
    parser.add_argument('--no-figures', action='store_true', help='skip figures/')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def validate_args(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """Check the arguments; return (methods, humans). Raises ValueError naming the problem."""
    from legible_nav.sim.humans import HUMAN_MODELS
    from legible_nav.sim.policies import ROBOT_METHODS
    from legible_nav.sim.scenarios import HEAD_ON_RUNS
    methods = _csv_list(args.methods)
    humans = _csv_list(args.humans)
    if not methods or not humans:
        raise ValueError('--methods and --humans each need at least one name')
    for m in methods:
        if m not in ROBOT_METHODS:
            raise ValueError(f'unknown method {m!r}; choose from {", ".join(ROBOT_METHODS)}')
    for h in humans:
        if h not in HUMAN_MODELS or h == 'teleop':
            raise ValueError(f'unknown human model {h!r}; choose from '
                             f'{", ".join(HUMAN_MODELS)}')
    if len(set(methods)) != len(methods) or len(set(humans)) != len(humans):
        raise ValueError('--methods and --humans must not repeat a name')
    if args.runs < 1:
        raise ValueError(f'--runs must be >= 1, got {args.runs}')
    if not args.scenario_file and args.runs > HEAD_ON_RUNS:
        raise ValueError(f'the head-on set has {HEAD_ON_RUNS} runs, --runs {args.runs} asked '
                         f'for more (use --scenario-file for more runs of one scenario)')
    if args.jobs < 1:
        raise ValueError(f'--jobs must be >= 1, got {args.jobs}')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f'--duration must be > 0 s, got {args.duration}')
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise ValueError(f'--noise must be >= 0, got {args.noise}')
    if args.markup_runs is not None and not 0 <= args.markup_runs <= args.runs:
        raise ValueError(f'--markup-runs must be in [0, --runs = {args.runs}], '
                         f'got {args.markup_runs}')
    if args.markup_human is not None and args.markup_human not in HUMAN_MODELS:
        raise ValueError(f'unknown --markup-human {args.markup_human!r}')
    return methods, humans


def check_methods(methods: list[str], settings: dict[str, Any]) -> None:
    """Build each method's policy once: a bad override or a missing baseline is a ValueError."""
    from legible_nav.sim.policies import make_robot_policy
    for method in methods:
        try:
            make_robot_policy(method, robot_overrides(method, settings) or None)
        except (ImportError, TypeError, ValueError) as err:
            raise ValueError(f'method {method} cannot be built: {err}') from None


def finish(out: Path, figures: bool = True) -> dict[str, Any]:
    """Merge trajectories, write summary.md and the figures from what DIR holds."""
    if not (out / 'runs.csv').exists():
        raise ValueError(f'{out} has no runs.csv: nothing to summarise')
    merge_parts(out)
    rows = read_runs(out / 'runs.csv')
    trajs = load_trajectories(out)
    config_path = out / 'config.json'
    config = json.loads(config_path.read_text()) if config_path.exists() else {}
    written = {'summary': write_summary(out, rows, trajs, config), 'figures': []}
    if figures:
        from legible_nav.evaluation import figures as figs
        written['figures'] = figs.draw_all(out, rows, trajs)
    return written


def run(args: argparse.Namespace) -> int:
    """Run or resume a batch (`experiment`), then write summary.md and figures/."""
    out = Path(args.out)
    if args.redraw:
        written = finish(out, figures=not args.no_figures)
        print(f'wrote {written["summary"]} and {len(written["figures"])} figures')
        return 0
    methods, humans = validate_args(args)
    settings = batch_settings(args)
    check_methods(methods, settings)
    markup_runs = (min(args.runs, DEFAULT_MARKUP_RUNS) if args.markup_runs is None
                   else args.markup_runs)
    if 'ours' not in methods and args.markup_runs is None:
        markup_runs = 0     # the markup study varies 'ours': only with it in the batch
    markup_human = args.markup_human or humans[0]
    specs = plan_runs(methods, humans, args.runs, args.seed, settings, markup_runs,
                      markup_human)
    out.mkdir(parents=True, exist_ok=True)
    invocation = {'command': canonical_command(args), 'argv': sys.argv,
                  'started': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'jobs': args.jobs,
                  'methods': methods, 'humans': humans, 'runs': args.runs,
                  'markup_runs': markup_runs, 'markup_human': markup_human,
                  'cpu_count': os.cpu_count(),
                  'machine': _cpu_model(),
                  'loadavg_start': _loadavg()}
    write_config(out, settings, specs, invocation)
    started = time.perf_counter()
    try:
        stats = run_batch(out, specs, settings, args.jobs, progress=not args.quiet)
    except KeyboardInterrupt:
        update_last_invocation(out, {'interrupted': True, 'loadavg_end': _loadavg(),
                                     'wall_s_until_interrupt': time.perf_counter() - started})
        print(f'interrupted: the rows in {out / "runs.csv"} are kept; rerun the same command '
              f'to resume', file=sys.stderr)
        return 130
    except RuntimeError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    update_last_invocation(out, {
        'wall_s': stats['wall_s'], 'main_wall_s': stats['main_wall_s'],
        'episodes_run': stats['episodes_run'], 'episodes_skipped': stats['episodes_skipped'],
        'errors': len(stats['errors']), 'loadavg_end': _loadavg()})
    written = finish(out, figures=not args.no_figures)
    print(f'{stats["episodes_run"]} episodes run, {stats["episodes_skipped"]} already in '
          f'{out / "runs.csv"}, in {stats["wall_s"]:.1f} s; wrote {written["summary"]} and '
          f'{len(written["figures"])} figures')
    if stats['errors']:
        print(f'error: {len(stats["errors"])} runs failed (not in runs.csv; rerun to retry)',
              file=sys.stderr)
        return 1
    return 0


def canonical_command(args: argparse.Namespace) -> str:
    """Rebuild, from the parsed arguments, the command line that reproduces this batch."""
    parts = ['python', '-m', 'legible_nav', 'experiment', '--methods', args.methods,
             '--humans', args.humans, '--runs', str(args.runs), '--jobs', str(args.jobs),
             '--out', str(args.out), '--seed', str(args.seed)]
    if args.scenario_file:
        parts += ['--scenario-file', args.scenario_file]
    if args.noise != 0.05:
        parts += ['--noise', repr(args.noise)]
    if args.duration:
        parts += ['--duration', repr(args.duration)]
    for item in args.set:
        parts += ['--set', item]
    if args.markup_runs is not None:
        parts += ['--markup-runs', str(args.markup_runs)]
    if args.markup_human:
        parts += ['--markup-human', args.markup_human]
    return ' '.join(shlex.quote(p) for p in parts)


def _cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


__all__ = ['add_arguments', 'run', 'run_batch', 'plan_runs', 'execute_run', 'RunSpec',
           'PAPER', 'FIELDS', 'read_runs', 'load_trajectories', 'write_summary', 'finish',
           'heading_curves', 'markup_curves', 'passing_sign']
