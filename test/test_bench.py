"""`python -m legible_nav bench --quick --json`: runs in under a minute, with its schema."""

import itertools
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time

import pytest


REPO_ROOT = Path(__file__).resolve().parents[1]
QUICK_LIMIT_S = 60.0


@pytest.fixture(scope='module')
def quick_bench():
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    tic = time.perf_counter()
    out = subprocess.run([sys.executable, '-m', 'legible_nav', 'bench', '--quick', '--json'],
                         cwd=REPO_ROOT, env=env, capture_output=True, text=True,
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


def test_every_qp_answer_is_within_2mm_of_the_exact_qp_answer():
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    out = subprocess.run([sys.executable, '-m', 'legible_nav', 'bench', '--quick', '--json',
                          '--no-reference', '--no-scaling', '--accuracy'],
                         cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    accuracy = json.loads(out.stdout)['qp_accuracy']
    assert accuracy['qps'] >= 200 and accuracy['exact_unsolved'] == 0
    assert accuracy['median_mm'] <= accuracy['p99_mm'] <= accuracy['max_mm'] <= 2.0
