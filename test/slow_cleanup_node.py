"""
A node whose clean-up takes SLOW_CLEANUP_S, run by the nodes' own ``run_node``.

For test_shutdown_signals: signals that arrive while a node is still cleaning up. Run as
``python -m slow_cleanup_node`` with test/ on PYTHONPATH.
"""

import time

from legible_nav.nodes.common import run_node
from rclpy.node import Node


SLOW_CLEANUP_S = 1.5


class SlowCleanupNode(Node):
    """Logs when its clean-up starts and when it is done."""

    def __init__(self) -> None:
        super().__init__('slow_cleanup')
        self.get_logger().info('spinning')

    def destroy_node(self) -> None:
        """Take SLOW_CLEANUP_S, as a recorder closing a large bag might."""
        self.get_logger().info('cleaning up')
        end = time.monotonic() + SLOW_CLEANUP_S
        while time.monotonic() < end:
            time.sleep(0.01)
        self.get_logger().info('clean-up done')
        super().destroy_node()


if __name__ == '__main__':
    raise SystemExit(run_node(SlowCleanupNode))
