"""
ROS 2 managed (lifecycle) node ``planner``: the planner node for Nav2-style bring-up.

The same planner as ``legible_nav.nodes.planner`` (its logic is ``PlannerCore``; nothing is
copied), as an ``rclpy.lifecycle.LifecycleNode`` named ``planner`` with the standard
``planner/change_state``, ``planner/get_state`` (and available states / transitions)
services, driven by a lifecycle manager or ``ros2 lifecycle set``:

- unconfigured: nothing but the lifecycle services;
- configure: declares and validates every parameter (the first time; a bad one fails the
  transition, and every later configure, with the reason: the node stays unconfigured until
  restarted with good values), makes the planner and the subscriptions; inputs are stored,
  nothing is published (lifecycle publishers);
- activate: planning and publishing start (``cmd_vel``, ``local_plan``, ...);
- deactivate: one zero ``cmd_vel``, then silence (the inputs are still stored);
- cleanup / shutdown: the timers, subscriptions, publishers and the planner are released;
  the parameters (and changes made to them) stay for the next configure.

Nav2's lifecycle manager also expects a bond from each node it manages; this node has none
(there is no Python bond library in the wheels), so give the manager ``bond_timeout: 0.0``.
"""

from __future__ import annotations

from typing import Any

from legible_nav.nodes.common import run_node
from legible_nav.nodes.planner import NODE_NAME, PlannerCore
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn


class LifecyclePlannerNode(PlannerCore, LifecycleNode):
    """The managed planner node; it starts unconfigured."""

    active = False

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.declared = False
        self.parameter_error = ''
        self.configured = False
        self.policy = None

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters, make the planner and the subscriptions."""
        if self.parameter_error:
            # the overrides cannot change without a restart: a retry fails the same way
            self.get_logger().error(f'configure failed: invalid parameter: '
                                    f'{self.parameter_error}')
            return TransitionCallbackReturn.FAILURE
        try:
            if not self.declared:
                self.declared = True
                try:
                    self.declare_and_validate()
                except ValueError as err:
                    self.parameter_error = str(err)
                    raise
            self.open_interfaces(self.create_lifecycle_publisher)
        except ValueError as err:
            self.get_logger().error(f'configure failed: invalid parameter: {err}')
            return TransitionCallbackReturn.FAILURE
        self.configured = True
        self.log_started()
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the publishers, start planning."""
        result = super().on_activate(state)
        self.start_timers()
        self.get_logger().info('active: planning')
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop planning; one zero command goes out before the publishers are disabled."""
        self.stop_timers()
        self.publish_zero_command()
        self.get_logger().info('inactive: one zero command sent, planning stopped')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything configure made."""
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything (from any primary state)."""
        if self.active:
            self.stop_timers()
            self.publish_zero_command()
        self._release()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything; the node is then unconfigured."""
        self._release()
        return super().on_error(state)

    def _release(self) -> None:
        if self.configured:
            self.close_interfaces(self.destroy_lifecycle_publisher)
            self.configured = False
            self.get_logger().info('released the planner, its subscriptions and publishers')


def main(args: list[str] | None = None) -> int:
    """Console entry point ``planner_lifecycle``."""
    return run_node(LifecyclePlannerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
