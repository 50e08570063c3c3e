"""
Shared fixtures for the ROS tests: an isolated ROS environment per test, node processes.

Every ROS test gets its own ``ROS_DOMAIN_ID``, reserved with a lock file
(``legible_nav.nodes.ros_domains``) so that parallel pytest runs on this machine (other
checkouts, CI jobs) and the node benchmark never share a domain, DDS discovery
limited to this host, and ROS log files under the test's tmp_path. Nodes under test run as
separate processes (``ros_harness.NodeProcess``) that are always stopped at the end of the
test; the test itself may create an rclpy node in its own context (``ros_node``).

Tests marked ``ros`` are skipped, with the import error as the reason, where rclpy is absent.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import os
from pathlib import Path
import subprocess
import sys

from legible_nav.nodes.ros_domains import reserve_domain
import pytest
from ros_harness import NodeProcess, RosTestNode


REPO_ROOT = Path(__file__).resolve().parents[1]


def _rclpy_import_error() -> str | None:
    try:
        import rclpy  # noqa: F401
    except Exception as err:  # noqa: B902 - missing wheel, missing librmw, ...
        return f'rclpy cannot be imported ({type(err).__name__}: {err})'
    return None


_RCLPY_ERROR = _rclpy_import_error()


def pytest_configure(config: pytest.Config) -> None:
    """Register the ``ros`` marker (also listed in pytest.ini, for --strict-markers)."""
    config.addinivalue_line('markers',
                            'ros: runs real ROS 2 nodes over DDS in separate processes')


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip ``ros`` tests cleanly when rclpy is unavailable."""
    if _RCLPY_ERROR is None:
        return
    skip = pytest.mark.skip(reason=_RCLPY_ERROR)
    for item in items:
        if 'ros' in item.keywords:
            item.add_marker(skip)


@contextlib.contextmanager
def _isolated_ros_env(log_dir: Path, monkeypatch: pytest.MonkeyPatch
                      ) -> Iterator[dict[str, str]]:
    """Reserve a domain and give the environment of ``ros_env``, logs under log_dir."""
    domain, fd = reserve_domain()
    log_dir = log_dir / 'ros_log'
    log_dir.mkdir()
    env = dict(os.environ)
    python_path = [str(REPO_ROOT)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep)
                                      if p]
    env.update({
        'ROS_DOMAIN_ID': str(domain),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_LOG_DIR': str(log_dir),
        'PYTHONPATH': os.pathsep.join(python_path),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_COLORIZED_OUTPUT': '0',
    })
    env.pop('ROS_STATIC_PEERS', None)
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; the range above replaces it
    # The in-test rclpy node (ros_node) reads them from this process's environment.
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR'):
        monkeypatch.setenv(key, env[key])
    monkeypatch.delenv('ROS_STATIC_PEERS', raising=False)
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    try:
        yield env
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def _node_starter(env: dict[str, str], log_dir: Path) -> Iterator:
    """Give ``start_node``'s start function; stop every node it started on exit."""
    started: list[NodeProcess] = []

    def start(name: str, *ros_args: str, module: str | None = None) -> NodeProcess:
        log_path = log_dir / f'{name}-{len(started)}.log'
        process = NodeProcess(module or f'legible_nav.nodes.{name}', ros_args, env=env,
                              log_path=log_path, cwd=log_dir)
        started.append(process)
        process.start()
        return process

    try:
        yield start
    finally:
        killed = False
        for process in started:
            process.stop()
            killed = killed or process.killed
        if killed:
            # SIGKILL leaves Fast DDS shared-memory segments behind; this removes only
            # segments no live process holds.
            fastdds = Path(sys.executable).with_name('fastdds')
            if fastdds.exists():
                subprocess.run([str(fastdds), 'shm', 'clean'], env=env, timeout=30,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               check=False)


@pytest.fixture
def ros_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, str]]:
    """
    Environment for ROS processes of one test (also applied to this pytest process).

    A unique ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (no discovery
    traffic off this host), ``ROS_LOG_DIR`` in tmp_path, and ``PYTHONPATH`` starting with the
    repository so ``python -m legible_nav.nodes.<name>`` runs the code under test.
    """
    with _isolated_ros_env(tmp_path, monkeypatch) as env:
        yield env


@pytest.fixture
def start_node(ros_env: dict[str, str], tmp_path: Path) -> Iterator:
    """
    Start ``legible_nav.nodes.<name>`` processes; every one is stopped at test end.

    ``start_node('recorder', '-p', 'output:=/x')`` returns a running ``NodeProcess`` whose
    output goes to ``tmp_path/<name>-<k>.log``.
    """
    with _node_starter(ros_env, tmp_path) as start:
        yield start


@pytest.fixture(scope='module')
def module_ros_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """``ros_env`` shared by the tests of one module (one domain for all of them)."""
    with pytest.MonkeyPatch.context() as monkeypatch, \
            _isolated_ros_env(tmp_path_factory.mktemp('module_ros'), monkeypatch) as env:
        yield env


@pytest.fixture(scope='module')
def module_start_node(module_ros_env: dict[str, str],
                      tmp_path_factory: pytest.TempPathFactory) -> Iterator:
    """``start_node`` for nodes shared by the tests of one module: stopped at module end."""
    with _node_starter(module_ros_env, tmp_path_factory.mktemp('module_nodes')) as start:
        yield start


@pytest.fixture(scope='module')
def module_ros_node(module_ros_env: dict[str, str]) -> Iterator[RosTestNode]:
    """``ros_node`` in the domain of ``module_ros_env``, shared by the tests of one module."""
    node = RosTestNode('legible_nav_module_test',
                       domain_id=int(module_ros_env['ROS_DOMAIN_ID']))
    try:
        yield node
    finally:
        node.close()


@pytest.fixture
def ros_node(ros_env: dict[str, str]) -> Iterator[RosTestNode]:
    """Give the test an rclpy node in its own context, spun by a background thread."""
    node = RosTestNode('legible_nav_test', domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        yield node
    finally:
        node.close()


@pytest.fixture
def osqp_tolerances(monkeypatch) -> list:
    """Record the tolerance of every OSQP solve from now on (None: the settings' own)."""
    from legible_nav.core.osqp_session import OSQPSession

    used: list = []
    solve = OSQPSession.solve

    def recording(session):
        used.append(session.tolerance)
        return solve(session)

    monkeypatch.setattr(OSQPSession, 'solve', recording)
    return used
