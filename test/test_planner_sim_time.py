"""
The planner node under ``use_sim_time`` with no ``/clock``, or one that stops, over DDS.

Timers on the ROS clock never fire while sim time stands still; the planner must not go
silent then but publish zero velocity and say why (its steady-clock watchdog), and plan
again as soon as ``/clock`` advances. The test node publishes ``/clock`` itself.
"""

from __future__ import annotations

import threading
import time

import pytest
from test_node_robustness import ParameterClient
from test_planner_node import FakeWorld


pytestmark = pytest.mark.ros

NO_CLOCK = r'zero velocity: use_sim_time is true and no /clock has arrived'
CLOCK_STOPPED = r'zero velocity: use_sim_time is true and /clock stopped at \d+\.\d+ s'


class SimClock:
    """Publishes /clock at 100 Hz while running, sim time following the wall clock."""

    def __init__(self, ros) -> None:
        from rosgraph_msgs.msg import Clock
        self.ros, self.msg_type = ros, Clock
        self.pub = ros.node.create_publisher(Clock, '/clock', 10)
        self.running = threading.Event()
        ros.node.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        if self.running.is_set():
            msg = self.msg_type()
            msg.clock = self.ros.node.get_clock().now().to_msg()
            self.pub.publish(msg)


def zero_commands_since(world, t0: float) -> bool:
    """Whether at least five commands came since t0, all of them zero."""
    cmds = world.commands_since(t0)
    return len(cmds) >= 5 and all(v == 0.0 and w == 0.0 for _, v, w in cmds)


def moving_since(world, t0: float) -> bool:
    return any(v > 0 for _, v, _ in world.commands_since(t0))


def test_with_sim_time_and_no_clock_the_planner_holds_the_robot_until_clock_advances(
        start_node, ros_node):
    planner = start_node('planner', '-p', 'use_sim_time:=true')
    world = FakeWorld(ros_node)
    clock = SimClock(ros_node)
    world.wait_for_planner(planner)
    world.send_goal()
    t0 = time.monotonic()
    ros_node.wait_for(lambda: zero_commands_since(world, t0), 10,
                      f'zero commands without /clock:\n{planner.output()}')
    planner.wait_for_output(NO_CLOCK, 5)
    world.wait_for_diag(lambda d: 'no /clock' in d['reason'] and
                        d['mode'] == 'waiting_for_input', 5, 'the reason in /diagnostics')

    clock.running.set()
    t1 = time.monotonic()
    ros_node.wait_for(lambda: moving_since(world, t1), 20,
                      f'planning once /clock advances:\n{planner.output()}')

    clock.running.clear()                  # the simulation paused
    t2 = time.monotonic()
    ros_node.wait_for(lambda: zero_commands_since(world, t2 + 1.5), 10,
                      f'zero commands once /clock stops:\n{planner.output()}')
    planner.wait_for_output(CLOCK_STOPPED, 5)
    assert planner.running, planner.output()


def test_use_sim_time_set_at_run_time_without_a_clock_holds_the_robot_and_says_why(
        start_node, ros_node):
    planner = start_node('planner')
    world = FakeWorld(ros_node)
    clock = SimClock(ros_node)
    world.wait_for_planner(planner)
    world.send_goal()
    ros_node.wait_for(lambda: moving_since(world, 0.0), 20,
                      f'a moving command:\n{planner.output()}')

    (result,) = ParameterClient(ros_node).set_parameters(use_sim_time=True)
    assert result.successful, result.reason
    t0 = time.monotonic()
    ros_node.wait_for(lambda: zero_commands_since(world, t0 + 1.5), 10,
                      f'zero commands once sim time is on:\n{planner.output()}')
    planner.wait_for_output(NO_CLOCK, 5)

    clock.running.set()
    t1 = time.monotonic()
    ros_node.wait_for(lambda: moving_since(world, t1), 20,
                      f'planning once /clock advances:\n{planner.output()}')
    assert planner.running, planner.output()
