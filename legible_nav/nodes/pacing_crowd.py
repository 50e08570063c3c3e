"""
A stand-in robot base and people tracker: a crowd that paces across the robot's path.

For soak runs and tests of the planner node as a robot stack sees it (real time, people
found under ``people_namespace``), independent of the simulator's crowd models, which make
room. Run as ``python -m legible_nav.nodes.pacing_crowd --ros-args -p people:=20``.

- **Base.** Integrates the latest ``cmd_vel`` (TwistStamped) as a unicycle at ``rate_hz``
  and publishes ``odom``; a command older than ``cmd_timeout`` counts as zero (a base's own
  timeout). The robot's goal (``goal_pose``) alternates between [0, 0] and [``length``, 0]
  whenever the robot is within ``goal_switch`` of it, so the run never ends.
- **People.** ``people`` of them pace across the path on ``lanes`` lines, spread along it
  between ``1`` and ``length - 1`` m (the people taking the lanes in turn; ``lanes: 0``:
  a line each), between y = -``half_width`` and +``half_width`` at 0.8-1.2 m/s, turning
  only at the ends: they never yield. Five lanes over the 12 m path are 2.5 m apart, so
  between two lanes there is room to wait 1.25 m from both, farther than the command
  guard's ``stop_radius``: the crowd is passable (wait beside a lane, cross it in a gap).
  A line each, 20 lines are 0.53 m apart: no point among them is 0.5 m from every line,
  so whatever the robot does, someone walks into it. Each publishes
  ``<people_namespace>/p<i>/pose`` and ``.../twist`` (body frame).
- **Closest approach.** Every tick the distance between the robot's centre and each
  person's is measured; a line ``closest approach X m`` is printed every ``report_s``,
  saying who came closest since the start, where, when and how old the robot's command was
  then, and ``report_file`` (if set) gets a JSON summary at the end.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from geometry_msgs.msg import PoseStamped, TwistStamped
from legible_nav.nodes import conversions as conv
from legible_nav.nodes.common import run_node
from legible_nav.nodes.node_tools import declare, quiet_after_shutdown
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data


def lane_positions(n: int, lanes: int, length: float) -> np.ndarray:
    """Return the x (n,) of n people on ``lanes`` lines from 1 to length - 1 m, in turn."""
    if not n:
        return np.zeros(0)
    lines = np.linspace(1.0, length - 1.0, min(lanes, n) if lanes else n)
    return lines[np.arange(n) % len(lines)]


class PacingCrowd(Node):
    """The base, the people and the closest-approach record."""

    def __init__(self) -> None:
        super().__init__('pacing_crowd')
        self.n_people = declare(self, 'people', 20, 'how many people pace', low=0, high=200)
        self.length = declare(self, 'length', 12.0, "the robot's path length (m)",
                              low=2.0, high=100.0)
        lanes = declare(self, 'lanes', 5, 'lines the people pace on, spread along the path '
                        '(0 = one each)', low=0, high=200)
        self.half_width = declare(self, 'half_width', 3.0, 'people pace between y = -this '
                                  'and +this (m)', low=0.5, high=50.0)
        self.rate_hz = declare(self, 'rate_hz', 20.0, 'base and tracker rate (Hz)',
                               low=1.0, high=100.0)
        self.cmd_timeout = declare(self, 'cmd_timeout', 0.5, 'a command older than this '
                                   '(s) counts as zero', low=0.0, high=10.0)
        self.goal_switch = declare(self, 'goal_switch', 0.5, 'the goal switches to the '
                                   'other end within this (m)', low=0.0, high=10.0)
        namespace = declare(self, 'people_namespace', 'people', 'namespace of the people')
        self.report_s = declare(self, 'report_s', 5.0, 'print the closest approach every '
                                'this (s)', low=0.1, high=3600.0)
        self.report_file = declare(self, 'report_file', '', "JSON summary at the end ('' = "
                                   'none)')
        rng = np.random.default_rng(declare(self, 'seed', 0, 'random seed', low=0,
                                            high=2**31))
        n = self.n_people
        self.x = lane_positions(n, lanes, self.length)
        self.y = rng.uniform(-self.half_width, self.half_width, n)
        self.vy = rng.uniform(0.8, 1.2, n) * rng.choice([-1.0, 1.0], n)
        self.robot = np.zeros(4)               # x, y, yaw, v
        self.command = (0.0, 0.0)
        self.command_ns = 0
        self.goals = [np.array([self.length, 0.0, 0.0]), np.array([0.0, 0.0, math.pi])]
        self.goal_index = 0
        self.closest = math.inf
        self.closest_in_period = math.inf
        self.at_closest: dict[str, Any] = {}
        self.ticks = 0
        self.odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.goal_pub = self.create_publisher(PoseStamped, 'goal_pose', 10)
        ns = namespace.rstrip('/')
        self.pose_pubs = [self.create_publisher(PoseStamped, f'{ns}/p{i}/pose',
                                                qos_profile_sensor_data) for i in range(n)]
        self.twist_pubs = [self.create_publisher(TwistStamped, f'{ns}/p{i}/twist',
                                                 qos_profile_sensor_data) for i in range(n)]
        self.create_subscription(TwistStamped, 'cmd_vel', self._on_cmd, 10)
        self.create_timer(1.0 / self.rate_hz, self._tick)
        self.create_timer(1.0, self._publish_goal)
        self.create_timer(self.report_s, self._report)
        self.get_logger().info(f'{n} people pacing across a {self.length:g} m path on '
                               f'{len(set(self.x.tolist()))} lines')

    def _on_cmd(self, msg: TwistStamped) -> None:
        self.command = (float(msg.twist.linear.x), float(msg.twist.angular.z))
        self.command_ns = self.get_clock().now().nanoseconds

    @quiet_after_shutdown
    def _publish_goal(self) -> None:
        stamp = self.get_clock().now().to_msg()
        self.goal_pub.publish(conv.goal_to_pose(self.goals[self.goal_index], stamp, 'odom'))

    @quiet_after_shutdown
    def _tick(self) -> None:
        dt = 1.0 / self.rate_hz
        now = self.get_clock().now()
        fresh = (now.nanoseconds - self.command_ns) / 1e9 <= self.cmd_timeout
        v, omega = self.command if fresh else (0.0, 0.0)
        x, y, yaw, _ = self.robot
        self.robot = np.array([x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt,
                               yaw + omega * dt, v])
        self.y += self.vy * dt
        turn = np.abs(self.y) > self.half_width          # only at the ends: never yield
        self.vy[turn] = -np.sign(self.y[turn]) * np.abs(self.vy[turn])
        self.ticks += 1
        if self.n_people:
            distance = np.hypot(self.x - self.robot[0], self.y - self.robot[1])
            i = int(np.argmin(distance))
            d = float(distance[i])
            if d < self.closest:
                # who closed in: the person's speed towards the robot (> 0: walking at it;
                # its velocity along the unit vector from it to the robot), and the robot's
                towards = self.vy[i] * (self.robot[1] - self.y[i]) / max(d, 1e-9)
                self.at_closest = {'robot_speed': v, 'person_speed_towards_robot':
                                   float(towards), 'person': f'p{i}',
                                   'robot_xy': [float(c) for c in self.robot[:2]],
                                   'time_s': self.ticks / self.rate_hz,
                                   'command_age_s': (now.nanoseconds - self.command_ns) / 1e9}
            self.closest = min(self.closest, d)
            self.closest_in_period = min(self.closest_in_period, d)
        if np.hypot(*(self.robot[:2] - self.goals[self.goal_index][:2])) < self.goal_switch:
            self.goal_index = 1 - self.goal_index
            self._publish_goal()
        stamp = now.to_msg()
        self.odom_pub.publish(conv.state_to_odometry(self.robot, stamp, 'odom', 'base_link'))
        for i in range(self.n_people):
            state = [self.x[i], self.y[i], math.copysign(math.pi / 2, self.vy[i]),
                     abs(self.vy[i])]
            self.pose_pubs[i].publish(conv.state_to_pose(state, stamp, 'odom'))
            self.twist_pubs[i].publish(conv.state_to_twist(state, stamp, f'p{i}/base_link'))

    def summary(self) -> dict[str, Any]:
        """Return the run's closest approach and how far the robot went."""
        return {'people': self.n_people, 'ticks': self.ticks,
                'closest_approach_m': self.closest if math.isfinite(self.closest) else None,
                'at_closest': self.at_closest}

    def _report(self) -> None:
        at = self.at_closest
        where = (f" ({at['person']} at {at['person_speed_towards_robot']:+.2f} m/s towards the "
                 f"robot at {at['robot_speed']:.2f} m/s, ({at['robot_xy'][0]:.2f}, "
                 f"{at['robot_xy'][1]:.2f}), {at['time_s']:.1f} s in, its command "
                 f"{at['command_age_s']:.2f} s old)" if at else '')
        print(f'closest approach {self.closest_in_period:.3f} m in the last '
              f'{self.report_s:g} s, {self.closest:.3f} m since the start{where}', flush=True)
        self.closest_in_period = math.inf

    def destroy_node(self) -> None:
        """Write the summary, then destroy the node."""
        if self.report_file:
            Path(self.report_file).write_text(json.dumps(self.summary()) + '\n')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point (``python -m legible_nav.nodes.pacing_crowd``)."""
    return run_node(PacingCrowd, args)


if __name__ == '__main__':
    raise SystemExit(main())
