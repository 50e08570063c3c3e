"""
The benchmark's report: the machine, the human-readable tables, the time distribution plot.

``report`` formats the result ``benchmark.run`` builds (the ``bench --json`` object) as
Markdown tables, one section per part of the result that is present.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import platform
from typing import Any, Iterable, Sequence

import numpy as np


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
    # Imported here: pyplot is slow to import and only --plot needs it, not the benchmark.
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


def report(r: dict[str, Any]) -> str:
    """Format the human-readable tables."""
    lines = _planner_lines(r)
    if 'by_problem' in r:
        lines += _by_problem_lines(r['by_problem'])
    if 'scaling' in r:
        lines += _scaling_lines(r['scaling'])
    if 'crowd' in r:
        lines += ['crowd cases: a circle crossing of the modelled people (constant velocity); '
                  'deadline 0: ours as the paper plans, else as the planner node plans '
                  '(safety on, its deadline; cut: steps whose IBR the deadline cut short)']
        lines += _columns_table(_CROWD_COLUMNS, r['crowd'])
    for deadline in sorted({row['deadline_ms'] for row in r.get('horizons', [])}):
        lines += [f'planning time against the horizon, as the node plans (safety on, one '
                  f'human), deadline {deadline:g} ms (0 = none)']
        lines += _scaling_lines([row for row in r['horizons'] if row['deadline_ms'] == deadline])
    if 'split_ms_per_step' in r:
        lines += _table('| where a step goes (OSQP clocks, no profiler; medians) | ms per step |',
                        (f'| {k} | {v:.2f} |' for k, v in r['split_ms_per_step'].items()))
    if 'profile_ms_per_step' in r:
        lines += _table('| where a step goes (cProfile) | ms per step |',
                        (f'| {k} | {v:.3f} |' for k, v in r['profile_ms_per_step'].items()))
    if 'qp_accuracy' in r:
        a = r['qp_accuracy']
        lines += ['', f"every QP answer against the same QP solved to 1e-10 ({a['qps']} QPs, "
                  f"{a['exact_unsolved']} not solved exactly): position difference max "
                  f"{a['max_mm']:.3f} mm, p99 {a['p99_mm']:.3f} mm, "
                  f"median {a['median_mm']:.4f} mm"]
    if 'safety' in r:
        lines += _safety_lines(r['safety'])
    if 'obstacles' in r:
        lines += _obstacle_lines(r['obstacles'])
    if 'node' in r:
        lines += _node_lines(r['node'])
    if 'plot' in r:
        lines.append(f"\nplot: {r['plot']}")
    lines.append(f"wall time {r['wall_s']:.1f} s")
    return '\n'.join(lines)


def _safety_lines(r: dict[str, Any]) -> list[str]:
    """Format ours with the safety behaviour off and on, and how often it acted."""
    def row(name: str, t: dict[str, Any]) -> str:
        cells = [t['median_ms'], t['p95_ms'], t['max_ms'], t['head_on']['median_ms'],
                 t['scenario_files']['median_ms']]
        return f'| {name} | ' + ' | '.join('–' if math.isnan(v) else f'{v:.2f}'
                                           for v in cells) + ' |'
    acted = r['acted_steps']
    return [*_table('| ours, safety behaviour | median ms | p95 ms | max ms | head-on median '
                    '| scenario files median |',
                    [row('off (`ours`)', r['off']), row('on (`ours_safe`)', r['on'])]),
            f"safety behaviour on: re-solved in {acted['replanned']}, guard braked in "
            f"{acted['guard_brake']} and stopped in {acted['guard_stopped']} of {r['steps']} "
            'steps']


def _obstacle_lines(r: dict[str, Any]) -> list[str]:
    """Format the obstacle cases: times per number of rows, and the cost of one row."""
    rows = []
    for name, case in r.items():
        for count, times in case['by_rows'].items():
            wall, cpu = np.asarray(times['wall']), np.asarray(times['cpu'])
            rows.append(f'| {name} | {count} | {np.median(wall):.2f} | '
                        f'{np.percentile(wall, 95):.2f} | {wall.max():.2f} | '
                        f'{np.median(cpu):.2f} | {np.percentile(cpu, 95):.2f} |')
    slopes = '; '.join(f"{name}: {case['cpu_ms_per_row']:.2f} ms CPU per row per step "
                       f"({case['steps']} steps, {case['points']:.0f} points on average)"
                       for name, case in r.items())
    return [*_table('| obstacle case (ours_safe) | rows per step | median ms | p95 ms | max ms '
                    '| CPU median ms | CPU p95 ms |', rows),
            f'cost of one obstacle row per step (for every agent planned): {slopes}']


def _table(header: str, rows: Iterable[str]) -> list[str]:
    """Return a Markdown table after an empty line: its header, its rule, its rows."""
    return ['', header, '|' + '---|' * (header.count('|') - 1), *rows]


def _planner_lines(r: dict[str, Any]) -> list[str]:
    """Format the heading, both planners' times, the speed-up and the plans' differences."""
    m = r['machine']
    o = r['ours']
    rows = [f"| legible_nav (OSQP) | {o['median_ms']:.2f} | {o['p95_ms']:.2f} | "
            f"{o['max_ms']:.2f} |",
            f"| legible_nav, CPU time | {o['cpu']['median_ms']:.2f} | "
            f"{o['cpu']['p95_ms']:.2f} | {o['cpu']['max_ms']:.2f} |"]
    if 'reference' in r:
        f = r['reference']
        rows += [f"| reference (CVXPY + ECOS) | {f['median_ms']:.1f} | {f['p95_ms']:.1f} | "
                 f"{f['max_ms']:.1f} |",
                 f"| reference, CPU time | {f['cpu']['median_ms']:.1f} | "
                 f"{f['cpu']['p95_ms']:.1f} | {f['cpu']['max_ms']:.1f} |"]
    lines = [f"legible_nav planning-time benchmark ({'quick' if r['quick'] else 'full'}): "
             f"{r['steps']} planning steps from {len(r['problems'])} episodes",
             f"machine: {m['cpu']}, {m['cores']} cores, load {m['load_avg_1m_start']:.2f} "
             f"-> {m['load_avg_1m']:.2f}",
             *_table('| planner | median ms | p95 ms | max ms |', rows)]
    if 'reference' in r:
        lines += ['', f"speedup (reference median / ours median): {r['speedup']:.1f}; "
                  f"per-step ratio median {r['ratio']['median']:.1f}, "
                  f"min {r['ratio']['min']:.1f}",
                  f"plan difference: max {1e3 * r['max_plan_diff_m']:.2f} mm, p95 "
                  f"{1e3 * r['p95_plan_diff_m']:.3f} mm, median "
                  f"{1e3 * r['median_plan_diff_m']:.3f} mm; first command: max "
                  f"{r['max_first_command_diff']:.2e}",
                  f"reference compile time: {r['reference']['compile_s']:.1f} s (once per "
                  'shape)']
    lines.append(f"osqp_fraction (OSQP's own time / step time): median "
                 f"{o['osqp_fraction']:.2f}, total {o['osqp_fraction_total']:.2f}")
    return lines


# The tables of rows: each column a (header, cell) pair, the cell a str.format template over
# the row's keys. The scaling table's times: wall clock, then CPU time, median / p95 / max.
_BY_PROBLEM_COLUMNS = (
    ('problems', '{problems}'), ('steps', '{steps}'),
    ('ours median / p95 / max ms', '{ours_median_ms:.2f} / {ours_p95_ms:.2f} / {ours_max_ms:.2f}'),
    ('ours CPU median ms', '{ours_cpu_median_ms:.2f}'), ('osqp_fraction', '{osqp_fraction:.2f}'),
    ('reference median ms', '{reference_median_ms:.1f}'), ('speedup', '{speedup:.1f}'),
    ('max plan diff mm', '{max_plan_diff_mm:.2f}'))
_SCALING_COLUMNS = (('humans', '{humans}'), ('peripheral', '{peripheral}'),
                    ('horizon', '{horizon}'),
                    *((f'{clock}{stat} ms', f'{{{key}{stat}_ms:.2f}}')
                      for clock, key in (('', ''), ('CPU ', 'cpu_'))
                      for stat in ('median', 'p95', 'max')))

_CROWD_COLUMNS = (*_SCALING_COLUMNS[:2], ('deadline ms', '{deadline_ms:g}'),
                  *_SCALING_COLUMNS[3:], ('cut', '{cut_steps} of {steps}'))


def _columns_table(columns: Sequence[tuple[str, str]],
                   rows: Iterable[dict[str, Any]]) -> list[str]:
    """Return the Markdown table of rows with these (header, cell template) columns."""
    header = '| ' + ' | '.join(name for name, _ in columns) + ' |'
    cells = '| ' + ' | '.join(cell for _, cell in columns) + ' |'
    return _table(header, (cells.format(**row) for row in rows))


def _by_problem_lines(groups: list[dict[str, Any]]) -> list[str]:
    """Format the table by group of problems (the head-on runs, each scenario file)."""
    return _columns_table(_BY_PROBLEM_COLUMNS,
                          (dict(g, max_plan_diff_mm=1e3 * g['max_plan_diff_m'])
                           for g in groups))


def _scaling_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Format the scaling table, one row per (humans, peripheral, horizon) case."""
    return _columns_table(_SCALING_COLUMNS, rows)


def _node_lines(n: dict[str, Any]) -> list[str]:
    """Format the planner node's end-to-end latency (``bench --node``)."""
    t = n['timer_to_cmd_vel']
    return ['', f"planner node end to end ({n['steps']} steps, {n['episodes']} simulator "
            f"episodes, {n['rate_hz']:g} Hz): timer to cmd_vel median {t['median_ms']:.2f} "
            f"ms, p95 {t['p95_ms']:.2f} ms, max {t['max_ms']:.2f} ms; deadline "
            f"({n['deadline_ms']:g} ms) overruns {n['deadline_overruns']} "
            f"({n['overruns_per_1000_steps']:.1f} per 1,000 steps); timer start jitter "
            f"p95 {n['timer_start_jitter_ms']['p95']:.2f} ms",
            f"  CPU time of the callback: median {n['callback_cpu']['median_ms']:.2f} ms, "
            f"p95 {n['callback_cpu']['p95_ms']:.2f} ms, max "
            f"{n['callback_cpu']['max_ms']:.2f} ms; CPU above the deadline: "
            f"{n['cpu_overruns']}"]
