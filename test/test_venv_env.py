"""scripts/venv_env.sh: the venv as an ament prefix of legible_nav, and its env file."""

import os
from pathlib import Path
import subprocess
import sys

import pytest


REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)          # the venv running the tests, legible_nav installed in it
MARKER = Path('share') / 'ament_index' / 'resource_index' / 'packages' / 'legible_nav'


def _venv_env(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(['bash', str(REPO / 'scripts' / 'venv_env.sh'), *args],
                          capture_output=True, text=True, timeout=60)


@pytest.fixture
def env_file(tmp_path) -> Path:
    done = _venv_env(str(VENV), str(tmp_path / 'prefix'))
    assert done.returncode == 0, done.stderr
    return Path(done.stdout.strip())


def _sourced(shell: str, env_file: Path, command: str, **env: str) -> str:
    done = subprocess.run([shell, '-c', f'. "{env_file}"; {command}'], capture_output=True,
                          text=True, timeout=60,
                          env={'PATH': '/usr/bin:/bin', 'HOME': str(env_file.parent), **env})
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.parametrize('shell', ['bash', 'sh'])
def test_env_file_puts_a_prefix_holding_legible_nav_first_on_ament_prefix_path(
        env_file, shell):
    path = _sourced(shell, env_file, 'echo "$AMENT_PREFIX_PATH"',
                    AMENT_PREFIX_PATH='/opt/ros/jazzy').split(os.pathsep)
    assert path[-1] == '/opt/ros/jazzy'
    assert [p for p in path if (Path(p) / MARKER).is_file()] == [path[0]]
    assert _sourced(shell, env_file, 'echo "$AMENT_PREFIX_PATH"') == path[0]
    # sourced twice (a second shell level, .bashrc): the prefix is there once
    twice = _sourced(shell, env_file, f'. "{env_file}"; echo "$AMENT_PREFIX_PATH"')
    assert twice == path[0]
    assert _sourced(shell, env_file, 'echo "$LEGIBLE_NAV_VENV"') == str(VENV)


def test_ament_index_finds_legible_nav_its_executables_and_config_through_the_env_file(
        env_file):
    script = ('from ament_index_python.packages import get_package_prefix; '
              'from legible_nav.sim.data_files import config_path, share_directories; '
              "print(get_package_prefix('legible_nav')); print(share_directories()[0][0]); "
              "print(config_path('planner.yaml'))")
    lines = _sourced('bash', env_file, f'"{sys.executable}" -c "{script}"',
                     PYTHONPATH=str(REPO)).splitlines()
    prefix = Path(lines[0])
    assert prefix == env_file.parent and lines[1] == 'ament index'
    assert Path(lines[2]).read_text() == (REPO / 'config' / 'planner.yaml').read_text()
    for name in ('planner', 'simulator', 'recorder', 'viewer'):
        exe = prefix / 'lib' / 'legible_nav' / name
        assert os.access(exe, os.X_OK) and exe.resolve() == (VENV / 'bin' / name).resolve()


def test_venv_env_leaves_what_a_regular_install_put_in_the_prefix_alone(tmp_path):
    prefix = tmp_path / 'prefix'
    installed = prefix / 'share' / 'legible_nav' / 'config'
    installed.mkdir(parents=True)
    (installed / 'planner.yaml').write_text('installed: true\n')
    (prefix / MARKER).parent.mkdir(parents=True)
    (prefix / MARKER).write_text('')
    done = _venv_env(str(VENV), str(prefix))
    assert done.returncode == 0, done.stderr
    assert not installed.is_symlink()
    assert (installed / 'planner.yaml').read_text() == 'installed: true\n'
    # run again (setup_venv.sh runs it every time): the same result
    assert _venv_env(str(VENV), str(prefix)).stdout == done.stdout


def test_venv_env_refuses_what_is_not_a_venv(tmp_path):
    done = _venv_env(str(tmp_path))
    assert done.returncode == 2 and 'usage' in done.stderr
    assert not (tmp_path / 'legible_nav.env').exists()
