"""The planner node alone, as a separate process over DDS, fed by a test publisher."""

import math
from pathlib import Path
import threading
import time

import pytest


pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
PLANNER_YAML = str(REPO / 'config' / 'planner.yaml')
ROBOT = [0.0, 0.0, 0.0, 0.5]           # moving at 0.5 m/s toward the goal
HUMAN = [6.0, 0.2, math.pi, 0.8]
GOAL = [10.0, 0.0, 0.0]


class FakeWorld:
    """Publishes odometry and a human track at 20 Hz, and a goal, like a robot stack."""

    def __init__(self, ros) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
        from nav_msgs.msg import Odometry
        from nav_msgs.msg import Path as PathMsg
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.ros = ros
        node = ros.node
        self.node = node
        self.odom_frame = 'odom'
        self.publish_odom = True
        self.publish_human = True
        self.lock = threading.Lock()
        self.commands: list[tuple[float, float, float]] = []   # (monotonic s, v, omega)
        self.plans: list = []
        self.predictions: list = []
        self.diagnostics: list[dict[str, str]] = []
        self.odom_pub = node.create_publisher(Odometry, 'odom', 10)
        self.pose_pub = node.create_publisher(PoseStamped, 'human/pose', 10)
        self.twist_pub = node.create_publisher(TwistStamped, 'human/twist', 10)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.goal_pub = node.create_publisher(PoseStamped, 'goal_pose', latched)
        node.create_subscription(Twist, 'cmd_vel', self._on_cmd, 10)
        node.create_subscription(PathMsg, 'plan', self.plans.append, 10)
        node.create_subscription(PathMsg, 'human/predicted_path', self.predictions.append, 10)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        node.create_timer(0.05, self._tick)

    def _on_cmd(self, msg) -> None:
        with self.lock:
            self.commands.append((time.monotonic(), msg.linear.x, msg.angular.z))

    def _on_diag(self, msg) -> None:
        from legible_nav.nodes.conversions import diagnostic_values
        for status in msg.status:
            if status.name.endswith('legible_nav planner'):
                self.diagnostics.append(diagnostic_values(status))

    def _tick(self) -> None:
        from legible_nav.nodes import conversions as conv
        stamp = self.node.get_clock().now().to_msg()
        if self.publish_odom:
            self.odom_pub.publish(conv.state_to_odometry(ROBOT, stamp, self.odom_frame,
                                                         'base_link'))
        if self.publish_human:
            self.pose_pub.publish(conv.state_to_pose(HUMAN, stamp, 'odom'))
            self.twist_pub.publish(conv.state_to_twist(HUMAN, stamp, 'human/base_link'))

    def send_goal(self) -> None:
        from legible_nav.nodes import conversions as conv
        self.goal_pub.publish(conv.goal_to_pose(GOAL, self.node.get_clock().now().to_msg(),
                                                'odom'))

    def commands_since(self, t0: float) -> list[tuple[float, float, float]]:
        with self.lock:
            return [c for c in self.commands if c[0] >= t0]

    def wait_for_diag(self, condition, timeout: float, what: str) -> dict[str, str]:
        self.ros.wait_for(lambda: any(condition(d) for d in list(self.diagnostics)),
                          timeout, what)
        return next(d for d in reversed(list(self.diagnostics)) if condition(d))

    def wait_for_planner(self, planner) -> None:
        self.ros.wait_for(lambda: self.odom_pub.get_subscription_count() > 0 and
                          self.node.count_publishers('/cmd_vel') > 0, 30,
                          f'the planner to start:\n{planner.output()}')


def test_planner_publishes_bounded_commands_at_its_rate(start_node, ros_node):
    planner = start_node('planner', '--params-file', PLANNER_YAML,
                         '-p', 'cmd_vel_stamped:=false')
    world = FakeWorld(ros_node)
    world.wait_for_planner(planner)
    world.send_goal()
    ros_node.wait_for(lambda: any(v > 0 for _, v, _ in world.commands), 20,
                      f'a moving command:\n{planner.output()}')
    t0 = time.monotonic()
    time.sleep(3.0)
    cmds = world.commands_since(t0)
    rate = (len(cmds) - 1) / (cmds[-1][0] - cmds[0][0])
    assert 9.0 <= rate <= 11.0, f'{rate:.2f} Hz\n{planner.output()}'
    dv = 1.5 * 0.1 + 1e-9                      # accel_max * dt from the speed it measured
    for _, v, omega in cmds:
        assert 0.0 <= v <= 1.5 and abs(omega) <= 1.0
        assert abs(v - ROBOT[3]) <= dv
    plan = world.plans[-1]
    assert plan.header.frame_id == 'odom' and len(plan.poses) == 26
    assert plan.poses[0].pose.position.x == 0.0
    assert len(world.predictions[-1].poses) == 26
    diag = world.wait_for_diag(lambda d: d.get('mode') == 'planning', 5, 'diagnostics')
    assert int(diag['plans']) > 10 and diag['humans_modelled'] == 'human'
    assert float(diag['planning_ms_max']) > 0
    assert planner.running


