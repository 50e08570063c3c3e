"""
Style checks.

ament_flake8 and ament_pep257, as `colcon test` runs them for an ament_python package.
"""

from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]
PATHS = [str(ROOT / 'legible_nav'), str(ROOT / 'test'), str(ROOT / 'setup.py')]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    ament_flake8 = pytest.importorskip('ament_flake8.main')
    # ament's own configuration (google import order, max line 99), as colcon test runs it
    rc, errors = ament_flake8.main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    ament_pep257 = pytest.importorskip('ament_pep257.main')
    rc = ament_pep257.main(argv=[str(ROOT / 'legible_nav'), str(ROOT / 'test')])
    assert rc == 0, 'found code style errors / warnings'
