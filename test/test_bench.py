"""`bench --quick --json` runs in under a minute, with its schema; and the benchmark's parts."""

import itertools
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time

from legible_nav.core.deadline import ROBOT_MAX_PLANNING_MS
from legible_nav.core.planner import Planner
from legible_nav.core.qp import TrajectoryQP
from legible_nav.evaluation.bench_problems import (CROWD_PERIPHERAL, CROWD_RADIUS,
                                                   crowd_scenario, Episode, MOST_HUMANS,
                                                   problem_set, QUICK_CROWD_HUMANS,
                                                   QUICK_CROWD_NODE_CASES,
                                                   QUICK_SCALING_STEPS, record_episode)
from legible_nav.evaluation.bench_qp import observed_solves, split_ours
from legible_nav.evaluation.metrics import timing_stats
from legible_nav.sim.scenarios import head_on, load_scenario_file
import numpy as np
import pytest


REPO_ROOT = Path(__file__).resolve().parents[1]
QUICK_LIMIT_S = 60.0
ORIGINAL_SOLVE, ORIGINAL_SOLVE_BLOCKS = TrajectoryQP.solve, TrajectoryQP.solve_blocks


@pytest.fixture(scope='module')
def quick_bench():
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    tic = time.perf_counter()
    out = subprocess.run([sys.executable, '-m', 'legible_nav', 'bench', '--quick', '--json',
                          '--crowd'], cwd=REPO_ROOT, env=env, capture_output=True, text=True,
                         timeout=3 * QUICK_LIMIT_S)
    elapsed = time.perf_counter() - tic
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), elapsed


def positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def test_quick_bench_runs_in_under_a_minute(quick_bench):
    _, elapsed = quick_bench
    assert elapsed < QUICK_LIMIT_S


def test_both_planners_report_median_p95_max(quick_bench):
    result, _ = quick_bench
    for planner in ('ours', 'reference'):
        times = result[planner]
        assert positive(times['median_ms'])
        assert times['median_ms'] <= times['p95_ms'] <= times['max_ms']
    assert 0.0 < result['ours']['osqp_fraction'] <= 1.0


def test_speedup_is_the_ratio_of_the_medians(quick_bench):
    result, _ = quick_bench
    expected = result['reference']['median_ms'] / result['ours']['median_ms']
    assert result['speedup'] == pytest.approx(expected, rel=1e-9)
    assert result['speedup'] > 1.0     # OSQP with fixed patterns beats CVXPY + ECOS


def test_plans_agree_with_the_reference_within_5cm(quick_bench):
    result, _ = quick_bench
    assert 0.0 <= result['max_plan_diff_m'] <= 0.05


def test_scaling_has_one_row_per_case(quick_bench):
    result, _ = quick_bench
    rows = result['scaling']
    cases = {(r['humans'], r['peripheral'], r['horizon']) for r in rows}
    assert cases == set(itertools.product((1, 2, 4), (0, 4, 16), (25, 50)))
    assert len(rows) == len(cases)
    for row in rows:
        assert positive(row['median_ms']) and row['p95_ms'] >= row['median_ms']


def test_crowd_cases_time_a_circle_crossing_of_the_modelled_people(quick_bench):
    result, _ = quick_bench
    rows = result['crowd']
    paper = [r for r in rows if r['deadline_ms'] == 0]
    node = [r for r in rows if r['deadline_ms'] > 0]
    assert {(r['humans'], r['peripheral']) for r in paper} == set(
        itertools.product(QUICK_CROWD_HUMANS, CROWD_PERIPHERAL))
    # the planner node's cases under its deadline, with how many steps it cut short
    assert [(r['humans'], r['peripheral']) for r in node] == list(QUICK_CROWD_NODE_CASES)
    assert all(r['deadline_ms'] == ROBOT_MAX_PLANNING_MS and 0 <= r['cut_steps'] <= r['steps']
               for r in node)
    assert all(r['cut_steps'] == 0 for r in paper)
    assert all(positive(r['median_ms']) and r['steps'] == QUICK_SCALING_STEPS for r in rows)
    crowd = crowd_scenario(16, 20, seed=0)
    assert len(crowd.humans) == 16 and len(crowd.peripheral) == 20
    for person in crowd.humans:
        start, goal = np.array(person.start[:2]), np.array(person.goal[:2])
        # on the circle, walking through its centre to the opposite point, clear of the robot
        assert np.hypot(*(start - (5.0, 0.0))) == pytest.approx(CROWD_RADIUS)
        assert np.allclose(start + goal, (10.0, 0.0))
        assert np.hypot(*start) >= 0.95


