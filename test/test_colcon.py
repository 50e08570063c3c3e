"""colcon builds the package in a fresh workspace; what it installs is what ros2 run finds."""

import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys

import pytest


REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ('planner', 'planner_lifecycle', 'simulator', 'recorder', 'viewer')
COLCON = Path(sys.executable).with_name('colcon')


@pytest.fixture(scope='module')
def install(tmp_path_factory) -> Path:
    """Build a copy of this repository with colcon; return install/legible_nav."""
    if not COLCON.exists():
        pytest.skip(f'colcon is not installed next to {sys.executable}')
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(REPO, ws / 'src' / 'legible_nav', ignore=shutil.ignore_patterns(
        '.git', '__pycache__', '*.egg-info', 'build', 'install', 'log', 'runs', 'bags',
        '.venv', '.pytest_cache', '.hypothesis'))
    env = dict(os.environ, PATH=f'{COLCON.parent}{os.pathsep}{os.environ.get("PATH", "")}')
    env.pop('AMENT_PREFIX_PATH', None)
    env.pop('PYTHONPATH', None)
    done = subprocess.run([str(COLCON), 'build', '--base-paths', 'src'], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return ws / 'install' / 'legible_nav'


def test_colcon_test_collects_every_test_module_and_runs_the_tests_it_is_asked_for(install):
    # One quick test is run; collecting the suite imports every test module, so a test
    # dependency missing from the environment colcon test builds is a collection error.
    ws = install.parents[1]
    env = dict(os.environ, PATH=f'{COLCON.parent}{os.pathsep}{os.environ.get("PATH", "")}',
               MPLBACKEND='Agg')
    env.pop('AMENT_PREFIX_PATH', None)
    env.pop('PYTHONPATH', None)
    done = subprocess.run([str(COLCON), 'test', '--base-paths', 'src', '--packages-select',
                           'legible_nav', '--pytest-args', '-k',
                           'test_every_import_of_the_tests_is_a_declared_dependency'],
                          cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    log = (ws / 'log' / 'latest_test' / 'legible_nav' / 'stdout_stderr.log').read_text()
    assert done.returncode == 0, done.stdout + done.stderr
    summary = log.strip().splitlines()[-1]
    assert re.search(r' 1 passed, \d+ deselected in ', summary) and 'error' not in summary, log
    result = subprocess.run([str(COLCON), 'test-result', '--test-result-base', 'build'],
                            cwd=ws, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert '1 test, 0 errors, 0 failures, 0 skipped' in result.stdout


def _installed_env(install: Path, base: dict[str, str] | None = None) -> dict[str, str]:
    """Set what sourcing install/setup.bash sets for this package (none of the repo)."""
    env = dict(base or os.environ)
    site = next((install / 'lib').glob('python3*/site-packages'))
    env['AMENT_PREFIX_PATH'] = str(install)
    env['PYTHONPATH'] = str(site)
    return env


def test_colcon_installs_every_executable_config_and_the_ament_index_entry(install):
    for name in EXECUTABLES:
        exe = install / 'lib' / 'legible_nav' / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    for name in ('planner.yaml', 'simulator.yaml'):
        assert (install / 'share' / 'legible_nav' / 'config' / name).is_file()
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'legible_nav').is_file()
    lookup = subprocess.run(
        [sys.executable, '-c', 'from ament_index_python.packages import get_package_prefix;'
         "print(get_package_prefix('legible_nav'))"],
        env=_installed_env(install), capture_output=True, text=True, timeout=60, cwd='/')
    assert lookup.returncode == 0, lookup.stderr
    assert Path(lookup.stdout.strip()) == install
    where = subprocess.run([sys.executable, '-c',
                            'import legible_nav; print(legible_nav.__file__)'],
                           env=_installed_env(install), capture_output=True, text=True,
                           timeout=60, cwd='/')
    assert Path(where.stdout.strip()).is_relative_to(install), where.stdout + where.stderr
    # The scripts find the installed executables the way ros2 run does.
    common = install / 'share' / 'legible_nav' / 'scripts' / 'common.sh'
    env = _installed_env(install, {'PATH': '/usr/bin:/bin', 'LEGIBLE_NAV_VENV': sys.prefix,
                                   'HOME': str(install)})
    found = subprocess.run(['bash', '-c', f'source "{common}"; ln_node_command planner'],
                           env=env, capture_output=True, text=True, timeout=60, cwd='/')
    assert found.stdout.strip() == str(install / 'lib' / 'legible_nav' / 'planner'), \
        found.stderr


@pytest.mark.ros
def test_installed_planner_starts_with_the_installed_config_and_publishes(
        install, ros_env, ros_node, tmp_path):
    from geometry_msgs.msg import TwistStamped

    received = []
    ros_node.node.create_subscription(TwistStamped, 'cmd_vel', received.append, 10)
    config = install / 'share' / 'legible_nav' / 'config' / 'planner.yaml'
    log = (tmp_path / 'planner.log').open('wb')
    planner = subprocess.Popen(
        [str(install / 'lib' / 'legible_nav' / 'planner'), '--ros-args', '--params-file',
         str(config)], env=_installed_env(install, ros_env), stdout=log,
        stderr=subprocess.STDOUT, cwd=tmp_path, start_new_session=True)
    try:
        ros_node.wait_for(lambda: len(received) >= 3 or planner.poll() is not None, 60,
                          'cmd_vel from the installed planner')
        assert planner.poll() is None, (tmp_path / 'planner.log').read_text()
        # No odometry yet: it says so with zero velocity, stamped as planner.yaml asks.
        assert all(m.twist.linear.x == 0.0 and m.header.frame_id == 'base_link'
                   for m in received)
    finally:
        os.killpg(planner.pid, signal.SIGINT)
        status = planner.wait(timeout=20)
        log.close()
    assert status == 0, (tmp_path / 'planner.log').read_text()
