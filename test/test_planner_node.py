"""
The planner node alone: a separate process over DDS fed by a test publisher, and in process.

In process (``in_process_planner``), the node is not spun: the test sets its latest inputs
and calls its command path, ``plan_and_publish``, as its timer would.
"""

import math
from pathlib import Path
import re
import threading
import time

from legible_nav.core.datatypes import PlanResult
from legible_nav.nodes.tracks import PlanarVelocity
import numpy as np
import pytest
from ros_harness import in_process_planner, robot_stack_publishers


pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
PLANNER_YAML = str(REPO / 'config' / 'planner.yaml')
ROBOT = [0.0, 0.0, 0.0, 0.5]           # moving at 0.5 m/s toward the goal
HUMAN = [6.0, 0.2, math.pi, 0.8]
GOAL = [10.0, 0.0, 0.0]
S = 1_000_000_000                      # ns per s


def feed(node, robot, goal, agents=None) -> int:
    """
    Give the node odometry, a goal and agents' tracks as they arrived ``age`` s ago.

    agents: {id: ([x, y, yaw, v], age)}. Returns the stamp (ns) to plan for.
    """
    now = node.get_clock().now().nanoseconds
    node.inputs.set_odometry(np.array(robot, float), now, now)
    node.inputs.goal = np.array(goal, float)
    for name, (state, age) in (agents or {}).items():
        node.inputs.set_pose(name, tuple(float(c) for c in state[:3]), now,
                             now - int(age * S))
        node.inputs.set_velocity(name, PlanarVelocity(float(state[3]), 0.0, False), now)
    return now


class FixedAnswer:
    """A policy that answers (v, omega) whatever it sees, and keeps what it saw."""

    def __init__(self, v: float, omega: float) -> None:
        self.v, self.omega = v, omega
        self.seen = []

    def reset(self) -> None:
        """Nothing to forget."""

    def plan(self, obs) -> PlanResult:
        """Answer the fixed command, with the robot standing as its plan."""
        self.seen.append(obs)
        return PlanResult(control=np.array([self.omega, 0.0]),
                          robot_states=np.tile(obs.robot_state, (26, 1)),
                          robot_controls=np.zeros((25, 2)), speed_command=self.v)


def command_of(msg) -> tuple[float, float]:
    """(v, omega) of a Twist or TwistStamped."""
    twist = getattr(msg, 'twist', msg)
    return twist.linear.x, twist.angular.z


class FakeWorld:
    """Publishes odometry and a human track at 20 Hz, and a goal, like a robot stack."""

    def __init__(self, ros, stamped: bool = True) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist, TwistStamped
        from nav_msgs.msg import Path as PathMsg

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
        self.odom_pub, self.pose_pub, self.twist_pub, self.goal_pub = \
            robot_stack_publishers(node)
        # the planner's default cmd_vel is TwistStamped (cmd_vel_stamped)
        node.create_subscription(TwistStamped if stamped else Twist, 'cmd_vel', self._on_cmd,
                                 10)
        node.create_subscription(PathMsg, 'local_plan', self.plans.append, 10)
        node.create_subscription(PathMsg, 'human/predicted_path', self.predictions.append, 10)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        node.create_timer(0.05, self._tick)

    def _on_cmd(self, msg) -> None:
        with self.lock:
            self.commands.append((time.monotonic(), *command_of(msg)))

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
        # the planner's goal subscription is volatile: it gets only what comes once matched
        self.ros.wait_for(lambda: self.goal_pub.get_subscription_count() > 0, 20,
                          'the planner to subscribe goal_pose')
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
    # A longer odom_timeout: a pause of this test process's publishing thread under load
    # (once in a CI run: a zero command, odometry over 0.5 s old) is not what this test is
    # about; test_planner_stops_without_goal_or_fresh_odometry_... pins the timeout.
    planner = start_node('planner', '--params-file', PLANNER_YAML,
                         '-p', 'cmd_vel_stamped:=false', '-p', 'odom_timeout:=2.0')
    world = FakeWorld(ros_node, stamped=False)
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
    # the plan starts where the robot will be when its command takes effect, at 0.5 m/s
    # straight ahead: the odometry's age (20 Hz, 0.05 s of delivery under load) and a
    # planning time (at most a period) on
    start = plan.poses[0].pose.position
    assert 0.0 < start.x <= ROBOT[3] * (0.05 + 0.1 + 0.05) and abs(start.y) < 1e-3
    assert len(world.predictions[-1].poses) == 26
    diag = world.wait_for_diag(lambda d: d.get('mode') == 'planning', 5, 'diagnostics')
    assert int(diag['plans']) > 10 and diag['humans_modelled'] == 'human'
    assert float(diag['planning_ms_max']) > 0
    assert planner.running


