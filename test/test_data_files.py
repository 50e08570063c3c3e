"""The package finds its config/ files in the ament index, the install prefix or the checkout."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

from legible_nav.sim import data_files
from legible_nav.sim.data_files import config_path, share_directories
import pytest


REPO_ROOT = Path(__file__).resolve().parents[1]
SCENARIO = Path('scenarios') / 'corridor.yaml'


def make_prefix(root: Path, ament: bool = False) -> Path:
    """Lay out an install prefix as setup.py's data_files do (and register it with ament)."""
    share = root / 'share' / 'legible_nav'
    (share / 'config' / 'scenarios').mkdir(parents=True)
    for path in (REPO_ROOT / 'config').glob('*.yaml'):
        shutil.copy(path, share / 'config')
    for path in (REPO_ROOT / 'config' / 'scenarios').glob('*.yaml'):
        shutil.copy(path, share / 'config' / 'scenarios')
    if ament:
        index = root / 'share' / 'ament_index' / 'resource_index' / 'packages'
        index.mkdir(parents=True)
        (index / 'legible_nav').touch()
    return root


@pytest.fixture
def no_ament_prefix(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)


def test_a_checkout_finds_the_config_of_its_source_tree(no_ament_prefix, tmp_path):
    empty_prefix = tmp_path / 'prefix'
    assert config_path(SCENARIO, prefix=empty_prefix) == REPO_ROOT / 'config' / SCENARIO
    assert config_path(prefix=empty_prefix) == REPO_ROOT / 'config'


def test_the_install_prefix_comes_before_the_source_tree(no_ament_prefix, tmp_path):
    prefix = make_prefix(tmp_path / 'prefix')
    share = prefix / 'share' / 'legible_nav'
    assert config_path(SCENARIO, prefix=prefix) == share / 'config' / SCENARIO
    assert [place for place, _ in share_directories(prefix)] == ['install prefix',
                                                                 'source tree']


def test_the_ament_index_comes_first(monkeypatch, tmp_path):
    if data_files.get_package_share_directory is None:
        pytest.skip('ament_index_python is not installed')
    ros = make_prefix(tmp_path / 'ros', ament=True)
    pip = make_prefix(tmp_path / 'pip')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(ros))
    assert config_path(SCENARIO, prefix=pip) == ros / 'share' / 'legible_nav' / 'config' / SCENARIO
    assert [place for place, _ in share_directories(pip)] == ['ament index', 'install prefix',
                                                              'source tree']


def test_without_ament_index_python_the_ament_index_is_skipped(monkeypatch, tmp_path):
    ros = make_prefix(tmp_path / 'ros', ament=True)
    pip = make_prefix(tmp_path / 'pip')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(ros))
    monkeypatch.setattr(data_files, 'get_package_share_directory', None)
    assert config_path(SCENARIO, prefix=pip) == pip / 'share' / 'legible_nav' / 'config' / SCENARIO


def test_a_missing_file_names_every_place_looked_in(no_ament_prefix, tmp_path):
    prefix = make_prefix(tmp_path / 'prefix')
    with pytest.raises(FileNotFoundError) as err:
        config_path('scenarios/no_such_scenario.yaml', prefix=prefix)
    text = str(err.value)
    assert 'ament index: not used' in text
    assert str(prefix / 'share' / 'legible_nav' / 'config' / 'scenarios') in text
    assert str(REPO_ROOT / 'config' / 'scenarios' / 'no_such_scenario.yaml') in text


def test_an_installed_package_finds_its_config_under_sys_prefix(tmp_path):
    # An installed (not editable) layout: the package alone in a site directory, nothing of
    # the checkout beside it, its data files under the interpreter's prefix.
    site = tmp_path / 'lib' / 'site-packages'
    shutil.copytree(REPO_ROOT / 'legible_nav', site / 'legible_nav',
                    ignore=shutil.ignore_patterns('__pycache__'))
    prefix = make_prefix(tmp_path / 'prefix')
    code = ('import sys; sys.prefix = sys.argv[1]; '
            'from legible_nav.sim.data_files import config_path; '
            'import legible_nav; print(legible_nav.__file__); print(config_path(sys.argv[2]))')
    env = {k: v for k, v in os.environ.items() if k != 'AMENT_PREFIX_PATH'}
    env['PYTHONPATH'] = str(site)
    out = subprocess.run([sys.executable, '-c', code, str(prefix), str(SCENARIO)], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    imported, found = out.stdout.split()
    assert Path(imported) == site / 'legible_nav' / '__init__.py'
    assert Path(found) == prefix / 'share' / 'legible_nav' / 'config' / SCENARIO
