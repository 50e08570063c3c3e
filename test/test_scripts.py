"""The node scripts end to end, their arguments, and scripts/common.sh's choices."""

import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest


REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)          # the venv running the tests: the scripts use it too

SHORT_SCENARIO = """\
name: short-head-on
duration: 1.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [10.0, 0.0, 3.141592653589793, 0.0], goal: [0.0, 0.0]}
"""


def _script_env(ros_env: dict[str, str], **extra: str) -> dict[str, str]:
    env = dict(ros_env)
    env.update({'LEGIBLE_NAV_VENV': str(VENV), 'MPLBACKEND': 'Agg', **extra})
    env.pop('DISPLAY', None)
    env.pop('WAYLAND_DISPLAY', None)
    env.pop('AMENT_PREFIX_PATH', None)
    return env


def _children_of(stderr: str) -> dict[str, int]:
    return {name: int(pid) for name, pid in re.findall(r'started (\w+) \(pid (\d+)\)', stderr)}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.ros
def test_run_episode_script_prints_the_episode_metrics_as_its_last_line(ros_env, tmp_path):
    from legible_nav.evaluation.store import json_ready
    from legible_nav.evaluation.metrics import episode_metrics
    from legible_nav.sim.policies import make_robot_policy
    from legible_nav.sim.scenarios import load_scenario_file
    from legible_nav.sim.world import run_episode

    scenario_file = tmp_path / 'short.yaml'
    scenario_file.write_text(SHORT_SCENARIO)
    out = tmp_path / 'run'
    done = subprocess.run(['bash', str(REPO / 'scripts' / 'run_episode.sh'), '--human', 'ibr',
                           '--scenario-file', str(scenario_file), '--out', str(out)],
                          capture_output=True, text=True, timeout=300,
                          env=_script_env(ros_env), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    metrics = json.loads(lines[-1])
    assert f'bag: {out / "bag"}' in lines
    assert (out / 'bag' / 'metadata.yaml').exists()
    assert (out / 'run.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    result = run_episode(load_scenario_file(scenario_file), make_robot_policy('ours'), 'ibr',
                         seed=0, method='ours')
    expected = json.loads(json.dumps(json_ready(episode_metrics(result))))
    assert set(metrics) == set(expected)
    assert metrics['steps'] == 10 and metrics['scenario'] == 'short-head-on'
    assert metrics['min_dist'] == pytest.approx(expected['min_dist'], abs=1e-6)
    for key in ('pi', 'd2g', 'acc', 'path_length', 'inconvenience'):
        assert metrics['robot'][key] == pytest.approx(expected['robot'][key], abs=1e-6), key
        assert metrics['human'][key] == pytest.approx(expected['human'][key], abs=1e-6), key
    assert 'exited with status' not in done.stderr and 'ignored SIGINT' not in done.stderr
    children = _children_of(done.stderr)
    assert set(children) == {'recorder', 'planner', 'simulator'}
    assert not any(_alive(pid) for pid in children.values())


# Run a command with SIGINT at its default, as from a terminal. Started from a shell without
# job control (`cmd &`), the test run has SIGINT ignored, the children inherit that, and a
# non-interactive bash cannot trap a signal ignored on entry (no Ctrl-C could reach it then).
_DEFAULT_SIGINT = [sys.executable, '-c', 'import os, signal, sys; '
                   'signal.signal(signal.SIGINT, signal.SIG_DFL); '
                   'os.execvp(sys.argv[1], sys.argv[1:])']


@pytest.mark.ros
def test_hitl_script_stops_every_node_on_ctrl_c_and_leaves_a_closed_bag(ros_env, tmp_path):
    out = tmp_path / 'hitl'
    log = tmp_path / 'hitl.err'
    with log.open('w') as err:
        script = subprocess.Popen([*_DEFAULT_SIGINT, 'bash', str(REPO / 'scripts' / 'hitl.sh'),
                                   '--out', str(out)], stdout=subprocess.PIPE, stderr=err,
                                  text=True, env=_script_env(ros_env), cwd=tmp_path,
                                  start_new_session=True)
        try:
            deadline = time.monotonic() + 60
            # Running: the viewer (started last) has drawn a frame.
            while not list((out / 'frames').glob('frame_*.png')):
                assert script.poll() is None, log.read_text()
                assert time.monotonic() < deadline, log.read_text()
                time.sleep(0.2)
            time.sleep(1.0)
            os.killpg(script.pid, signal.SIGINT)     # Ctrl-C in the terminal
            status = script.wait(timeout=60)
        finally:
            if script.poll() is None:
                os.killpg(script.pid, signal.SIGKILL)
    stderr = log.read_text()
    # the nodes' logs too: a node ending on its own looks like this from the script's side
    logs = ''.join(f'\n--- {p.name}:\n' + p.read_text()[-2000:]
                   for p in sorted((out / 'logs').glob('*.log')))
    assert status == 130, stderr + logs
    assert (out / 'bag' / 'metadata.yaml').exists(), stderr
    assert f'closed bag: {out / "bag"}' in stderr
    assert 'exited with status' not in stderr and 'ignored SIGINT' not in stderr
    children = _children_of(stderr)
    assert set(children) == {'recorder', 'planner', 'simulator', 'viewer'}
    assert not any(_alive(pid) for pid in children.values())


def _common(snippet: str, env: dict[str, str]) -> str:
    done = subprocess.run(['bash', '-c', f'source "{REPO}/scripts/common.sh"; {snippet}'],
                          capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_common_sh_runs_nodes_as_modules_without_ros2_or_an_install(tmp_path):
    env = {'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path), 'LEGIBLE_NAV_VENV': str(VENV)}
    assert _common('ln_node_command planner', env).splitlines() == \
        [str(VENV / 'bin' / 'python'), '-m', 'legible_nav.nodes.planner']


def test_common_sh_prefers_ros2_run_when_ros2_is_on_path(tmp_path):
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    ros2 = bin_dir / 'ros2'
    ros2.write_text('#!/bin/sh\nexit 0\n')
    ros2.chmod(0o755)
    env = {'PATH': f'{bin_dir}:/usr/bin:/bin', 'HOME': str(tmp_path),
           'LEGIBLE_NAV_VENV': str(VENV)}
    assert _common('ln_node_command viewer', env).splitlines() == \
        ['ros2', 'run', 'legible_nav', 'viewer']


def test_common_sh_keeps_dds_on_this_host_in_its_own_domain_unless_told(tmp_path):
    env = {'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path), 'LEGIBLE_NAV_VENV': str(VENV)}
    snippet = 'ln_ros_defaults 2>/dev/null; echo $ROS_DOMAIN_ID $ROS_AUTOMATIC_DISCOVERY_RANGE'
    domain, scope = _common(snippet, env).split()
    assert 1 <= int(domain) <= 101 and scope == 'LOCALHOST'
    env.update(ROS_DOMAIN_ID='7', ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    assert _common(snippet, env) == '7 SUBNET'


NODE_SCRIPTS = ('run_episode.sh', 'hitl.sh', 'soak.sh')


def _run_script(script: str, args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    env = {'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path), 'LEGIBLE_NAV_VENV': str(VENV)}
    return subprocess.run(['bash', str(REPO / 'scripts' / script), *args],
                          capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path)


@pytest.mark.parametrize('script', NODE_SCRIPTS)
def test_scripts_reject_unknown_arguments(script, tmp_path):
    done = _run_script(script, ['--fast'], tmp_path)
    assert done.returncode == 2 and 'unknown argument --fast' in done.stderr
    assert 'Usage:' in done.stderr


@pytest.mark.parametrize('script', NODE_SCRIPTS)
def test_scripts_refuse_an_option_without_its_value(script, tmp_path):
    done = _run_script(script, ['--out'], tmp_path)
    assert done.returncode == 2 and '--out needs a value' in done.stderr
    assert 'Usage:' in done.stderr


@pytest.mark.parametrize('script', NODE_SCRIPTS)
def test_script_help_prints_its_header_comment_and_nothing_else(script, tmp_path):
    lines = (REPO / 'scripts' / script).read_text().splitlines()[1:]
    header = [re.sub(r'^# ?', '', line) for line in
              lines[:next(i for i, line in enumerate(lines) if not line.startswith('#'))]]
    done = _run_script(script, ['--help'], tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == header
    assert header[0] and any(line.startswith(f'Usage: scripts/{script}') for line in header)


def test_common_sh_parses_each_option_into_its_variable(tmp_path):
    env = {'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path), 'LEGIBLE_NAV_VENV': str(VENV)}
    snippet = ('a=default; b=""; ln_parse_args --a a --a-file a --b b -- '
               '--b 2 --a-file "one two"; echo "$a|$b"')
    assert _common(snippet, env) == 'one two|2'
