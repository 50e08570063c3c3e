"""
What every legible_nav node's ``main`` does: start ROS, build the node, spin, shut down.

``run_node`` is the one place that deals with process life: it turns an invalid parameter
(``ValueError`` from the node's constructor) into one clear line on stderr and exit status 2,
ends the spin on SIGINT and SIGTERM alike, and always destroys the node (so a node that
overrides ``destroy_node`` -- the recorder closing its bag -- gets to clean up) *before*
rclpy shuts down, while publishing and logging to ``/rosout`` still work. ``--help`` / ``-h``
(before any ``--ros-args``) prints the node's parameters and exits without starting ROS.

Why not rclpy's own signal handlers: they shut the context down from inside the signal
handler, so a node's clean-up can no longer publish (a last zero ``cmd_vel``) or log to
``/rosout`` ("publisher's context is invalid"), and for SIGINT they then call Python's
``default_int_handler``, which raises ``KeyboardInterrupt`` wherever the main thread is --
measured here inside a running callback, where a recorder would leave a torn bag record.
Here a SIGINT or SIGTERM only sets a flag; the executor wakes every ``WAKE_PERIOD_S`` to look
at it, so the node stops within about that time after its current callback returns and logs
"shutting down". A second signal -- a quick double Ctrl-C, a SIGTERM right after the SIGINT,
a terminal and a launcher both signalling -- is noted on stderr and the clean shutdown goes
on; a third one forces the exit (killed by it, as without a handler), saying so, unless the
node is still spinning ``STUCK_AFTER_S`` after the first signal (stuck in a callback): then a
signal raises ``KeyboardInterrupt`` there and the clean-up still runs.

Once the clean-up is done the process only has to exit, which takes a few hundred ms (DDS
tears down); Python puts back the default handlers early in that, so a signal then would
kill the finished process (exit -2 / -15). From then on SIGINT and SIGTERM are ignored, and
the exit status stays the node's. SIGKILL remains the last resort.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass
import os
import signal
import sys
import textwrap
import threading
import time
from types import FrameType
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions


#: Exit status for a node that refused to start because of a bad parameter or ROS argument.
EXIT_INVALID_PARAMETER = 2

#: Longest time (s) the executor waits before it looks at the stop flag again.
WAKE_PERIOD_S = 0.1

#: A node still spinning this long (s) after the first signal is stuck: the next one
#: interrupts it.
STUCK_AFTER_S = 2.0

#: The signal that forces the exit during a clean shutdown (the first one starts it).
FORCING_SIGNAL = 3

#: The arguments that ask for the parameter listing instead of a node.
HELP_FLAGS = ('--help', '-h')

_received_signals: list[tuple[int, float]] = []
# Set once the spin has ended: from then on a second signal must not tear the clean-up
# (a recorder writing its bag summary), which takes well under a second.
_cleaning_up = False
_prog = 'node'


def _note(text: str) -> None:
    """Write one line to stderr from a signal handler (no locks: os.write, not logging)."""
    try:
        os.write(sys.stderr.fileno(), f'[{_prog}] {text}\n'.encode())
    except (OSError, ValueError):
        pass


def _request_stop(signum: int, frame: FrameType | None) -> None:
    """Ask the spin loop to stop; note a second signal; a third one forces the exit."""
    now = time.monotonic()
    _received_signals.append((signum, now))
    name = signal.Signals(signum).name
    count = len(_received_signals)
    if not _cleaning_up and now - _received_signals[0][1] > STUCK_AFTER_S:
        raise KeyboardInterrupt(f'repeated shutdown signal ({name})')
    if count >= FORCING_SIGNAL:
        _note(f'{name} (signal {count}): exiting now, before the clean shutdown is done')
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
    elif count > 1:
        _note(f'{name} during the shutdown: finishing it cleanly (one more signal forces '
              'the exit)')


def _program_name() -> str:
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else 'node'
    return name[:-3] if name.endswith('.py') else name


@dataclass(frozen=True)
class ParameterInfo:
    """One declared parameter as ``--help`` lists it."""

    name: str
    type_name: str         # 'double', 'string array', ... ('' when declared without a value)
    default: Any           # None: declared without a value
    description: str
    constraints: str       # 'allowed range [0, 1]', or ''
    read_only: bool

    def text(self) -> str:
        """Return the listing's entry: name, type and default on one line, then the text."""
        facts = [self.type_name] if self.type_name else []
        facts.append('no default' if self.default is None else
                     f'default {_value_text(self.default)}')
        if self.constraints:
            facts.append(self.constraints)
        if self.read_only:
            facts.append('read only')
        wrapped = textwrap.fill(self.description, width=88, initial_indent='      ',
                                subsequent_indent='      ')
        return f"  {self.name} ({', '.join(facts)})\n{wrapped}"


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_value_text(v) for v in value) + ']'
    return f'{value:g}' if isinstance(value, float) else str(value)


