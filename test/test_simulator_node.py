"""The simulator node as a separate process: teleop, the lockstep protocol, bad parameters."""

import dataclasses
import json
from pathlib import Path
import threading
import time

import numpy as np
import pytest


pytestmark = pytest.mark.ros

ROOM = Path(__file__).parent / 'data' / 'obstacle_room.yaml'


class Recorder:
    """Collects decoded states per topic in the test node."""

    def __init__(self, ros, topics) -> None:
        from nav_msgs.msg import Odometry

        self.lock = threading.Lock()
        self.states: dict[str, list[tuple[int, np.ndarray, float]]] = {t: [] for t in topics}
        for topic in topics:
            ros.node.create_subscription(Odometry, topic,
                                         lambda m, t=topic: self._on(t, m), 50)

    def _on(self, topic, msg) -> None:
        from legible_nav.nodes import conversions as conv
        with self.lock:
            self.states[topic].append((conv.stamp_to_ns(msg.header.stamp),
                                       conv.odometry_to_state(msg, 'odom'),
                                       msg.twist.twist.angular.z))

    def get(self, topic):
        with self.lock:
            return list(self.states[topic])


def test_teleop_human_follows_the_last_twist_it_was_sent(start_node, ros_node):
    from geometry_msgs.msg import Twist

    sim = start_node('simulator', '-p', 'mode:=realtime', '-p', 'human_mode:=teleop',
                     '-p', 'duration:=0.0')
    rec = Recorder(ros_node, ['human/odom', 'odom'])
    pub = ros_node.node.create_publisher(Twist, 'human/cmd_vel', 10)
    ros_node.wait_for(lambda: pub.get_subscription_count() > 0 and rec.get('human/odom'), 30,
                      f'the simulator:\n{sim.output()}')
    start = rec.get('human/odom')[-1][1]
    cmd = Twist()
    cmd.linear.x, cmd.angular.z = 0.8, 0.3
    pub.publish(cmd)                      # one message, as teleop_twist_keyboard sends it
    ros_node.wait_for(lambda: sum(abs(s[3] - 0.8) < 1e-12 for _, s, _ in
                                  rec.get('human/odom')) >= 5, 10, 'the human at 0.8 m/s')
    states = [s for _, s, _ in rec.get('human/odom')]
    speeds = [s[3] for s in states]
    # From rest at the acceleration limit: 0.15 m/s more per 0.1 s step, never more.
    assert max(np.diff(speeds)) <= 1.5 * 0.1 + 1e-12
    assert 0.15 - 1e-12 <= max(np.diff(speeds))
    yaws = np.unwrap([s[2] for s in states])
    turning = np.diff(yaws)[-4:]
    assert np.allclose(turning, 0.3 * 0.1, atol=1e-9), turning
    assert rec.get('human/odom')[-1][2] == pytest.approx(0.3)
    # The robot got no cmd_vel: it stays where it started.
    robot = [s for _, s, _ in rec.get('odom')]
    assert np.allclose(robot[-1], robot[0]) and robot[-1][3] == 0.0
    assert yaws[0] == pytest.approx(start[2])

    stop = Twist()                          # held too: the human slows to a stop and stays
    pub.publish(stop)
    ros_node.wait_for(lambda: sum(s[3] == 0.0 for _, s, _ in rec.get('human/odom')[-3:]) == 3,
                      10, 'the human stopped')
    last = [s for _, s, _ in rec.get('human/odom')[-3:]]
    assert last[0][2] == last[-1][2] and np.allclose(last[0][:2], last[-1][:2])
    assert sim.running