def test_planner_stops_without_goal_or_fresh_odometry_and_ages_human_tracks(start_node,
                                                                            ros_node):
    planner = start_node('planner', '-p', 'odom_timeout:=0.5', '-p', 'human_timeout:=0.5',
                         '-p', 'human_drop_timeout:=2.5', '-p', 'hold_time:=2.0',
                         '-p', 'careful_speed:=0.3')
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

    # The track ages: constant velocity, held as an obstacle, forgotten with a careful
    # period (the speed capped at careful_speed), then the careful period ends.
    world.publish_human = False
    t_quiet = time.monotonic()
    world.wait_for_diag(lambda d: d.get('agents_constant_velocity') == 'human' and
                        d.get('humans_modelled') == '', 5, 'the stale human as peripheral')
    world.wait_for_diag(lambda d: d.get('agents_held') == 'human' and
                        d.get('agents_constant_velocity') == '' and
                        d.get('humans_modelled') == '' and d['mode'] == 'planning', 8,
                        'the stale human held as an obstacle')
    careful = world.wait_for_diag(lambda d: d.get('careful_period') == 'True', 8,
                                  'the careful period')
    assert careful['agents_careful'] == 'human' and careful['agents_held'] == ''
    world.wait_for_diag(lambda d: d.get('careful_period') == 'False' and
                        int(d.get('commands_careful', 0)) > 0 and
                        d.get('agents_held') == '', 8, 'the careful period over')
    # The planner asks for more than the cap from the measured 0.5 m/s; capped, it is 0.3.
    assert 0.3 in [v for _, v, _ in world.commands_since(t_quiet)]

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
    # tracks are best effort with depth 1: a good pose queued behind the bad one would replace
    # it, so the world holds its own for the few bad ones
    world.publish_human = False
    for _ in range(3):
        world.pose_pub.publish(bad_pose)
        time.sleep(0.1)
    bad_goal = PoseStamped()
    bad_goal.header.frame_id = 'odom'
    bad_goal.pose.position.x = float('inf')
    world.goal_pub.publish(bad_goal)
    world.odom_frame = 'map'                 # every odometry message now in a wrong frame
    planner.wait_for_output(r'human/pose: pose position is not finite', 10)
    world.publish_human = True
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


def test_a_policy_answer_outside_the_limits_is_published_within_them_and_counted(ros_env):
    with in_process_planner(ros_env) as node:
        stamp = feed(node, ROBOT, GOAL)
        published = []
        for v, omega in ((float('nan'), 0.3), (3.0, -2.0), (1.0, 0.2), (-0.5, float('inf'))):
            node.policy = FixedAnswer(v, omega)
            published.append(command_of(node.plan_and_publish(stamp)))
        # NaN: braking from 0.5 m/s at accel_max 1.5 for dt 0.1, straight on
        assert published == [(pytest.approx(0.35), 0.0), (1.5, -1.0), (1.0, 0.2),
                             (pytest.approx(0.35), 0.0)]
        values = node.diagnostic_values()
        assert values['commands_limited'] == 3 and values['commands_careful'] == 0