class ParameterListing:
    """
    Stands in for a node while its parameter declarations run, for ``--help``.

    It records every ``declare_parameter`` and answers with the default, so the node's own
    declaration function lists exactly what the node declares, with the descriptions and
    ranges of its descriptors -- without rclpy.init, a DDS participant or anything on the
    ROS graph.
    """

    def __init__(self) -> None:
        self.parameters: list[ParameterInfo] = [ParameterInfo(
            'use_sim_time', 'bool', False, "rclpy's own: take the time from /clock",
            '', False)]

    def declare_parameter(self, name: str, value: Any, descriptor: Any = None) -> Parameter:
        """Record the declaration; return the default as the parameter's value."""
        unset = isinstance(value, Parameter.Type)
        parameter = Parameter(name) if unset else Parameter(name, value=value)
        kind = (value if unset else parameter.type_).name.lower().replace('_', ' ')
        self.parameters.append(ParameterInfo(
            name, kind, None if unset else value,
            getattr(descriptor, 'description', '') or '',
            getattr(descriptor, 'additional_constraints', '') or '',
            bool(getattr(descriptor, 'read_only', False))))
        return parameter

    def set_parameters(self, parameters: Sequence[Parameter]) -> list[SetParametersResult]:
        """Record the values set after a declaration (an empty array's [], say)."""
        for parameter in parameters:
            self._update(parameter.name, default=parameter.value)
        return [SetParametersResult(successful=True) for _ in parameters]

    def describe_parameter(self, name: str) -> ParameterDescriptor:
        """Return a descriptor with the recorded read-only flag."""
        info = next(info for info in self.parameters if info.name == name)
        return ParameterDescriptor(name=name, read_only=info.read_only)

    def set_descriptor(self, name: str, descriptor: ParameterDescriptor) -> None:
        """Record a descriptor changed after the declaration (made read only, say)."""
        self._update(name, read_only=bool(descriptor.read_only))

    def _update(self, name: str, **changes: Any) -> None:
        self.parameters = [dataclasses.replace(info, **changes) if info.name == name else info
                           for info in self.parameters]

    def resolve_topic_name(self, name: str) -> str:
        """Return the name as given (no namespace: nothing is resolved for a listing)."""
        return name


def wants_help(argv: Sequence[str]) -> bool:
    """Tell whether the command line asks for help (``--help``/``-h`` before ``--ros-args``)."""
    words = list(argv[1:])
    if '--ros-args' in words:
        words = words[:words.index('--ros-args')]
    return any(w in HELP_FLAGS for w in words)


def help_text(prog: str, declare: Callable[[Any], Any] | None) -> str:
    """
    Return the ``--help`` text of a node: usage and every parameter it declares.

    declare is the node's declaration function, run on a ``ParameterListing``. Defaults the
    node itself would refuse (their combination) are listed, then the reason is stated.
    """
    lines = [f'usage: {prog} [--help] [--ros-args [-p NAME:=VALUE]... [--params-file FILE] '
             '[-r FROM:=TO]...]', '',
             f'The legible_nav {prog} node. Parameters (set with -p NAME:=VALUE or a '
             'params file):']
    if declare is None:
        return '\n'.join(lines + ['  (this node lists none)'])
    listing = ParameterListing()
    problem = ''
    try:
        declare(listing)
    except ValueError as err:
        problem = str(err)
    lines += [p.text() for p in listing.parameters]
    if problem:
        lines += ['', f'Note: with these defaults alone the node refuses to start: {problem}']
    return '\n'.join(lines)


def run_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None,
             declarations: Callable[[Any], Any] | None = None) -> int:
    """
    Run one node until shutdown and return the process exit status.

    Parameters
    ----------
    node_factory
        Builds the node (usually the node class); it runs after ``rclpy.init``. A
        ``ValueError`` (or rclpy ``ParameterException``) from it means an invalid parameter.
    args
        Command-line arguments for ``rclpy.init`` (None: ``sys.argv``).
    declarations
        The node's parameter declaration function (it takes the node): ``--help`` runs it
        on a ``ParameterListing`` and prints what it declares, without starting ROS.

    Returns
    -------
    int
        0 after a normal shutdown (SIGINT, SIGTERM, or ``rclpy.shutdown``) or ``--help``, the
        code of a ``SystemExit`` raised by a callback, the node's ``exit_code`` attribute if
        it set one, or ``EXIT_INVALID_PARAMETER`` when the node refused its parameters.

    """
    global _cleaning_up, _prog
    prog = _prog = _program_name()
    if wants_help(sys.argv if args is None else list(args)):
        print(help_text(prog, declarations))
        return 0
    _cleaning_up = False
    _received_signals.clear()
    handling = threading.current_thread() is threading.main_thread()
    if handling:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, _request_stop)
    try:
        return _run(prog, node_factory, args)
    finally:
        if handling:
            # The clean-up is done: a signal while the interpreter exits must not kill the
            # process (Python resets its handlers to the default early in the exit).
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, signal.SIG_IGN)


def _run(prog: str, node_factory: Callable[[], Node], args: Sequence[str] | None) -> int:
    """Start ROS, build and spin the node, and always clean up: ``run_node``'s body."""
    global _cleaning_up
    try:
        rclpy.init(args=None if args is None else list(args),
                   signal_handler_options=SignalHandlerOptions.NO)
    except Exception as err:  # noqa: B902 - rclpy raises RCLError (not exported) on bad args
        print(f'{prog}: could not start ROS: {err}', file=sys.stderr)
        return EXIT_INVALID_PARAMETER
    node: Node | None = None
    status = 0
    try:
        try:
            node = node_factory()
        except (ValueError, ParameterException) as err:
            print(f'{prog}: invalid parameter: {err}', file=sys.stderr)
            return EXIT_INVALID_PARAMETER
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while rclpy.ok() and not _received_signals:
                executor.spin_once(timeout_sec=WAKE_PERIOD_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except SystemExit as done:  # a callback ended the node (simulator: episode over)
            if isinstance(done.code, int):
                status = done.code
            elif done.code is not None:
                print(f'{prog}: {done.code}', file=sys.stderr)
                status = 1
        if _received_signals:
            name = signal.Signals(_received_signals[0][0]).name
            node.get_logger().info(f'{name}: shutting down')
        exit_code = getattr(node, 'exit_code', None)
        if isinstance(exit_code, int) and status == 0:
            status = exit_code
        return status
    finally:
        _cleaning_up = True
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