def test_lockstep_steps_once_per_matching_stamped_command(start_node, ros_node, tmp_path):
    from geometry_msgs.msg import TwistStamped
    from legible_nav.evaluation.metrics import episode_metrics
    from legible_nav.nodes import conversions as conv
    from legible_nav.sim.scenarios import AgentSpec, parse_scenario
    from legible_nav.sim.world import World
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    metrics_file = tmp_path / 'metrics.json'
    sim = start_node('simulator', '-p', 'mode:=lockstep', '-p', 'cmd_vel_stamped:=true',
                     '-p', 'human_mode:=constant_velocity', '-p', 'duration:=0.5',
                     '-p', 'human_starts:=[10.0, 0.0, 3.14159, 1.0]',
                     '-p', 'lockstep_timeout:=0.5', '-p', 'start_delay:=0.2',
                     '-p', 'exit_when_done:=true', '-p', 'method:=scripted',
                     '-p', 'diagnostics_timeout:=0.0', '-p', f'metrics_file:={metrics_file}')
    node = ros_node.node
    rec = Recorder(ros_node, ['odom', 'human/odom'])
    clock: list[int] = []
    node.create_subscription(Clock, '/clock', lambda m: clock.append(conv.stamp_to_ns(m.clock)),
                             50)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    published: list[str] = []
    node.create_subscription(String, 'episode/metrics', lambda m: published.append(m.data),
                             latched)
    cmd_pub = node.create_publisher(TwistStamped, 'cmd_vel', 10)

    def answer(stamp_ns: int) -> None:
        cmd_pub.publish(conv.command_message(0.5, 0.1, True, conv.ns_to_stamp(stamp_ns)))

    ros_node.wait_for(lambda: rec.get('odom'), 30, f'the first state:\n{sim.output()}')
    # A command for another state is ignored, and an unanswered state is sent again.
    answer(123)
    ros_node.wait_for(lambda: len(rec.get('odom')) >= 2, 5, 'the state re-sent')
    assert [s for s, _, _ in rec.get('odom')] == [0, 0]
    served: set[int] = set()
    while sim.running or len(served) < 6:
        for stamp, _, _ in rec.get('odom'):
            if stamp not in served:
                served.add(stamp)
                answer(stamp)
        if not sim.running:
            break
        time.sleep(0.01)
    assert sim.wait(15) == 0, sim.output()
    stamps = sorted({s for s, _, _ in rec.get('odom')})
    assert stamps == [k * 100_000_000 for k in range(6)]
    assert sorted(set(clock)) == stamps

    # The same steps in process: the states over the wire are the World's, bit for bit.
    scenario = parse_scenario('head-on:0')
    human = AgentSpec.make([10.0, 0.0, 3.14159, 1.0], scenario.humans[0].goal)
    world = World(dataclasses.replace(scenario, humans=(human,), duration=0.5),
                  'constant_velocity', seed=0)
    while not world.done:
        u = world.velocity_command_control(0.5, 0.1, world.robot[3])
        world.advance(u, world.human_controls())
    first = {}
    for stamp, state, _ in rec.get('odom'):
        first.setdefault(stamp, state)
    assert np.array_equal(np.array([first[s] for s in stamps]), world.result('x').robot_states)
    metrics = json.loads(metrics_file.read_text())
    expected = json.loads(json.dumps(episode_metrics(world.result('scripted'))))
    for key in ('min_dist', 'robot', 'human', 'steps', 'method', 'scenario', 'seed'):
        assert metrics[key] == expected[key], key
    assert metrics['fallback_steps'] is None        # no planner diagnostics to say
    ros_node.wait_for(lambda: published, 5, 'metrics on episode/metrics')
    assert json.loads(published[-1]) == metrics


