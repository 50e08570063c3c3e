"""
What every legible_nav node's ``main`` does: start ROS, build the node, spin, shut down.

``run_node`` is the one place that deals with process life: it turns an invalid parameter
(``ValueError`` from the node's constructor) into one clear line on stderr and exit status 2,
ends the spin on SIGINT and SIGTERM alike, and always destroys the node (so a node that
overrides ``destroy_node`` -- the recorder closing its bag -- gets to clean up) *before*
rclpy shuts down, while publishing and logging to ``/rosout`` still work.

Why not rclpy's own signal handlers: they shut the context down from inside the signal
handler, so a node's clean-up can no longer publish (a last zero ``cmd_vel``) or log to
``/rosout`` ("publisher's context is invalid"), and for SIGINT they then call Python's
``default_int_handler``, which raises ``KeyboardInterrupt`` wherever the main thread is --
measured here inside a running callback, where a recorder would leave a torn bag record.
Here a SIGINT or SIGTERM only sets a flag; the executor wakes every ``WAKE_PERIOD_S`` to look
at it, so the node stops within about that time after its current callback returns. Further
signals are ignored -- a quick double Ctrl-C or a SIGTERM right after the SIGINT must not tear
a bag being written or closed -- unless the node is still spinning ``STUCK_AFTER_S`` after
the first one (stuck in a callback): then a signal raises ``KeyboardInterrupt`` there.
Clean-up after the spin is never interrupted; SIGKILL remains the last resort.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import os
import signal
import sys
import threading
import time
from types import FrameType

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


#: Exit status for a node that refused to start because of a bad parameter or ROS argument.
EXIT_INVALID_PARAMETER = 2

#: Longest time (s) the executor waits before it looks at the stop flag again.
WAKE_PERIOD_S = 0.1

#: A node still spinning this long (s) after the first signal is stuck: the next one
#: interrupts it.
STUCK_AFTER_S = 2.0

_received_signals: list[tuple[int, float]] = []
# Set once the spin has ended: from then on further signals must not tear the clean-up
# (a recorder writing its bag summary), which takes well under a second.
_cleaning_up = False


def _request_stop(signum: int, frame: FrameType | None) -> None:
    """Ask the spin loop to stop; interrupt only a node that has not stopped for a while."""
    _received_signals.append((signum, time.monotonic()))
    first_time = _received_signals[0][1]
    if not _cleaning_up and time.monotonic() - first_time > STUCK_AFTER_S:
        raise KeyboardInterrupt(f'repeated shutdown signal ({signal.Signals(signum).name})')


def _program_name() -> str:
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else 'node'
    return name[:-3] if name.endswith('.py') else name


def run_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """
    Run one node until shutdown and return the process exit status.

    Parameters
    ----------
    node_factory
        Builds the node (usually the node class); it runs after ``rclpy.init``. A
        ``ValueError`` (or rclpy ``ParameterException``) from it means an invalid parameter.
    args
        Command-line arguments for ``rclpy.init`` (None: ``sys.argv``).

    Returns
    -------
    int
        0 after a normal shutdown (SIGINT, SIGTERM, or ``rclpy.shutdown``), the code of a
        ``SystemExit`` raised by a callback, the node's ``exit_code`` attribute if it set one,
        or ``EXIT_INVALID_PARAMETER`` when the node refused its parameters.

    """
    global _cleaning_up
    prog = _program_name()
    _cleaning_up = False
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, _request_stop)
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
        exit_code = getattr(node, 'exit_code', None)
        if isinstance(exit_code, int) and status == 0:
            status = exit_code
        return status
    finally:
        _cleaning_up = True
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
