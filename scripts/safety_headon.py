#!/usr/bin/env python3
r"""
Head-on runs with and without the safety layer (docs/reliability.md, not a test).

For each human model, every head-on run (or a subset) is simulated with 'ours' and the
safety layer on and off; one CSV row per episode, then a summary per (human, safety).
Episodes are deterministic (run i uses seed i, as test_closed_loop.py), so a run in which the
layer never acted is the safety-off episode itself: with ``--skip-identical`` the safety-off
episode is only simulated where the layer acted, and copied otherwise.

    PYTHONPATH=. python scripts/safety_headon.py --humans unaware,ibr --jobs 2 \\
        --out /tmp/safety_headon.csv
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
import time

from legible_nav.evaluation.batch import run_tasks
from legible_nav.evaluation.metrics import episode_metrics
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import head_on, HEAD_ON_RUNS
from legible_nav.sim.world import run_episode
import numpy as np


FIELDS = ['human', 'safety', 'run', 'min_dist', 'robot_pi', 'robot_d2g', 'human_pi',
          'human_d2g', 'safety_steps', 'brake_steps', 'fallback_steps', 'planning_ms_median',
          'planning_ms_max', 'wall_s']


class CountingPolicy:
    """The planner, counting the steps its safety re-solve acted and its guard braked."""

    def __init__(self, safety: bool) -> None:
        self.planner = make_robot_policy('ours', {'safety.enabled': safety})
        self.acted = 0
        self.braked = 0

    def reset(self) -> None:
        self.planner.reset()
        self.acted = self.braked = 0

    def plan(self, obs):
        result = self.planner.plan(obs)
        diag = result.diagnostics
        self.acted += diag.safety not in ('', 'clear')
        self.braked += diag.guard in ('brake', 'stopped')
        return result


def episode(task: tuple[str, bool, int], cache: dict) -> dict:
    """Simulate one (human, safety, run) episode; ``cache`` unused: a fresh policy each."""
    human, safety, run = task
    start = time.perf_counter()
    policy = CountingPolicy(safety)
    result = run_episode(head_on(run), policy, human, seed=run, method='ours')
    m = episode_metrics(result)
    return {'human': human, 'safety': int(safety), 'run': run, 'min_dist': m['min_dist'],
            'robot_pi': m['robot']['pi'], 'robot_d2g': m['robot']['d2g'],
            'human_pi': m['human']['pi'], 'human_d2g': m['human']['d2g'],
            'safety_steps': policy.acted, 'brake_steps': policy.braked,
            'fallback_steps': m['fallback_steps'],
            'planning_ms_median': float(np.median(result.planning_ms)),
            'planning_ms_max': float(np.max(result.planning_ms)),
            'wall_s': time.perf_counter() - start}


def summary(rows: list[dict]) -> str:
    lines = ['human    safety  n    MinDist min  p1     median  >=0.9   robot PI  robot D2G  '
             'human PI  human D2G  acted-runs  plan ms (median)']
    for human in sorted({r['human'] for r in rows}):
        for safety in (0, 1):
            sel = [r for r in rows if r['human'] == human and r['safety'] == safety]
            if not sel:
                continue
            md = np.array([r['min_dist'] for r in sel])

            def med(key):
                return float(np.median([r[key] for r in sel]))
            lines.append(
                f'{human:8s} {safety:6d} {len(sel):4d}  {md.min():10.3f}  '
                f'{np.percentile(md, 1):.3f}  {np.median(md):.3f}   '
                f'{100 * np.mean(md >= 0.9):5.1f}%  {med("robot_pi"):8.2f}  '
                f'{med("robot_d2g"):9.2f}  {med("human_pi"):8.2f}  {med("human_d2g"):9.2f}  '
                f'{sum(r["safety_steps"] > 0 for r in sel):10d}  '
                f'{med("planning_ms_median"):.1f}')
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--humans', default='unaware,ibr')
    parser.add_argument('--runs', default='all', help="'all', 'every:K' or a comma list")
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--skip-identical', action='store_true',
                        help='simulate safety-off only where the re-solve or the guard acted')
    parser.add_argument('--out', type=Path, required=True)
    args = parser.parse_args()
    if args.runs == 'all':
        runs = list(range(HEAD_ON_RUNS))
    elif args.runs.startswith('every:'):
        runs = list(range(0, HEAD_ON_RUNS, int(args.runs.split(':')[1])))
    else:
        runs = [int(r) for r in args.runs.split(',')]
    humans = args.humans.split(',')
    rows: list[dict] = []
    with args.out.open('w', newline='') as f:
        writer = csv.DictWriter(f, FIELDS)
        writer.writeheader()

        def run_all(tasks):
            done = []

            def record(kind, task, payload):
                if kind == 'error':      # stop at the first failed episode
                    raise RuntimeError(f'episode {task} failed:\n{payload}')
                writer.writerow(payload)
                f.flush()
                done.append(payload)
            # one task per bundle: whichever worker is free takes the next episode
            run_tasks(episode, [[task] for task in tasks], args.jobs, record,
                      name='safety_headon')
            return done
        first = [(h, True, r) for h in humans for r in runs]
        if not args.skip_identical:
            first += [(h, False, r) for h in humans for r in runs]
        rows += run_all(first)
        if args.skip_identical:
            acted = {(r['human'], r['run']) for r in rows
                     if r['safety_steps'] > 0 or r['brake_steps'] > 0}
            rows += run_all([(h, False, r) for h, r in sorted(acted)])
            for r in [r for r in rows if r['safety'] == 1 and (r['human'], r['run']) not in
                      acted]:
                copy = dict(r, safety=0)
                writer.writerow(copy)
                rows.append(copy)
    text = summary(rows)
    print(text)
    args.out.with_suffix('.txt').write_text(text + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