def test_lockstep_publishes_the_scan_of_each_state_and_latches_the_costmap_and_route(
        start_node, ros_node):
    from legible_nav.core.obstacles import StaticObstacles
    from legible_nav.core.occupancy import placed_points
    from legible_nav.nodes import conversions as conv
    from legible_nav.nodes import obstacle_messages as obstacle_msgs
    from legible_nav.sim.scenarios import parse_scenario
    from nav_msgs.msg import OccupancyGrid
    from nav_msgs.msg import Path as PathMsg
    from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                           ReliabilityPolicy)
    from sensor_msgs.msg import LaserScan
    from geometry_msgs.msg import TwistStamped

    sim = start_node('simulator', '-p', f'scenario:={ROOM}', '-p', 'mode:=lockstep',
                     '-p', 'human_mode:=constant_velocity', '-p', 'duration:=0.5',
                     '-p', 'human_starts:=[6.0, 0.3, 3.14159, 1.0]',
                     '-p', 'lockstep_timeout:=0.5', '-p', 'start_delay:=0.2',
                     '-p', 'exit_when_done:=true', '-p', 'diagnostics_timeout:=0.0')
    node = ros_node.node
    rec = Recorder(ros_node, ['odom', 'human/odom'])
    scans: dict[int, LaserScan] = {}
    node.create_subscription(LaserScan, 'scan',
                             lambda m: scans.setdefault(conv.stamp_to_ns(m.header.stamp), m),
                             qos_profile_sensor_data)
    cmd_pub = node.create_publisher(TwistStamped, 'cmd_vel', 10)
    ros_node.wait_for(lambda: rec.get('odom'), 30, f'the first state:\n{sim.output()}')
    # Subscribed after the simulator published them: latched.
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    costmaps, plans = [], []
    node.create_subscription(OccupancyGrid, 'costmap', costmaps.append, latched)
    node.create_subscription(PathMsg, 'plan', plans.append, latched)
    # Answer each state as a lockstep planner using the scan would: once its scan is there.
    served: set[int] = set()
    while sim.running:
        for stamp, _, _ in rec.get('odom'):
            if stamp not in served and stamp in scans:
                served.add(stamp)
                cmd_pub.publish(conv.command_message(0.5, 0.3, True, conv.ns_to_stamp(stamp)))
        time.sleep(0.01)
    assert sim.wait(15) == 0, sim.output()
    ros_node.wait_for(lambda: costmaps and plans, 10, 'the latched costmap and plan')

    stamps = [k * 100_000_000 for k in range(6)]
    assert sorted({s for s, _, _ in rec.get('odom')}) == stamps == sorted(scans)
    room = parse_scenario(str(ROOM))
    obstacles = StaticObstacles(room.obstacle_points(), room.obstacle_polygons())
    robot = {stamp: state for stamp, state, _ in rec.get('odom')}
    human = {stamp: state for stamp, state, _ in rec.get('human/odom')}
    for stamp in stamps:
        msg = scans[stamp]
        assert msg.header.frame_id == 'base_link' and len(msg.ranges) == 360
        assert msg.angle_min == pytest.approx(-np.pi) and msg.range_max == 10.0
        # Each return, placed with the state of its stamp, is on an obstacle or the person.
        x, y, yaw, _ = robot[stamp]
        local = obstacle_msgs.scan_points(msg)
        points = placed_points(np.column_stack([local, np.zeros(len(local))]),
                               (x, y, yaw))[:, :2]
        # (unsigned: a return just inside a polygon is on its surface too)
        on_obstacle = np.abs(obstacles.distance(points)) < 1e-4
        on_person = np.abs(np.hypot(*(points - human[stamp][:2]).T) - 0.5) < 1e-4
        assert np.all(on_obstacle | on_person), (stamp, points[~(on_obstacle | on_person)])
        assert np.count_nonzero(on_person) >= 5 and np.count_nonzero(on_obstacle) >= 30
    # The person walks at 1 m/s and the robot turns: the state of another step would miss.
    assert not np.allclose(human[stamps[0]][:2], human[stamps[-1]][:2])

    grid = obstacle_msgs.occupancy_grid_to_map(costmaps[0])
    assert costmaps[0].header.frame_id == 'odom' and grid.resolution == pytest.approx(0.05)
    assert grid.origin == pytest.approx((-2.0, -4.0))     # the obstacles and 1 m around
    centres = grid.cell_centers()
    for (px, py), value in (((4.0, 1.5), 100), ((4.0, -1.5), 100), ((4.0, -3.0), 100),
                            ((0.0, 0.0), 0), ((4.0, 0.0), 0)):
        row, col = int((py - grid.origin[1]) / 0.05), int((px - grid.origin[0]) / 0.05)
        assert grid.cells[row, col] == value, (px, py, centres[row, col])
    assert plans[0].header.frame_id == 'odom'
    route = conv.path_to_xy_yaw(plans[0])[:, :2]
    assert np.array_equal(route, np.array(room.route))


