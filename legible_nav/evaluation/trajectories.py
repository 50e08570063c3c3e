"""
A batch's executed trajectories, stored so figures can be redrawn without rerunning.

While a batch runs, each episode is one file under ``traj/parts/`` (written atomically, before
its runs.csv row, so a row implies its data); at the end they are merged into one
``traj/<group>.npz`` per (study, method, variant, human) group.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from legible_nav.evaluation.studies import RunSpec
import numpy as np


GROUP_FIELDS = ('study', 'method', 'variant', 'human')
TMP_SUFFIX = '.tmp.npz'     # a file still being written (os.replace makes it final)


def group_name(study: str, method: str, variant: str, human: str) -> str:
    """File-name-safe name of a (study, method, variant, human) group."""
    slug = ''.join(c if c.isalnum() or c in '.-' else '-' for c in variant).strip('-')
    return '__'.join(x for x in (study, method, slug, human) if x)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _npz_files(directory: Path) -> list[Path]:
    """List the .npz files in ``directory`` (none if it is missing), sorted."""
    return sorted(directory.glob('*.npz')) if directory.exists() else []


def _finished(files: list[Path]) -> list[Path]:
    """Leave out the temporaries (a batch killed while writing)."""
    return [f for f in files if not f.name.endswith(TMP_SUFFIX)]


def _finished_files(directory: Path) -> list[Path]:
    """List the finished .npz files in ``directory``, sorted."""
    return _finished(_npz_files(directory))


def _group_of(data: dict[str, Any]) -> tuple[str, str, str, str]:
    return tuple(str(data[k]) for k in GROUP_FIELDS)


def part_path(out: Path, spec: RunSpec) -> Path:
    """Where one episode's trajectories wait to be merged."""
    name = group_name(spec.study, spec.method, spec.variant, spec.human)
    return out / 'traj' / 'parts' / f'{name}__run{spec.run}__seed{spec.seed}.npz'


def save_part(out: Path, spec: RunSpec, traj: dict[str, Any]) -> None:
    """Write one episode's trajectories (atomically: a kill leaves no half file)."""
    path = part_path(out, spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(TMP_SUFFIX)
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
    # Every part is removed at the end, a leftover temporary of a killed batch too.
    part_files = _npz_files(parts_dir)
    for f in _finished(part_files):
        data = _read_npz(f)
        name = group_name(*_group_of(data))
        meta[name] = dict(zip(GROUP_FIELDS, _group_of(data)))
        groups.setdefault(name, {})[(int(data['run']), int(data['seed']))] = data
    written = []
    for name, runs in groups.items():
        target = out / 'traj' / f'{name}.npz'
        if target.exists():
            for run_key, data in load_group_runs(target).items():
                runs.setdefault(run_key, data)
        keys = sorted(runs)
        items = [runs[k] for k in keys]
        tmp = target.with_suffix(TMP_SUFFIX)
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
    g = _read_npz(path)
    for i, (run, seed) in enumerate(zip(g['runs'], g['seeds'])):
        n = int(g['lengths'][i])
        out[(int(run), int(seed))] = {
            'run': run, 'seed': seed, 'dt': g['dt'],
            'robot_states': g['robot_states'][i, :n],
            'human_states': g['human_states'][i, :, :n],
            'robot_controls': g['robot_controls'][i, :n - 1],
            'robot_goal': g['robot_goal'][i], 'human_goals': g['human_goals'][i],
            **{k: g[k] for k in GROUP_FIELDS}}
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
    for f in _finished_files(traj_dir):
        for run_key, d in load_group_runs(f).items():
            per_group.setdefault(_group_of(d), {})[run_key] = d
    for f in _finished_files(traj_dir / 'parts'):
        d = _read_npz(f)
        per_group.setdefault(_group_of(d), {})[(int(d['run']), int(d['seed']))] = d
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