def test_a_quiet_track_is_held_grown_then_forgotten_while_the_robot_proceeds_carefully(
        ros_env):
    with in_process_planner(ros_env, '-p', 'ego.collision_radius:=1.4',
                            '-p', 'careful_speed:=0.3') as node:
        policy = node.policy = FixedAnswer(1.2, 0.1)
        human = [6.0, 0.2, math.pi, 0.8]

        stamp = feed(node, ROBOT, GOAL, {'human': (human, 5.0)})     # past drop timeout 3 s
        assert command_of(node.plan_and_publish(stamp)) == (1.2, 0.1)
        obs = policy.seen[-1]
        assert len(obs.human_states) == 0 and len(obs.peripheral_states) == 0
        # a person's radius (half the collision radius) grown at 0.2 m/s since human_timeout
        assert obs.obstacles[0] == pytest.approx([6.0, 0.2, 0.7 + 0.2 * 4.0], abs=1e-2)
        values = node.diagnostic_values()
        assert values['agents_held'] == 'human' and values['careful_period'] is False

        stamp = feed(node, ROBOT, GOAL, {'human': (human, 15.0)})    # past drop + hold_time
        assert command_of(node.plan_and_publish(stamp)) == (0.3, 0.1)
        assert policy.seen[-1].obstacles.shape == (0, 3)
        values = node.diagnostic_values()
        assert values['careful_period'] is True and values['agents_careful'] == 'human'
        assert values['agents_held'] == '' and values['commands_careful'] == 1
        assert values['commands_limited'] == 0

        stamp = feed(node, ROBOT, GOAL, {'human': (human, 0.0)})     # heard again
        assert command_of(node.plan_and_publish(stamp)) == (1.2, 0.1)
        # (carried forward at 0.8 m/s over the moments since it was heard)
        assert policy.seen[-1].human_states == pytest.approx(np.array([human]), abs=1e-3)
        values = node.diagnostic_values()
        assert values['careful_period'] is False and values['humans_modelled'] == 'human'


def test_agents_too_far_to_interact_are_reported_by_track_id_with_the_safety_actions(
        ros_env):
    with in_process_planner(ros_env, '-p', 'humans:=[near, far]',
                            '-p', 'peripheral:=[cart]') as node:
        stamp = feed(node, ROBOT, GOAL, {'near': ([6.0, 3.0, math.pi, 0.5], 0.0),
                                         'far': ([300.0, 0.0, math.pi, 0.8], 0.0),
                                         'cart': ([-250.0, 10.0, 0.0, 0.5], 0.0)})
        v, omega = command_of(node.plan_and_publish(stamp))
        values = node.diagnostic_values()
        assert values['mode'] == 'planning', values['reason']
        assert values['humans_modelled'] == 'near'          # far took no part
        assert values['agents_left_out'] == 'far,cart'
        assert 'left out, too far to interact: far, cart' in values['reason'], values['reason']
        assert values['guard'] == 'clear' and values['safety'] == 'clear'
        assert values['guard_brake_steps'] == values['guard_stopped_steps'] == 0
        assert values['guard_kept_steps'] == values['guard_evade_steps'] == 0
        assert 0.0 <= v <= 1.5 and abs(omega) <= 1.0


def test_the_command_guard_braking_for_a_person_closing_in_is_counted_and_names_them(
        ros_env):
    # far is left out: the person the guard brakes for is the planner's second human of
    # the observation (human_1) and the first it plans with
    with in_process_planner(ros_env, '-p', 'humans:=[far, alice]') as node:
        stamp = feed(node, [0.0, 0.0, 0.0, 1.0], GOAL,
                     {'far': ([300.0, 0.0, math.pi, 0.8], 0.0),
                      'alice': ([0.9, 0.0, math.pi, 1.0], 0.0)})
        v, _ = command_of(node.plan_and_publish(stamp))
        values = node.diagnostic_values()
        assert values['guard'] in ('brake', 'stopped'), values['reason']
        assert re.search(r'guard (brake: .* too close to alice|stopped: alice is) ',
                         values['reason']), values['reason']
        assert 'human_' not in values['reason'], values['reason']
        assert values[f"guard_{values['guard']}_steps"] == 1
        assert sum(values[f'guard_{action}_steps']
                   for action in ('brake', 'stopped', 'kept', 'evade')) == 1
        assert v == pytest.approx(1.0 - 1.5 * 0.1)          # braking at accel_max