def test_planner_stops_without_goal_or_fresh_odometry_and_ages_human_tracks(start_node,
                                                                            ros_node):
    planner = start_node('planner', '-p', 'odom_timeout:=0.5', '-p', 'human_timeout:=0.5',
                         '-p', 'human_drop_timeout:=2.5')
    world = FakeWorld(ros_node)
    world.wait_for_planner(planner)
    ros_node.wait_for(lambda: len(world.commands) >= 5, 10, 'commands without a goal')
    assert all(v == 0.0 and w == 0.0 for _, v, w in world.commands)
    diag = world.wait_for_diag(lambda d: 'no goal' in d['reason'], 5, 'no-goal diagnostics')
    assert diag['mode'] == 'waiting_for_input'

    world.send_goal()
    ros_node.wait_for(lambda: any(v > 0 for _, v, _ in world.commands), 20,
                      f'a moving command once the goal is known:\n{planner.output()}')
    world.wait_for_diag(lambda d: d.get('humans_modelled') == 'human', 5, 'the human modelled')

    world.publish_human = False            # the track ages: constant velocity, then dropped
    world.wait_for_diag(lambda d: d.get('agents_constant_velocity') == 'human' and
                        d.get('humans_modelled') == '', 5, 'the stale human as peripheral')
    world.wait_for_diag(lambda d: d.get('agents_constant_velocity') == '' and
                        d.get('humans_modelled') == '' and d['mode'] == 'planning', 8,
                        'the stale human dropped')

    world.publish_odom = False
    t_stop = time.monotonic()
    ros_node.wait_for(lambda: world.commands_since(t_stop + 1.2), 5, 'commands go on')
    late = world.commands_since(t_stop + 0.7)      # odom_timeout 0.5 s + one period + slack
    assert len(late) >= 3 and all(v == 0.0 and w == 0.0 for _, v, w in late), late
    planner.wait_for_output(r'zero velocity: odometry is \d+\.\d+ s old', 5)
    assert planner.running


def test_planner_rejects_nan_and_wrong_frame_inputs_and_keeps_running(start_node, ros_node):
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv

    planner = start_node('planner')
    world = FakeWorld(ros_node)
    world.wait_for_planner(planner)
    world.send_goal()
    ros_node.wait_for(lambda: any(v > 0 for _, v, _ in world.commands), 20, 'moving')
    stamp = ros_node.node.get_clock().now().to_msg()
    bad_pose = conv.state_to_pose([float('nan'), 0.0, 0.0, 0.0], stamp, 'odom')
    world.pose_pub.publish(bad_pose)
    bad_goal = PoseStamped()
    bad_goal.header.frame_id = 'odom'
    bad_goal.pose.position.x = float('inf')
    world.goal_pub.publish(bad_goal)
    world.odom_frame = 'map'                 # every odometry message now in a wrong frame
    planner.wait_for_output(r'human/pose: pose position is not finite', 10)
    planner.wait_for_output(r'goal_pose: goal position is not finite', 10)
    planner.wait_for_output(r"odom: odometry is in frame 'map', expected 'odom'", 10)
    # Nothing bad reached the solver: the commands stay finite; with no valid odometry left
    # the planner stops the robot.
    t0 = time.monotonic()
    ros_node.wait_for(lambda: any(v == 0.0 for t, v, _ in world.commands if t > t0 + 0.6),
                      5, 'zero velocity once only wrong-frame odometry arrives')
    assert all(math.isfinite(v) and math.isfinite(w) for _, v, w in world.commands)
    world.odom_frame = 'odom'
    t1 = time.monotonic()
    ros_node.wait_for(lambda: any(v > 0 for t, v, _ in world.commands if t > t1), 10,
                      'planning again on valid input')
    world.wait_for_diag(lambda d: int(d.get('rejected_inputs', 0)) >= 3 and
                        d['mode'] == 'planning', 5, 'planning, the rejected inputs counted')
    assert planner.running, planner.output()


@pytest.mark.parametrize('args, expected', [
    (['-p', 'ego.markup:=3.0'], r'parameter ego\.markup = 3\.0 is outside the allowed range '
                                r'\[0\.5, 2\]'),
    (['-p', 'rate_hz:=0.0'], r'parameter rate_hz = 0\.0 is outside the allowed range'),
    (['-p', 'method:=fastest'], r"parameter method = 'fastest' is not allowed"),
    (['-p', 'ibr_rounds:=2.5'], r'parameter ibr_rounds = 2\.5 has the wrong type'),
])
def test_planner_exits_non_zero_naming_an_invalid_parameter(start_node, args, expected):
    planner = start_node('planner', *args)
    status = planner.wait(30)
    assert status == 2, planner.output()
    planner.wait_for_output(expected, 1)
