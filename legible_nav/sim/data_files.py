"""
Where the package's data files are: ``config/`` (node parameters, scenario files).

setup.py installs ``config/*.yaml`` and ``config/scenarios/*.yaml`` into
``share/legible_nav/config`` under the install prefix (colcon's install space, or pip's
``sys.prefix``); a checkout has them in ``config/`` at its root, which is laid out as that share
directory. ``share_directories`` lists the places in lookup order; ``data_path`` and
``config_path`` return the first that has the file asked for, so the package finds its data
whether it was installed by colcon, installed by pip, or runs from its source tree.
"""

from __future__ import annotations

from pathlib import Path
import sys

try:
    from ament_index_python.packages import get_package_share_directory
except ImportError:       # not a ROS installation: the install prefix and the source tree only
    get_package_share_directory = None


PACKAGE = 'legible_nav'
# The root of the checkout when the package runs from its source tree (editable install).
SOURCE_TREE = Path(__file__).resolve().parents[2]


def _ament_share_directory() -> tuple[Path | None, str]:
    """Return the ament index's share directory of the package (or None) and why not."""
    if get_package_share_directory is None:
        return None, 'ament_index_python is not importable'
    try:
        return Path(get_package_share_directory(PACKAGE, print_warning=False)), ''
    except (LookupError, OSError) as err:     # not in the index, or no AMENT_PREFIX_PATH
        return None, f'{PACKAGE} is not in it ({err})'


def share_directories(prefix: str | Path | None = None) -> list[tuple[str, Path]]:
    """
    Return (place, directory) of every share directory the package may have, in lookup order.

    1. the ament index (a ROS installation), when ``ament_index_python`` is importable and
       the package is registered under a prefix of ``AMENT_PREFIX_PATH``;
    2. ``prefix``/share/legible_nav, where pip puts setup.py's data files (``prefix``:
       ``sys.prefix`` unless given);
    3. the source tree (an editable install or a checkout on ``PYTHONPATH``).
    """
    places = []
    ament, _ = _ament_share_directory()
    if ament is not None:
        places.append(('ament index', ament))
    root = Path(sys.prefix if prefix is None else prefix)
    places.append(('install prefix', root / 'share' / PACKAGE))
    places.append(('source tree', SOURCE_TREE))
    return places


def data_path(relative: str | Path, prefix: str | Path | None = None) -> Path:
    """
    Return the first ``share_directories(prefix)`` entry joined with ``relative`` that exists.

    Raises FileNotFoundError naming every place looked in.
    """
    places = share_directories(prefix)
    for _, directory in places:
        candidate = directory / relative
        if candidate.exists():
            return candidate
    looked = [f'{place}: {directory / relative}' for place, directory in places]
    _, why_not = _ament_share_directory()
    if why_not:
        looked.insert(0, f'ament index: not used, {why_not}')
    raise FileNotFoundError(f'{PACKAGE} data file {relative} not found; looked in\n  '
                            + '\n  '.join(looked))


def config_path(relative: str | Path = '', prefix: str | Path | None = None) -> Path:
    """Return ``config/relative`` of the package's data (``data_path``)."""
    return data_path(Path('config') / relative, prefix)
