"""
The paper's equity and safety claims, closed loop on the first 10 head-on runs.

Against the cooperative IBR human (docs/algorithm.md §6), with the paper's 5 s episodes and
seeded noise: Ours leaves the human less path irregularity than SFM does (median human PI,
paper Fig. 6: 5.4 vs 12.6 rad), and Ours never comes closer than 0.95 m (paper Fig. 5b: all
runs 0.97-1.07 m). Runs through the batch runner (two spawned workers), real planner and SFM.

The first 10 runs are the most head-on ones (theta_k = k pi / 400, k = 0..9). Over all 199
runs the IBR human's median PI is the same under Ours and under our fixed, speed-limited SFM
(docs/results.md explains why); on these runs it is 4.8 vs 8.3 rad.
"""

from legible_nav.evaluation.batch import run_batch
from legible_nav.evaluation.experiments import finish
from legible_nav.evaluation.store import read_runs
from legible_nav.evaluation.studies import plan_runs
import numpy as np
import pytest


RUNS = 10


@pytest.fixture(scope='module')
def batch(tmp_path_factory):
    out = tmp_path_factory.mktemp('equity')
    settings = {'scenario': None, 'seed': 0, 'noise': 0.05, 'duration': None,
                'robot_overrides': {}}
    specs = plan_runs(['ours', 'sfm'], ['ibr'], RUNS, 0, settings)
    stats = run_batch(out, specs, settings, jobs=2, progress=False)
    assert not stats['errors'], stats['errors']
    finish(out, figures=False)
    return out


@pytest.fixture(scope='module')
def rows(batch):
    return read_runs(batch / 'runs.csv')


def column(rows, method: str, field: str) -> np.ndarray:
    return np.array([r[field] for r in rows if r['method'] == method], float)


def test_every_run_finished_the_full_episode(rows):
    for method in ('ours', 'sfm'):
        assert sorted(r['run'] for r in rows if r['method'] == method) == list(range(RUNS))
    assert all(r['steps'] == 50 for r in rows)


def test_ours_leaves_the_human_less_path_irregularity_than_sfm(rows):
    ours = np.median(column(rows, 'ours', 'human_pi'))
    sfm = np.median(column(rows, 'sfm', 'human_pi'))
    assert ours < sfm, f'human PI median: ours {ours:.2f} rad, sfm {sfm:.2f} rad'


def test_ours_keeps_at_least_0_95_m_in_every_run(rows):
    dist = column(rows, 'ours', 'min_dist')
    assert len(dist) == RUNS
    assert dist.min() >= 0.95, f'MinDist per run: {np.round(dist, 3).tolist()}'


def test_summary_puts_the_papers_values_next_to_the_measured_ones(batch, rows):
    summary = (batch / 'summary.md').read_text()
    ours_pi = np.median([r['robot_pi'] for r in rows if r['method'] == 'ours'])
    # The Ours row of the PI table: measured robot median first, then the paper's cell.
    line = next(x for x in summary.splitlines() if x.startswith('| ours | 10 | '))
    assert f'{ours_pi:.3g}' in line.split('|')[3]
    assert line.split('|')[4].strip() == '5.00 [4.75–5.40], 4.20–7.90'