def test_the_hold_time_growth_and_careful_speed_change_while_the_node_runs(ros_env):
    from rclpy.parameter import Parameter

    with in_process_planner(ros_env, '-p', 'allow_runtime_limit_changes:=true') as node:
        policy = node.policy = FixedAnswer(1.2, 0.0)
        human = [6.0, 0.2, math.pi, 0.8]
        results = node.set_parameters([Parameter('hold_growth', value=0.5),
                                       Parameter('careful_speed', value=0.2)])
        assert all(r.successful for r in results)
        node.plan_and_publish(feed(node, ROBOT, GOAL, {'human': (human, 5.0)}))
        assert policy.seen[-1].obstacles[0, 2] == pytest.approx(0.5 + 0.5 * 4.0, abs=1e-2)
        stamp = feed(node, ROBOT, GOAL, {'human': (human, 15.0)})
        assert command_of(node.plan_and_publish(stamp))[0] == 0.2
        # without a hold, a track past the drop timeout is forgotten at once, no care taken
        assert node.set_parameters([Parameter('hold_time', value=0.0)])[0].successful
        for age in (5.0, 15.0):
            stamp = feed(node, ROBOT, GOAL, {'human': (human, age)})
            assert command_of(node.plan_and_publish(stamp))[0] == 1.2
            assert policy.seen[-1].obstacles.shape == (0, 3)
            assert node.diagnostic_values()['agents_held'] == ''


def test_a_busy_node_takes_the_latest_odometry_and_track_not_the_oldest_queued(ros_env):
    # Samples queued while the node plans: its executor takes one per subscription, the
    # oldest kept; a deeper history left the robot it planned for ticks behind.
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv
    from nav_msgs.msg import Odometry
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    with in_process_planner(ros_env) as node:
        feeder = rclpy.create_node('feeder', context=node.context)
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        try:
            odom = feeder.create_publisher(Odometry, 'odom', 10)
            pose = feeder.create_publisher(PoseStamped, 'human/pose', qos_profile_sensor_data)
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and not (
                    node.count_publishers('odom') and node.count_publishers('human/pose')
                    and odom.get_subscription_count() and pose.get_subscription_count()):
                time.sleep(0.05)
            for k in range(1, 6):      # five ticks while the node is busy
                stamp = Time(sec=k)
                odom.publish(conv.state_to_odometry([0.2 * k, 0.0, 0.0, 1.0], stamp, 'odom',
                                                    'base_link'))
                pose.publish(conv.state_to_pose([5.0, 0.2 * k, math.pi, 1.0], stamp, 'odom'))
            time.sleep(0.5)
            taken = {}
            while time.monotonic() < deadline and len(taken) < 2:
                executor.spin_once(timeout_sec=0.1)
                if 'odom' not in taken and node.inputs.odom_stamp is not None:
                    taken['odom'] = node.inputs.odom_stamp
                if 'pose' not in taken and node.inputs.tracks['human'].pose_stamp is not None:
                    taken['pose'] = node.inputs.tracks['human'].pose_stamp
            assert taken == {'odom': 5 * S, 'pose': 5 * S}
            assert node.inputs.robot_state[0] == pytest.approx(1.0)
        finally:
            executor.remove_node(node)
            executor.shutdown()
            feeder.destroy_node()


