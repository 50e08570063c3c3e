"""
`python -m legible_nav experiment`: rows, summary, figures, resuming, bad input.

Real planner, real spawned worker processes; episodes are shortened with --duration so the
whole file stays within seconds.
"""

import csv
import hashlib
import json
import os
from pathlib import Path
import subprocess
import sys
import time
import types

from legible_nav.cli import main
from legible_nav.evaluation.batch import run_batch, run_tasks
from legible_nav.evaluation.experiments import finish
from legible_nav.evaluation.paper import PAPER
from legible_nav.evaluation.store import FIELDS, KEY_FIELDS, TIMING_FIELDS
from legible_nav.evaluation.studies import RunSpec
from legible_nav.evaluation.trajectories import load_trajectories
from legible_nav.sim.scenarios import load_scenario_file
import numpy as np
import pytest
from ray_cluster import RayCluster
from worker_probes import in_a_clean_worker, PARENT_ONLY


ROOT = Path(__file__).resolve().parents[1]
BATCH = ['--methods', 'ours,oc', '--humans', 'ibr', '--runs', '3', '--jobs', '2',
         '--duration', '1.0', '--markup-runs', '1', '--seed', '7', '--quiet']
# What figures.draw_all writes for BATCH: per human model Fig. 4 and Fig. 5a (right), the
# markup study's Fig. 5a (left), the box plots over all human models and the outcomes.
BATCH_FIGURES = ('fig4_trajectories_ibr.png', 'fig5a_heading_ibr.png', 'fig5a_markup.png',
                 'fig5b_mindist.png', 'fig6_efficiency.png', 'outcomes.png')


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, '-m', 'legible_nav', 'experiment', *args],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def keys(rows) -> list[tuple[str, ...]]:
    return [tuple(r[k] for k in KEY_FIELDS) for r in rows]