def test_every_qp_answer_is_within_2mm_of_the_exact_qp_answer():
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    out = subprocess.run([sys.executable, '-m', 'legible_nav', 'bench', '--quick', '--json',
                          '--no-reference', '--no-scaling', '--accuracy'],
                         cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    accuracy = json.loads(out.stdout)['qp_accuracy']
    assert accuracy['qps'] >= 200 and accuracy['exact_unsolved'] == 0
    assert accuracy['median_mm'] <= accuracy['p99_mm'] <= accuracy['max_mm'] <= 2.0


# In-process pieces of the benchmark (no benchmark run).

@pytest.fixture(scope='module')
def short_episode():
    return record_episode(head_on(140), 'ibr', seed=3, steps=3)


def test_every_qp_solve_of_a_step_is_observed_once(short_episode):
    seen = []
    planner = Planner()
    with observed_solves(lambda qp, sol, seconds: seen.append((sol.status, sol.iterations))):
        for obs in short_episode.observations:
            seen.clear()
            stats = planner.plan(obs).diagnostics.qp_stats
            # one QPStat per solve, side by side or not: the observed solves are those
            assert seen == [(s.status, s.iterations) for s in stats] and seen
    assert TrajectoryQP.solve is ORIGINAL_SOLVE
    assert TrajectoryQP.solve_blocks is ORIGINAL_SOLVE_BLOCKS


def test_the_step_split_adds_up_to_the_step(short_episode):
    one_step = Episode(short_episode.name, short_episode.observations[:1])
    split = split_ours([one_step], Planner)
    parts = ('OSQP solve (ADMM iterations)',
             'OSQP update (KKT refactorisation after new matrix values)',
             'Python/numpy in qp.TrajectoryQP._solve (QP data, exact plan)',
             'Python/numpy outside the QPs (SCP, SQP, IBR, planner)')
    assert set(split) == {'step total', 'QPs per step', 'OSQP iterations per step', *parts}
    # one step: every median is that step's own figure
    assert sum(split[k] for k in parts) == pytest.approx(split['step total'], rel=1e-9)
    assert all(split[k] >= 0 for k in parts[:2])
    qps = Planner().plan(one_step.observations[0]).diagnostics.qp_stats
    assert split['QPs per step'] == len(qps)
    assert split['OSQP iterations per step'] == sum(s.iterations for s in qps)


def test_the_full_problem_set_replays_every_scenario_file_the_reference_can_solve():
    names = {scenario.name for scenario, *_ in problem_set(quick=False, seed=0)}
    scenarios = [load_scenario_file(path)
                 for path in sorted((REPO_ROOT / 'config' / 'scenarios').glob('*.yaml'))]
    straight = {s.name for s in scenarios if not (s.polygons or s.circles)
                and len(s.humans) <= MOST_HUMANS}
    assert straight and straight <= names
    # crowds are left out
    assert not {s.name for s in scenarios if len(s.humans) > MOST_HUMANS} & names
    assert 'circle_crossing_20' in {s.name for s in scenarios}
    # obstacle scenarios (the reference takes straight walls only) are the obstacle cases'
    assert not {s.name for s in scenarios if s.polygons or s.circles} & names
    assert {'doorway', 'furnished_room'} <= {s.name for s in scenarios} - straight
    quick = {scenario.name for scenario, *_ in problem_set(quick=True, seed=0)}
    assert all(name.startswith('head-on') for name in quick)


def test_timing_stats_name_their_entries_as_each_output_does():
    assert timing_stats([3.0, 1.0, 2.0], '{}_ms') == {
        'median_ms': 2.0, 'p95_ms': pytest.approx(2.9), 'max_ms': 3.0}
    assert list(timing_stats([1.0], 'ours_{}_ms')) == ['ours_median_ms', 'ours_p95_ms',
                                                       'ours_max_ms']
    # the episode --json schema: plain names, None without times
    assert timing_stats([]) == {'median': None, 'p95': None, 'max': None}
    empty = timing_stats(np.array([]), 'cpu_{}_ms', math.nan)
    assert list(empty) == ['cpu_median_ms', 'cpu_p95_ms', 'cpu_max_ms']
    assert all(math.isnan(v) for v in empty.values())


def test_the_safety_comparison_times_both_settings_and_counts_what_the_safety_did():
    from legible_nav.evaluation.bench_report import _safety_lines
    from legible_nav.evaluation.bench_timing import compare_safety
    standing = load_scenario_file(REPO_ROOT / 'config' / 'scenarios' / 'person_standing.yaml')
    episodes = [record_episode(head_on(0), 'ibr', 0, 5),
                record_episode(standing, 'unaware', 0, 30)]   # 'ours' drives at the person
    result = compare_safety(episodes)
    assert result['steps'] == 35
    for key in ('off', 'on'):
        assert positive(result[key]['median_ms']) and positive(result[key]['head_on']['max_ms'])
        assert positive(result[key]['scenario_files']['median_ms'])
    acted = result['acted_steps']
    assert acted['replanned'] + acted['guard_brake'] + acted['guard_stopped'] > 0
    table = '\n'.join(_safety_lines(result))
    assert '| on (`ours_safe`) |' in table and f"of {result['steps']} steps" in table