def test_one_goal_subscription_takes_volatile_and_latched_goals_with_no_qos_complaint(
        start_node, ros_node):
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv
    from rclpy.event_handler import PublisherEventCallbacks
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    planner = start_node('planner')
    node = ros_node.node
    events = []
    publishers = {}
    for durability in (DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL):
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=durability)
        # as RViz's '2D Goal Pose' (volatile) and a route planner's latched goal
        publishers[durability] = node.create_publisher(
            PoseStamped, 'goal_pose', qos,
            event_callbacks=PublisherEventCallbacks(
                incompatible_qos=lambda event, d=durability: events.append((d, event))))
    ros_node.wait_for(lambda: all(p.get_subscription_count() == 1
                                  for p in publishers.values()), 30,
                      f'both goal publishers matched:\n{planner.output()}')
    goals = {DurabilityPolicy.VOLATILE: GOAL, DurabilityPolicy.TRANSIENT_LOCAL: [8.0, 1.0, 0.0]}
    for durability, goal in goals.items():
        stamp = node.get_clock().now().to_msg()
        publishers[durability].publish(conv.goal_to_pose(goal, stamp, 'odom'))
        planner.wait_for_output(rf'goal \[{goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}\]', 10)
    time.sleep(0.5)
    assert events == []
    assert 'incompatible' not in planner.output().lower(), planner.output()
    assert node.count_subscribers('/goal_pose') == 1       # one subscription, not two


def test_reaching_the_goal_is_logged_once_at_info_not_warned_again(ros_env, capfd):
    from legible_nav.nodes.node_tools import Throttle

    with in_process_planner(ros_env, '-p', 'goal_tolerance:=0.5') as node:
        node.throttle = Throttle(0.0)       # any throttled warning would repeat every step
        for _ in range(3):
            feed(node, [9.8, 0.0, 0.0, 0.0], GOAL)
            node._on_timer()
        assert node.diagnostic_values()['mode'] == 'stopped'
        assert node.diagnostic_status()[0] == 0                 # not a problem: OK
        feed(node, [0.0, 0.0, 0.0, 0.0], [-5.0, 0.0, 0.0])      # a new goal, moving off
        node._on_timer()
    log = capfd.readouterr().err
    reached = [line for line in log.splitlines() if 'goal reached' in line]
    assert len(reached) == 1 and '[INFO]' in reached[0], log


def test_goals_and_speeds_beyond_the_planners_limits_are_refused_by_the_node_in_its_words(
        ros_env):
    from legible_nav.core.conditioning import InvalidObservation, validate_observation
    from legible_nav.core.datatypes import Observation
    from legible_nav.nodes import conversions as conv

    far_goal = [5000.0, 0.0, 0.0]
    try:        # what the planner itself says of that goal
        validate_observation(Observation(np.array(ROBOT), np.array(far_goal), np.zeros((0, 4))))
    except InvalidObservation as err:
        planner_says = str(err)
    assert 'within 1000 m' in planner_says
    with in_process_planner(ros_env) as node:
        feed(node, ROBOT, GOAL)
        stamp = node.get_clock().now().to_msg()
        node._on_goal(conv.goal_to_pose(far_goal, stamp, 'odom'))          # refused
        node._on_human_goal('human', conv.goal_to_pose([0.0, 300.0], stamp, 'odom'))
        assert node.stats.rejected == 2 and node.inputs.goal.tolist() == GOAL
        assert node.inputs.tracks['human'].goal is None
        feed(node, ROBOT, far_goal)         # taken before odometry put the robot here
        node._on_timer()
        values = node.diagnostic_values()
        assert (values['mode'], values['reason']) == ('waiting_for_input',
                                                      f'goal_pose: {planner_says}')
        fast = conv.state_to_twist([0.0, 0.0, 0.0, 60.0], stamp, 'human/base_link')
        with pytest.raises(conv.InvalidMessage, match=r'within \+-50 m/s'):
            conv.twist_velocity(fast, 'odom')


