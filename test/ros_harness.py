"""
Helpers for ROS tests: nodes under test as separate processes, an in-test rclpy node.

``NodeProcess`` runs ``python -m <module> --ros-args ...`` in its own process group with its
output in a file, and stops it the way a terminal or a supervisor would: SIGINT, then
SIGTERM, then SIGKILL, each after a timeout. ``RosTestNode`` is an rclpy node in a private
context (so it never touches the default context of other tests) spun by an executor in a
background thread; tests poll for what they expect with ``wait_for``. ``mcap_messages``
reads a bag with the independent ``mcap`` reader.

This module imports rclpy only inside ``RosTestNode``, so it loads where rclpy is absent.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
import contextlib
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Any


def mcap_messages(bag_dir: Path) -> list[tuple[str, str, int, Any]]:
    """
    (topic, schema name, log time, decoded) of every message in a bag directory's MCAP file.

    Uses only ``mcap`` + ``mcap_ros2.decoder`` (no rosbags, no rclpy): the independent check
    that a bag opens in the tools users have.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = sorted(Path(bag_dir).glob('*.mcap'))
    assert len(files) == 1, f'expected one .mcap file in {bag_dir}, found {files}'
    out = []
    with files[0].open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out.append((channel.topic, schema.name, message.log_time, decoded))
    return out


def param_args(params: Mapping[str, Any]) -> list[str]:
    """``--ros-args`` ``-p name:=value`` pairs; lists become ``[a, b]``, bools lower case."""
    def text(value: Any) -> str:
        if isinstance(value, bool):
            return 'true' if value else 'false'
        if isinstance(value, (list, tuple)):
            return '[' + ', '.join(text(v) for v in value) + ']'
        return str(value)

    args: list[str] = []
    for name, value in params.items():
        args += ['-p', f'{name}:={text(value)}']
    return args


class NodeProcess:
    """One node under test, started as ``sys.executable -m module --ros-args *ros_args``."""

    def __init__(self, module: str, ros_args: Sequence[str] = (), *,
                 env: Mapping[str, str], log_path: Path, cwd: Path | None = None) -> None:
        self.module = module
        self.command = [sys.executable, '-m', module]
        if ros_args:
            self.command += ['--ros-args', *ros_args]
        self.env = dict(env)
        self.log_path = Path(log_path)
        self.cwd = cwd
        self.process: subprocess.Popen | None = None
        self.signals_sent: list[signal.Signals] = []
        self._log_file = None

    def start(self) -> NodeProcess:
        """Start the process (own session and process group), output to log_path."""
        if self.process is not None:
            raise RuntimeError(f'{self.module} was started already')
        self._log_file = self.log_path.open('wb')
        self.process = subprocess.Popen(self.command, env=self.env, cwd=self.cwd,
                                        stdin=subprocess.DEVNULL, stdout=self._log_file,
                                        stderr=subprocess.STDOUT, start_new_session=True)
        return self

    @property
    def pid(self) -> int:
        """Process id (also the process group id)."""
        assert self.process is not None, 'not started'
        return self.process.pid

    @property
    def returncode(self) -> int | None:
        """Exit status once the process has ended (negative: killed by that signal)."""
        return None if self.process is None else self.process.poll()

    @property
    def running(self) -> bool:
        """Whether the process is still alive."""
        return self.process is not None and self.process.poll() is None

    @property
    def killed(self) -> bool:
        """Whether stop() had to use SIGKILL."""
        return signal.SIGKILL in self.signals_sent

    def output(self) -> str:
        """Everything the process wrote so far (stdout and stderr)."""
        if not self.log_path.exists():
            return ''
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, pattern: str, timeout: float = 15.0) -> re.Match:
        """Wait until the output matches the regular expression; fail with the output."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            match = regex.search(self.output())
            if match:
                return match
            if not self.running:
                raise AssertionError(f'{self.module} exited ({self.returncode}) before '
                                     f'printing {pattern!r}:\n{self.output()}')
            if time.monotonic() > deadline:
                raise AssertionError(f'{self.module} did not print {pattern!r} within '
                                     f'{timeout} s:\n{self.output()}')
            time.sleep(0.05)

    def send_signal(self, signum: signal.Signals) -> None:
        """Send a signal to the process group (as a terminal's Ctrl-C does)."""
        if self.running:
            self.signals_sent.append(signum)
            try:
                os.killpg(self.pid, signum)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float) -> int | None:
        """Wait up to timeout seconds for the exit; return the status (None: still running)."""
        assert self.process is not None, 'not started'
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, first: signal.Signals = signal.SIGINT, *, timeout: float = 10.0,
             term_timeout: float = 5.0) -> int:
        """Stop with first (SIGINT), then SIGTERM, then SIGKILL; return the exit status."""
        if self.process is None:
            return 0
        try:
            if self.running:
                self.send_signal(first)
                if self.wait(timeout) is None and first != signal.SIGTERM:
                    self.send_signal(signal.SIGTERM)
                    self.wait(term_timeout)
                if self.running:
                    self.send_signal(signal.SIGKILL)
            return self.process.wait(timeout=10.0)
        finally:
            if self._log_file is not None:
                self._log_file.close()
                self._log_file = None

    def kill(self) -> int:
        """SIGKILL at once (to test what a crash leaves behind); return the exit status."""
        return self.stop(signal.SIGKILL, timeout=10.0)