def test_realtime_publish_clock_runs_a_planner_on_simulated_time(start_node, ros_node):
    from geometry_msgs.msg import TwistStamped
    from legible_nav.nodes import conversions as conv
    from rosgraph_msgs.msg import Clock

    clocks: list[int] = []
    commands: list[float] = []
    node = ros_node.node
    node.create_subscription(Clock, '/clock',
                             lambda m: clocks.append(conv.stamp_to_ns(m.clock)), 50)
    # (the planner's cmd_vel is TwistStamped by default, as the simulator takes it)
    node.create_subscription(TwistStamped, 'cmd_vel',
                             lambda m: commands.append(m.twist.linear.x), 50)
    rec = Recorder(ros_node, ['odom'])
    sim = start_node('simulator', '-p', 'mode:=realtime', '-p', 'publish_clock:=true',
                     '-p', 'human_mode:=constant_velocity', '-p', 'duration:=0.0')
    planner = start_node('planner', '-p', 'use_sim_time:=true')
    # Without /clock a node on simulated time never runs its timers: no command at all.
    ros_node.wait_for(lambda: len(commands) >= 10 and max(commands) > 0.05 and
                      len(clocks) >= 10, 60,
                      f'moving commands from the planner on /clock:\n{planner.output()}\n'
                      f'{sim.output()}')
    got = list(clocks)
    assert len(got) >= 10 and all(b > a for a, b in zip(got, got[1:])), got[:20]
    assert got[-1] - got[0] > 0.5e9                     # it advances, every step
    # Each state's stamp is a /clock time (of those heard since the first /clock).
    stamps = {stamp for stamp, _, _ in rec.get('odom') if got[0] <= stamp <= got[-1]}
    assert stamps and stamps <= set(got)
    assert sim.running and planner.running


def test_goals_reach_a_volatile_subscription_made_after_the_simulator_started(start_node,
                                                                              ros_node):
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv
    from legible_nav.sim.scenarios import parse_scenario

    sim = start_node('simulator', '-p', 'mode:=realtime', '-p', 'duration:=0.0',
                     '-p', 'human_mode:=constant_velocity')
    rec = Recorder(ros_node, ['odom'])
    ros_node.wait_for(lambda: rec.get('odom'), 30, f'the simulator:\n{sim.output()}')
    time.sleep(1.0)        # well after its first (latched) goal went out
    goals: dict[str, list] = {'goal_pose': [], 'human/goal_pose': []}
    for topic, got in goals.items():
        # Volatile (depth 10): what a subscription hearing RViz's goals too uses.
        ros_node.node.create_subscription(
            PoseStamped, topic, lambda m, got=got: got.append(conv.goal_from_pose(m, 'odom')),
            10)
    ros_node.wait_for(lambda: all(goals.values()), 10, 'the goals on volatile subscriptions')
    scenario = parse_scenario('head-on:0')
    assert np.allclose(goals['goal_pose'][0][:2], scenario.robot.goal[:2])
    assert np.allclose(goals['human/goal_pose'][0][:2], scenario.humans[0].goal[:2])


@pytest.mark.parametrize('args, expected', [
    (['-p', 'human_mode:=dancing'], r"parameter human_mode = 'dancing': unknown mode"),
    (['-p', 'mode:=realtime', '-p', 'publish_clock:=true', '-p', 'use_sim_time:=true'],
     r'parameter publish_clock = true needs use_sim_time = false'),
    (['-p', 'mode:=lockstep', '-p', 'cmd_vel_stamped:=false'],
     r'parameter mode = lockstep needs cmd_vel_stamped = true'),
    (['-p', 'scenario:=head-on:500'], r"parameter scenario = 'head-on:500'"),
])
def test_simulator_exits_non_zero_naming_an_invalid_parameter(start_node, args, expected):
    sim = start_node('simulator', *args)
    assert sim.wait(30) == 2, sim.output()
    sim.wait_for_output(expected, 1)