def test_a_horizon_the_node_cannot_plan_in_time_is_refused_at_start_unless_in_lockstep(
        ros_env):
    from legible_nav.core.deadline import unservable

    with pytest.raises(ValueError, match=r'parameter horizon = 400: horizon 400 would take '
                                         r'about \d+ ms .*the longest horizon served is'):
        with in_process_planner(ros_env, '-p', 'horizon:=400'):
            pass
    # lockstep keeps no rate: any horizon is served; without a deadline, the period counts
    with in_process_planner(ros_env, '-p', 'horizon:=400', '-p', 'lockstep:=true') as node:
        assert node.core_params.horizon == 400
    assert unservable(25, 80.0, 100.0) is None and unservable(100, 80.0, 100.0) is None
    assert 'the 100 ms period (no deadline)' in unservable(200, 0.0, 100.0)


def test_a_person_standing_on_the_goal_is_reported_as_blocking_it(ros_env, capfd):
    from legible_nav.nodes.planner import GoalProgress

    with in_process_planner(ros_env) as node:
        node.goal_progress = GoalProgress(blocked_after_s=0.3)  # 10 s in the node
        on_goal = {'human': ([10.0, 1.0, math.pi, 0.0], 0.0)}
        robot = [7.0, 0.0, 0.0, 0.0]
        node.plan_and_publish(feed(node, robot, GOAL, on_goal))
        assert node.diagnostic_status()[0] == 0, node.diagnostic_status()
        time.sleep(0.35)
        node.plan_and_publish(feed(node, robot, GOAL, on_goal))   # no nearer
        level, message = node.diagnostic_status()
        assert level == 1, message                                # WARN
        assert re.fullmatch(r"goal blocked: no progress for 0 s \(3\.00 m to go\), 'human' "
                            r'1\.0 m from the goal', message), message
        assert node.diagnostic_values()['goal_blocked'] == message
        robot = [8.0, 0.0, 0.0, 0.0]                              # 1 m nearer: progress
        node.plan_and_publish(feed(node, robot, GOAL, on_goal))
        assert node.diagnostic_status()[0] == 0
        assert node.diagnostic_values()['goal_blocked'] == ''
    log = capfd.readouterr().err
    assert re.search(r'\[WARN\].*goal blocked: no progress', log), log


def test_inconvenience_in_the_diagnostics_is_named_by_track_id(ros_env):
    with in_process_planner(ros_env, '-p', 'humans:=[far, alice]') as node:
        stamp = feed(node, ROBOT, GOAL, {'far': ([300.0, 0.0, math.pi, 0.8], 0.0),
                                         'alice': ([6.0, 0.2, math.pi, 0.8], 0.0)})
        node.plan_and_publish(stamp)
        values = node.diagnostic_values()
        assert values['mode'] == 'planning', values['reason']
        keys = sorted(k for k in values if k.startswith('inconvenience_'))
        # far is left out: the planner's human_0 is alice
        assert keys == ['inconvenience_alice', 'inconvenience_robot'], keys


def _rss_kb(pid: int) -> int:
    """Resident memory (kB) of a process, from /proc."""
    status = Path(f'/proc/{pid}/status').read_text()
    return int(re.search(r'^VmRSS:\s+(\d+) kB', status, re.M).group(1))


def test_in_real_time_the_robot_first_moves_once_people_discovery_has_settled_with_them(
        start_node, ros_node):
    # about 5 s: a person already publishing under people/ when the goal comes; the robot's
    # first moving command comes after the planner logged that discovery settled, with them
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv

    node = ros_node.node
    person = node.create_publisher(PoseStamped, 'people/early/pose', 10)
    node.create_timer(0.1, lambda: person.publish(conv.state_to_pose(
        [4.0, 2.5, math.pi, 0.0], node.get_clock().now().to_msg(), 'odom')))
    planner = start_node('planner')
    world = FakeWorld(ros_node)
    world.wait_for_planner(planner)
    world.send_goal()
    ros_node.wait_for(lambda: any(v > 0 for _, v, _ in world.commands), 20,
                      f'a moving command:\n{planner.output()}')
    first_move = next(t for t, v, _ in world.commands if v > 0) + time.time() - time.monotonic()
    settled_line = re.compile(r'\[INFO\] \[([0-9.]+)\] \[planner\]: people discovery settled: '
                              r'(\d+) people')
    ros_node.wait_for(lambda: settled_line.search(planner.output()), 5,
                      f'discovery settled:\n{planner.output()}')
    settled = settled_line.search(planner.output())
    assert float(settled[1]) < first_move, planner.output()
    assert int(settled[2]) == 1, planner.output()