@pytest.fixture(scope='module')
def batch_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp('batch')
    proc = run_cli(*BATCH, '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    return out


def test_batch_writes_one_row_per_episode_with_every_metric(batch_dir):
    rows = read_rows(batch_dir / 'runs.csv')
    main_rows = [r for r in rows if r['study'] == 'main']
    markup_rows = [r for r in rows if r['study'] == 'markup']
    assert len(main_rows) == 3 * 2 and len(markup_rows) == 3      # 3 markup values, 1 run
    assert len(set(keys(rows))) == len(rows)
    assert tuple(rows[0].keys()) == FIELDS
    for r in main_rows:
        # Run i: head-on scenario i and noise seed 7 + i.
        assert r['scenario'] == f'head-on:{r["run"]}'
        assert int(r['seed']) == 7 + int(r['run'])
        assert int(r['steps']) == 10                   # --duration 1.0 at dt = 0.1
        for field in ('min_dist', 'robot_pi', 'human_pi', 'robot_d2g', 'human_d2g',
                      'robot_acc', 'human_acc', 'robot_path_length', 'human_path_length',
                      'plan_ms_median', 'plan_ms_max'):
            assert np.isfinite(float(r[field])), field
        # The agents start 10 m apart at rest: after 1 s both moved, neither arrived.
        assert 0 < float(r['robot_path_length']) < 1.5
        assert 8.0 < float(r['min_dist']) < 10.0
        # the outcomes: no goal, no contact, nobody within 3.6 m; flags written as 1 / 0
        assert (r['success'], r['timeout'], r['collision']) == ('0', '1', '0')
        assert r['spl'] == '0.0' and r['time_to_goal'] == ''
        assert r['collisions_humans'] == r['collisions_obstacles'] == '0'
        assert r['intrusions_social'] == '0.0'
        assert r['path_length'] == r['robot_path_length']
        assert 0 < float(r['speed_mean']) <= float(r['speed_max']) <= 1.5
        assert 0 < float(r['inconvenience_share']) < 1
    assert {(r['method'], r['run']) for r in main_rows} == {
        (m, str(i)) for m in ('ours', 'oc') for i in range(3)}
    assert {r['variant'] for r in markup_rows} == {
        f'ego.control_weights=[20.0, 20.0];ego.markup={mu}' for mu in (0.9, 1.0, 1.1)}


def test_batch_writes_config_summary_trajectories_and_every_figure(batch_dir):
    config = json.loads((batch_dir / 'config.json').read_text())
    assert config['batch']['seed'] == 7
    assert config['versions']['legible_nav']
    assert 'experiment' in config['invocations'][0]['command']
    assert config['policies']['ours']['planner']['ego']['markup'] == 1.05
    summary = (batch_dir / 'summary.md').read_text()
    assert '## Human model: ibr' in summary
    # 1 s episodes are not the paper's 5 s: its values are left out, and it says so.
    assert 'Episodes of 1.0 s instead of 5 s' in summary
    # (the paper's robot PI interquartile range; '4.75' alone also matched planning times)
    assert '4.75–5.40' not in summary
    assert '## Markup study' in summary
    # the outcome table: one row per method of the head-on family, success 0 of 3 runs
    outcome = summary[summary.index('## Outcome metrics per scenario family'):]
    for method in ('ours', 'oc'):
        assert f'| head-on | {method} | ibr | 3 | 0/3 | 0/3 | 3/3 | 0.00 |' in outcome
    assert sorted(p.name for p in (batch_dir / 'figures').iterdir()) == sorted(BATCH_FIGURES)
    for name in BATCH_FIGURES:
        assert (batch_dir / 'figures' / name).stat().st_size > 5000, name
    trajs = load_trajectories(batch_dir)
    ours = trajs[('main', 'ours', '', 'ibr')]
    assert ours['runs'] == [0, 1, 2] and ours['seeds'] == [7, 8, 9]
    assert ours['robot_states'][0].shape == (11, 4)
    assert not (batch_dir / 'traj' / 'parts').exists() or \
        not any((batch_dir / 'traj' / 'parts').iterdir())


def test_rerunning_the_batch_adds_no_rows(batch_dir):
    before = (batch_dir / 'runs.csv').read_text()
    proc = run_cli(*BATCH, '--out', str(batch_dir))
    assert proc.returncode == 0, proc.stderr
    assert '0 episodes run, 9 already' in proc.stdout
    assert (batch_dir / 'runs.csv').read_text() == before


def test_an_interrupted_batch_resumes_only_the_missing_runs(tmp_path, batch_dir):
    out = tmp_path / 'cut'
    out.mkdir()
    lines = (batch_dir / 'runs.csv').read_text().splitlines(keepends=True)
    for name in ('config.json',):
        (out / name).write_text((batch_dir / name).read_text())
    # Two rows lost and a third cut mid-write, as a kill would leave the file; and written
    # before runs.csv had its error column (the last, empty in every row).
    assert lines[0].endswith(',error\n') and all(x.endswith(',\n') for x in lines[1:])
    lines = [x.replace(',error\n', '\n') if i == 0 else x[:-2] + '\n'
             for i, x in enumerate(lines)]
    kept = lines[:-3] + [lines[-3][:40]]
    (out / 'runs.csv').write_text(''.join(kept))
    proc = run_cli(*BATCH, '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    assert '3 episodes run, 6 already' in proc.stdout
    rows = read_rows(out / 'runs.csv')
    assert len(rows) == 9 and len(set(keys(rows))) == 9
    assert set(keys(rows)) == set(keys(read_rows(batch_dir / 'runs.csv')))
    assert tuple(rows[0]) == FIELDS


def without_timing(rows) -> dict[tuple[str, ...], dict[str, str]]:
    return {tuple(r[k] for k in KEY_FIELDS): {k: v for k, v in r.items()
                                              if k not in TIMING_FIELDS} for r in rows}


@pytest.mark.slow       # 38 s at load 8 on 2 cores: two Ray nodes start, a dozen processes
def test_a_two_node_ray_cluster_resumes_the_local_batch_to_the_same_rows_losing_a_node(
        tmp_path, batch_dir):
    local = read_rows(batch_dir / 'runs.csv')
    out = tmp_path / 'ray'
    out.mkdir()
    (out / 'config.json').write_text((batch_dir / 'config.json').read_text())
    lines = (batch_dir / 'runs.csv').read_text().splitlines(keepends=True)
    (out / 'runs.csv').write_text(''.join(lines[:4]))          # 3 rows done, 6 to run
    cluster = RayCluster(str(ROOT))
    try:
        [worker] = cluster.start(workers=1)
        proc = subprocess.Popen(
            [sys.executable, '-m', 'legible_nav', 'experiment', *BATCH, '--out', str(out),
             '--backend', 'ray', '--address', cluster.address],
            cwd=ROOT, env=cluster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        # Lose the worker node (its raylet and its Ray workers) while it runs an episode,
        # after the first new row: the episode must be run again elsewhere.
        while proc.poll() is None and not (
                len((out / 'runs.csv').read_text().splitlines()) > 4
                and cluster.running(worker, '_execute')):
            time.sleep(0.02)
        killed = cluster.kill_node(worker)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        left = cluster.close()
    assert not left, f'Ray processes left running: {left}'
    assert proc.returncode == 0, stderr
    assert len(killed) > 3                           # ray start, raylet, agents, workers
    assert 'ray: 2 nodes, 2 CPUs (connected in' in stderr
    assert '6 episodes run, 3 already' in stdout
    rows = read_rows(out / 'runs.csv')
    assert len(rows) == 9 and not any(r['error'] for r in rows)
    assert len(set(keys(rows))) == 9                 # nothing lost, nothing twice
    assert without_timing(rows) == without_timing(local)


def test_resuming_with_other_settings_is_refused(batch_dir, capsys):
    before = (batch_dir / 'runs.csv').read_text()
    args = [a if a != '7' else '8' for a in BATCH]      # another --seed
    assert main(['experiment', *args, '--out', str(batch_dir)]) == 2
    assert 'seed' in capsys.readouterr().err
    assert (batch_dir / 'runs.csv').read_text() == before


def test_redraw_rewrites_figures_from_the_stored_trajectories(batch_dir):
    figure = batch_dir / 'figures' / 'fig4_trajectories_ibr.png'
    figure.unlink()
    assert main(['experiment', '--out', str(batch_dir), '--redraw']) == 0
    assert figure.stat().st_size > 5000


def test_a_scenario_file_batch_in_one_process_gives_every_run_its_own_seed(tmp_path):
    out = tmp_path / 'crossing'
    scenario = ROOT / 'config' / 'scenarios' / 'crossing_90.yaml'
    assert main(['experiment', '--methods', 'ours', '--humans', 'ibr', '--runs', '2',
                 '--jobs', '1', '--duration', '0.5', '--seed', '3', '--markup-runs', '0',
                 '--scenario-file', str(scenario), '--no-figures', '--quiet',
                 '--out', str(out)]) == 0
    rows = read_rows(out / 'runs.csv')
    assert [(r['scenario'], r['run'], r['seed']) for r in rows] == [
        ('crossing_90', '0', '3'), ('crossing_90', '1', '4')]
    assert rows[0]['robot_pi'] != rows[1]['robot_pi'] or rows[0]['human_acc'] != \
        rows[1]['human_acc']                       # other noise, other episode
    assert 'head-on set and are not shown' in (out / 'summary.md').read_text()
    assert not (out / 'figures').exists()


def test_a_grid_runs_every_point_with_the_same_seeds_and_the_summary_per_point(tmp_path):
    out = tmp_path / 'grid'
    assert main(['experiment', '--methods', 'ours,sfm', '--humans', 'constant_velocity',
                 '--runs', '1', '--jobs', '1', '--duration', '0.3', '--seed', '5',
                 '--markup-runs', '0', '--grid', 'ego.markup=0.9,1.1',
                 '--grid', 'ego.budget=0.1,0.4', '--set', 'ibr_rounds=2', '--no-figures',
                 '--quiet', '--out', str(out)]) == 0
    rows = read_rows(out / 'runs.csv')
    points = [f'ego.budget={b};ego.markup={m}' for m in (0.9, 1.1) for b in (0.1, 0.4)]
    assert [(r['method'], r['variant']) for r in rows] == [
        *(('ours', f'{p};ibr_rounds=2') for p in points), ('sfm', '')]
    assert {(r['run'], r['seed']) for r in rows} == {('0', '5')}
    # each point's markup reaches its robot (the budget, never binding with the person
    # this far off, leaves the same markup's robots alike)
    jerk = {r['variant']: r['robot_jerk'] for r in rows}
    for b in (0.1, 0.4):
        assert jerk[f'ego.budget={b};ego.markup=0.9;ibr_rounds=2'] != \
            jerk[f'ego.budget={b};ego.markup=1.1;ibr_rounds=2']
    summary = (out / 'summary.md').read_text()
    for p in points:        # one set of tables per point, each with the baseline
        section = summary.split(f'## Variant `{p}`, human model: constant_velocity')[1]
        table = section.split('### Distance to goal')[0]
        assert '| ours | 1 |' in table and '| sfm | 1 |' in table
    assert '## Human model:' not in summary


def test_an_episode_that_raises_is_a_failed_row_kept_on_resume_unless_retried(tmp_path):
    out = tmp_path / 'failing'
    out.mkdir()
    settings = {'scenario': None, 'seed': 0, 'noise': 0.05, 'duration': 0.3,
                'robot_overrides': {}}
    # Run 400 is past the 199 head-on scenarios: its episode raises in the worker.
    specs = [RunSpec('main', 'sfm', '', (), 'constant_velocity', run, run)
             for run in (0, 400)]
    stats = run_batch(out, specs, settings, jobs=1, progress=False)
    assert (stats['episodes_run'], stats['episodes_failed'], len(stats['errors'])) == (1, 1, 1)
    before = (out / 'runs.csv').read_text()
    ok, failed = read_rows(out / 'runs.csv')
    assert ok['error'] == '' and ok['scenario'] == 'head-on:0'
    assert (failed['run'], failed['scenario'], failed['robot_pi']) == ('400', '', '')
    assert failed['error'].startswith('ValueError: head-on index')
    assert run_batch(out, specs, settings, jobs=1, progress=False)['episodes_failed'] == 0
    assert (out / 'runs.csv').read_text() == before               # not run again
    stats = run_batch(out, specs, settings, jobs=1, progress=False, retry_failed=True)
    assert (stats['episodes_run'], stats['episodes_failed']) == (0, 1)    # run again
    assert (out / 'runs.csv').read_text() == before
    finish(out, figures=False)
    summary = (out / 'summary.md').read_text()
    assert '**1 episodes failed**' in summary and 'run 400 seed 400: ValueError' in summary
    assert '| sfm | 1 |' in summary


def test_workers_are_spawned_clean_and_start_with_the_shared_data():
    # A module only the parent holds: a forked worker would have it (as it would JAX's
    # threads, once the parent has solved the HJ table).
    sys.modules[PARENT_ONLY] = types.ModuleType(PARENT_ONLY)
    outcomes = []
    try:
        run_tasks(in_a_clean_worker, [['table'], ['table']], 2,
                  lambda *outcome: outcomes.append(outcome), shared={'table': [1, 2]})
    finally:
        del sys.modules[PARENT_ONLY]
    assert outcomes == [('ok', 'table', (False, [1, 2]))] * 2


@pytest.mark.parametrize('name, humans, walls, peripheral', [
    ('crossing_90', 1, 0, 0), ('overtaking', 1, 0, 0), ('corridor', 1, 2, 0),
    ('two_humans', 2, 0, 0), ('three_humans', 3, 0, 1)])
def test_shipped_scenario_files_load_with_what_their_names_promise(name, humans, walls,
                                                                   peripheral):
    scenario = load_scenario_file(ROOT / 'config' / 'scenarios' / f'{name}.yaml')
    assert scenario.name == name
    assert (len(scenario.humans), len(scenario.walls), len(scenario.peripheral)) == (
        humans, walls, peripheral)


@pytest.mark.parametrize('args, message', [
    (['--runs', '200'], 'head-on set has 199 runs'),
    (['--methods', 'ours,rrt'], "unknown method 'rrt'"),
    (['--humans', 'robot'], "unknown human model 'robot'"),
    (['--jobs', '0'], '--jobs must be >= 1'),
    (['--duration', '-1'], '--duration must be > 0'),
    (['--set', 'ego.nonsense=1'], 'nonsense'),
    (['--grid', 'ego.nonsense=1,2'], 'nonsense'),
    (['--grid', 'ego.markup=0.9,-1'], 'ego.markup'),
    (['--grid', 'ego.markup=1.0,1.1', '--set', 'ego.markup=1.1'], 'also fixed by --set'),
    (['--grid', 'ego.markup=1.0,1.0'], 'repeats a value'),
    (['--methods', 'sfm', '--grid', 'ego.markup=1.0,1.1'], 'none of'),
    (['--address', 'auto'], '--address is for --backend ray'),
])
def test_bad_arguments_get_a_clear_error_and_write_nothing(tmp_path, capsys, args, message):
    out = tmp_path / 'bad'
    assert main(['experiment', '--out', str(out), '--quiet', *args]) == 2
    assert message in capsys.readouterr().err
    assert not (out / 'runs.csv').exists()


def test_paper_table_holds_every_cell_read_off_the_papers_figures():
    methods = ('sfm', 'hj', 'oc', 'ours')
    assert list(PAPER) == [(h, m) for h in ('ibr', 'oc') for m in methods]
    for cell in PAPER.values():
        assert list(cell) == ['robot_pi', 'human_pi', 'robot_d2g', 'human_d2g', 'min_dist']
        assert all(len(v) == 5 for v in cell.values())
    assert PAPER[('ibr', 'sfm')]['min_dist'] == (1.00, 0.96, 1.04, 0.17, None)
    assert PAPER[('ibr', 'ours')]['robot_d2g'] == (3.38, None, None, 3.32, 3.54)
    assert PAPER[('oc', 'hj')]['robot_pi'] == (10.3, 5.5, 14.7, 0.15, 19.5)
    # Every value, its type and order as they were when the table was a dict literal.
    digest = hashlib.sha256(repr(list(PAPER.items())).encode()).hexdigest()
    assert digest == '9675b2c3076ca1724814a0a65e2d7bdf11fec8660cff7e6a5a53e501fbcbb715'