class RosTestNode:
    """
    An rclpy node for the test itself, in its own context, spun in a background thread.

    Publishers and subscriptions are made through ``node``; ``wait_for`` polls a condition
    while the executor thread delivers messages.
    """

    def __init__(self, name: str, *, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        # No signal handlers (not the default context) and no log files from this process.
        rclpy.init(context=self.context, domain_id=domain_id,
                   args=['--ros-args', '--disable-external-lib-logs'])
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._spin, name=f'{name}-spin', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass
        except BaseException as err:  # noqa: B902 - reported to the test by wait_for
            self._errors.append(err)

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Poll condition until true; fail naming what did not happen within timeout s."""
        deadline = time.monotonic() + timeout
        while not condition():
            if self._errors:
                raise AssertionError(f'the test node failed while waiting for {what}') \
                    from self._errors[0]
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            time.sleep(0.02)

    def call(self, client: Any, request: Any, timeout: float, what: str,
             attempts: int = 3) -> Any:
        """
        Call a service whose request can be repeated; send it again if no answer comes.

        A reply can be lost when the request goes out just after discovery, before the
        server's reply writer has matched this client (Fast DDS): the future then never
        completes, so each attempt waits timeout s and the request is sent again.
        """
        for attempt in range(1, attempts + 1):
            future = client.call_async(request)
            try:
                self.wait_for(future.done, timeout, f'{what} (attempt {attempt})')
                return future.result()
            except AssertionError:
                client.remove_pending_request(future)
                if attempt == attempts or self._errors:
                    raise
        raise AssertionError(f'no answer to {what}')

    def close(self) -> None:
        """Stop the spin thread, destroy the node and shut the context down."""
        import rclpy
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextlib.contextmanager
def in_process_planner(ros_env: Mapping[str, str], *ros_args: str) -> Iterator[Any]:
    """Yield a PlannerNode made in this process, in a private context, never spun."""
    import rclpy
    from rclpy.context import Context
    from legible_nav.nodes.planner import PlannerNode

    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']),
               args=['--ros-args', '--disable-external-lib-logs', *ros_args])
    try:
        node = PlannerNode(context=context)
        try:
            yield node
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def robot_stack_publishers(node: Any, human: str = 'human') -> tuple[Any, Any, Any, Any]:
    """
    Return the publishers a robot stack feeds the planner with, on an rclpy node.

    (odom, <human>/pose, <human>/twist, goal_pose), the goal latched (transient local) as a
    route planner's or RViz's goal would be kept.
    """
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return (node.create_publisher(Odometry, 'odom', 10),
            node.create_publisher(PoseStamped, f'{human}/pose', 10),
            node.create_publisher(TwistStamped, f'{human}/twist', 10),
            node.create_publisher(PoseStamped, 'goal_pose', latched))


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Return {'ego.markup': 1.05, ...} of nested parameter mappings (a params file's)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(flatten(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out