def test_people_coming_and_going_are_tracked_modelled_up_to_the_cap_and_dropped_leaving_nothing(
        start_node, ros_node):
    # 30 people in three waves of 10, one node start: about 16 s, each wave waits for the
    # once-a-second discovery and diagnostics to take it in and to let it go
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from legible_nav.nodes import conversions as conv
    from std_msgs.msg import String

    # no deadline: under load a cut step would model fewer than the cap (ModelledCap)
    planner = start_node('planner', '-p', 'human_timeout:=0.3', '-p', 'human_drop_timeout:=0.5',
                         '-p', 'hold_time:=0.0', '-p', 'max_modelled_humans:=3',
                         '-p', 'max_planning_ms:=0.0')
    world = FakeWorld(ros_node)
    world.wait_for_planner(planner)
    world.send_goal()
    node = ros_node.node

    def subscriptions() -> int:
        return len(node.get_subscriber_names_and_types_by_node('planner', '/'))

    def diag_after(start, condition, what):
        """Return the first diagnostics after the start-th that meet condition."""
        def met():
            return next((d for d in list(world.diagnostics)[start:] if condition(d)), None)
        ros_node.wait_for(lambda: met() is not None, 10, f'{what}:\n{planner.output()[-3000:]}')
        return met()

    world.wait_for_diag(lambda d: d.get('mode') == 'planning', 10, 'planning')
    baseline_subs, baseline_rss = subscriptions(), _rss_kb(planner.pid)
    people: dict[str, tuple] = {}
    changes: list = []          # people to add (state) or remove (None), by id
    lock = threading.Lock()

    def publish_people() -> None:
        # on the spin thread: publishers are made and destroyed where the executor waits
        with lock:
            for pid, state in changes:
                if state is not None:
                    people[pid] = (state, node.create_publisher(
                        PoseStamped, f'people/{pid}/pose', 10), node.create_publisher(
                            TwistStamped, f'people/{pid}/twist', 10))
                else:
                    for pub in people.pop(pid)[1:]:
                        node.destroy_publisher(pub)
            changes.clear()
            stamp = node.get_clock().now().to_msg()
            for state, pose_pub, twist_pub in people.values():
                pose_pub.publish(conv.state_to_pose(state, stamp, 'odom'))
                twist_pub.publish(conv.state_to_twist(state, stamp, 'odom'))

    node.create_timer(0.1, publish_people)
    node.create_publisher(String, 'people/bad/pose', 10)     # not a PoseStamped
    for wave in range(3):
        ids = [f'w{wave}_p{i}' for i in range(10)]
        with lock:
            changes += [(pid, [2.0 + 0.5 * i, (-1) ** i * (0.5 + 0.1 * i), math.pi, 0.3])
                        for i, pid in enumerate(ids)]
        names = {f'people/{pid}' for pid in ids}
        # (every one of them modelled or over the cap: a step that still predicts them all at
        # constant velocity, as while their tracks settle, is not the one to judge)
        diag = diag_after(len(world.diagnostics), lambda d: names <= set(
            d['people_discovered'].split(',')) and names <= set(d['humans_modelled'].split(
                ',')) | set(d['humans_over_cap'].split(',')), f'wave {wave} tracked')
        # the fixed human of FakeWorld competes for the three places too
        modelled = set(diag['humans_modelled'].split(','))
        assert len(modelled) == 3 and modelled <= names | {'human'}, diag
        assert set(diag['humans_over_cap'].split(',')) == (names | {'human'}) - modelled, diag
        with lock:
            changes += [(pid, None) for pid in ids]
        diag = diag_after(len(world.diagnostics), lambda d: d['people_discovered'] == '' and
                          d['humans_modelled'] == 'human', f'wave {wave} dropped')
        assert int(diag['people_tracked']) == 1, diag          # the fixed 'human' only
        ros_node.wait_for(lambda: subscriptions() == baseline_subs, 5,
                          f'subscriptions back to {baseline_subs} (now {subscriptions()})')
        if wave == 0:
            # the planner keeps one QP per number of agents it has planned with (bounded by
            # the caps): the first wave makes them, the later ones must add nothing
            warm_rss = _rss_kb(planner.pid)
    growth_kb = _rss_kb(planner.pid) - warm_rss
    assert growth_kb < 5_000, (f'RSS grew by {growth_kb} kB over 20 people after the first 10 '
                               f'({warm_rss - baseline_rss} kB over no people)')
    assert 'people/bad/pose has a publisher of std_msgs/msg/String' in planner.output()
    assert 'people/bad' not in diag['people_discovered']
    assert planner.running


