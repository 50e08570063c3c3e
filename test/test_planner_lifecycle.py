"""
The managed (lifecycle) planner over DDS: its standard lifecycle services drive it.

The node runs as its own process (``legible_nav.nodes.planner_lifecycle``); the test's rclpy
node calls ``/planner/change_state`` and ``/planner/get_state`` with the lifecycle_msgs
service types, as a Nav2 lifecycle manager or ``ros2 lifecycle set`` does, and feeds it
odometry, a human and a goal (``FakeWorld``).
"""

from __future__ import annotations

import time

import pytest
from test_planner_node import FakeWorld


pytestmark = pytest.mark.ros

MODULE = 'legible_nav.nodes.planner_lifecycle'


class Lifecycle:
    """The lifecycle services of /planner, called from the test node."""

    def __init__(self, ros) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState
        self.ros = ros
        self.change = ros.node.create_client(ChangeState, '/planner/change_state')
        self.get = ros.node.create_client(GetState, '/planner/get_state')
        for client in (self.change, self.get):
            assert client.wait_for_service(timeout_sec=30), client.srv_name

    def _call(self, client, request):
        future = client.call_async(request)
        self.ros.wait_for(future.done, 30, f'{client.srv_name} to answer')
        return future.result()

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState
        return self._call(self.get, GetState.Request()).current_state.label

    def transition(self, transition_id: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self._call(self.change, request).success


def test_the_managed_planner_publishes_only_while_active_and_stops_with_a_zero_command(
        start_node, ros_node):
    from lifecycle_msgs.msg import Transition

    planner = start_node('planner_lifecycle', module=MODULE)
    world = FakeWorld(ros_node)
    lifecycle = Lifecycle(ros_node)
    assert lifecycle.state() == 'unconfigured'
    assert ros_node.node.count_subscribers('/odom') == 0       # nothing made yet

    assert lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == 'inactive'
    ros_node.wait_for(lambda: ros_node.node.count_subscribers('/odom') > 0 and
                      world.goal_pub.get_subscription_count() > 0, 20, 'the subscriptions')
    world.send_goal()
    time.sleep(1.5)                        # ten planning periods: inactive, nothing goes out
    assert world.commands == [] and world.plans == [] and world.diagnostics == []

    assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == 'active'
    # the goal sent while inactive was kept: it moves at once
    ros_node.wait_for(lambda: any(v > 0 for _, v, _ in world.commands), 20,
                      f'moving commands once active:\n{planner.output()}')
    ros_node.wait_for(lambda: world.plans and world.diagnostics, 5, 'local_plan, diagnostics')

    # from before the request: the zero command goes out inside the transition, and on a
    # loaded machine it can arrive well before the transition's answer
    t_off = time.monotonic()
    assert lifecycle.transition(Transition.TRANSITION_DEACTIVATE)
    assert lifecycle.state() == 'inactive'
    ros_node.wait_for(lambda: world.commands[-1][1:] == (0.0, 0.0), 5, 'a zero command')
    n_commands = len(world.commands)
    time.sleep(1.5)
    assert len(world.commands) == n_commands, 'commands after deactivate'
    # exactly one zero command after the last moving one, then silence
    after = [c[1:] for c in world.commands_since(t_off)]
    moving = [k for k, c in enumerate(after) if c != (0.0, 0.0)]
    assert after[moving[-1] + 1 if moving else 0:] == [(0.0, 0.0)], after

    assert lifecycle.transition(Transition.TRANSITION_CLEANUP)
    assert lifecycle.state() == 'unconfigured'
    ros_node.wait_for(lambda: ros_node.node.count_subscribers('/odom') == 0 and
                      ros_node.node.count_publishers('/cmd_vel') == 0, 10,
                      'the subscriptions and publishers released')

    # configured again, it plans again: parameters and a new planner
    assert lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    world.send_goal()
    t_again = time.monotonic()
    ros_node.wait_for(lambda: any(v > 0 for _, v, _ in world.commands_since(t_again)), 20,
                      f'moving after a second configure:\n{planner.output()}')

    assert lifecycle.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert lifecycle.state() == 'finalized'
    ros_node.wait_for(lambda: ros_node.node.count_publishers('/cmd_vel') == 0, 10,
                      'everything released at shutdown')
    assert world.commands[-1][1:] == (0.0, 0.0)        # shut down from active: stopped
    assert planner.running, planner.output()
    assert planner.stop() == 0, planner.output()
    assert 'Traceback' not in planner.output(), planner.output()


def test_a_bad_parameter_fails_configure_with_the_reason_and_the_node_stays_unconfigured(
        start_node, ros_node):
    from lifecycle_msgs.msg import Transition

    planner = start_node('planner_lifecycle', '-p', 'ego.markup:=3.0', module=MODULE)
    lifecycle = Lifecycle(ros_node)
    assert not lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == 'unconfigured'
    planner.wait_for_output(r'configure failed: invalid parameter: parameter ego\.markup = '
                            r'3\.0 is outside the allowed range', 5)
    assert not lifecycle.transition(Transition.TRANSITION_CONFIGURE)     # the same again
    assert ros_node.node.count_publishers('/cmd_vel') == 0
    assert planner.running, planner.output()