def test_diagnostics_planning_times_keep_the_last_ones_in_a_ring_that_does_not_grow():
    from legible_nav.nodes.planner import PlanningStats, RecentTimes

    times = RecentTimes(capacity=4)
    ring_bytes = times._ring.nbytes
    for ms in range(1, 11):
        times.append(float(ms))
    assert times.count == 10 and times._ring.nbytes == ring_bytes
    assert times.recent().tolist() == [7.0, 8.0, 9.0, 10.0]      # the last four, oldest first
    stats = PlanningStats()
    assert stats.values('ibr', '', 'ours')['planning_cpu_ms_mean'] is None
    for ms in (5.0, 1.0, 3.0):
        stats.record_plan(None, ms, 80.0, cpu_ms=ms / 2)
    values = stats.values('ibr', '', 'ours')
    assert values['plans'] == 3 and values['planning_ms_last'] == 3.0
    assert values['planning_ms_mean'] == pytest.approx(3.0)
    assert values['planning_cpu_ms_mean'] == pytest.approx(1.5)
    assert values['planning_cpu_ms_p95'] == pytest.approx(np.percentile([2.5, 0.5, 1.5], 95))


class CutShort(FixedAnswer):
    """A fixed answer whose diagnostics say the deadline cut IBR short, for ``cuts`` steps."""

    def __init__(self, cuts: int) -> None:
        super().__init__(0.5, 0.0)
        self.cuts = cuts

    def plan(self, obs) -> PlanResult:
        """Answer, saying the deadline cut IBR short while cuts are left."""
        result = super().plan(obs)
        if self.cuts > 0:
            self.cuts -= 1
            result.diagnostics.message = 'deadline: returned IBR round 1 of 3'
        return result


def test_a_step_the_deadline_cut_short_makes_the_node_model_one_person_fewer(ros_env):
    from legible_nav.core.selection import CALM_STEPS

    with in_process_planner(ros_env, '-p', 'humans:=[a, b, c]') as node:
        policy = node.policy = CutShort(cuts=2)
        people = {'a': ([3.0, 0.5, math.pi, 0.5], 0.0), 'b': ([4.0, -0.5, math.pi, 0.5], 0.0),
                  'c': ([5.0, 0.8, math.pi, 0.5], 0.0)}
        modelled = []
        for _ in range(3):
            node.plan_and_publish(feed(node, ROBOT, GOAL, people))
            modelled.append(len(policy.seen[-1].human_states))
        assert modelled == [3, 3, 2]      # cap 4 -> 3 -> 2 after the two cut steps
        assert node.diagnostic_values()['humans_modelled_cap'] == 2
        for _ in range(CALM_STEPS):
            node.plan_and_publish(feed(node, ROBOT, GOAL, people))
        assert node.diagnostic_values()['humans_modelled_cap'] == 3
        assert len(policy.seen[-1].human_states) == 3
