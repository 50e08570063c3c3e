"""
The planner node's static obstacles and routes: scan, costmap and plan.

In process (``in_process_planner``, the node not spun) the test calls the node's callbacks
with messages and its command path, ``plan_and_publish``, as its timer would: frames, bad
input (a scan of all inf, all NaN, 100,000 beams; a costmap of 4000 x 4000 cells; a route of
one point, of 10,000 points, through an obstacle), a goal inside an obstacle.

Over DDS the planner node runs alone as its own process, fed by the test's robot base of
``test_safety_ros`` (it integrates the commands and publishes odometry at 20 Hz, no person)
and a laser of the test's own: a 360-beam LaserScan ray cast from the base's true pose with
``StaticObstacles.ray_cast`` at 10 Hz. A wall stands between the robot (at the origin,
heading +x) and its goal; every case checks the closest approach of the robot's centre to
the wall at the base's 20 Hz samples and that every command is within the default limits.
"""

from __future__ import annotations

import array
import math
import re
import time

from legible_nav.core.obstacles import StaticObstacles
import numpy as np
import pytest
from ros_harness import in_process_planner
from test_safety_ros import assert_commands_within_limits, SafetyWorld, summary


pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]

STOP_DISTANCE = 0.45                 # safety.obstacle_stop_distance, the default
V_MAX, OMEGA_MAX = 1.5, 1.0          # the default limits
BEAMS = 360
RANGE_MAX = 10.0
GOAL = (6.0, 0.0, 0.0)
# A wall across the straight line to GOAL, open above y = 1; the route goes round its end.
WALL = ((2.5, -3.0), (2.5, 1.0))
ROUTE = ((0.0, 0.0), (1.0, 2.0), (4.0, 2.0), (6.0, 0.0))
REACHED = 0.5                        # m from the goal counts as there
S = 1_000_000_000


def scan_message(ranges, frame_id: str = 'base_link', stamp=None, range_min: float = 0.1,
                 range_max: float = RANGE_MAX):
    """Return a LaserScan of ranges over a full turn, beam 0 straight back."""
    from sensor_msgs.msg import LaserScan

    msg = LaserScan()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.angle_min = -math.pi
    msg.angle_increment = 2 * math.pi / len(ranges)
    msg.angle_max = msg.angle_min + (len(ranges) - 1) * msg.angle_increment
    msg.range_min, msg.range_max = range_min, range_max
    msg.ranges = np.asarray(ranges, np.float32)
    return msg


def beam_angles(beams: int = BEAMS) -> np.ndarray:
    """Return the angles of a scan's beams (scan_message's)."""
    return -math.pi + np.arange(beams) * (2 * math.pi / beams)


def grid_message(cells: np.ndarray, resolution: float, origin=(0.0, 0.0, 0.0),
                 frame_id: str = 'odom', stamp=None):
    """Return an OccupancyGrid of cells (rows, cols), its corner at origin (x, y, yaw)."""
    from legible_nav.nodes import conversions as conv
    from nav_msgs.msg import OccupancyGrid

    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.info.resolution = float(resolution)
    msg.info.height, msg.info.width = cells.shape
    msg.info.origin = conv.goal_to_pose(origin, msg.header.stamp, frame_id).pose
    # an array.array is taken as it is (a numpy array would be copied element by element)
    msg.data = array.array('b', np.ascontiguousarray(cells, np.int8).tobytes())
    return msg


def wall_grid(wall=WALL, resolution: float = 0.05, size=(8.0, 8.0), origin=(-1.0, -4.0)
              ) -> np.ndarray:
    """Return the cells of a grid with the wall segment as a line of occupied cells."""
    cols, rows = int(size[0] / resolution), int(size[1] / resolution)
    cells = np.zeros((rows, cols), np.int8)
    (x0, y0), (x1, y1) = wall
    for s in np.linspace(0.0, 1.0, 2000):
        i = int((x0 + s * (x1 - x0) - origin[0]) / resolution)
        j = int((y0 + s * (y1 - y0) - origin[1]) / resolution)
        cells[j, i] = 100
    return cells


def path_message(points, frame_id: str = 'odom', heading: float = 0.0):
    """Return a nav_msgs/Path through points, the last pose facing heading."""
    from legible_nav.nodes import conversions as conv
    from nav_msgs.msg import Path

    msg = Path()
    msg.header.frame_id = frame_id
    for x, y in points:
        msg.poses.append(conv.goal_to_pose([x, y, heading], msg.header.stamp, frame_id))
    return msg


def within_limits(msg) -> bool:
    """Tell whether a cmd_vel is within the default limits."""
    twist = getattr(msg, 'twist', msg)
    return 0.0 <= twist.linear.x <= V_MAX and abs(twist.angular.z) <= OMEGA_MAX


def feed_robot(node, robot, goal=None) -> int:
    """Give the node odometry (and a goal_pose); return the stamp to plan for."""
    from legible_nav.nodes import conversions as conv

    now = node.get_clock().now().nanoseconds
    node.inputs.set_odometry(np.array(robot, float), now, now)
    if goal is not None:
        node._on_goal(conv.goal_to_pose(goal, conv.ns_to_stamp(now), 'odom'))
    return now


# ------------------------------------------------------------ in process
def test_scan_points_are_placed_by_odometry_in_the_robot_or_scan_frame_and_others_refused(
        ros_env, capfd):
    with in_process_planner(ros_env, '-p', 'scan_frame:=laser', '-p',
                            'scan_pose:=[0.5, 0.0, 3.141592653589793]') as node:
        feed_robot(node, [1.0, 2.0, math.pi / 2, 0.0], GOAL)
        ranges = np.full(4, np.inf)
        ranges[2] = 1.0                              # beam 2: angle 0, straight ahead
        node._on_scan(scan_message(ranges, 'base_link'))
        np.testing.assert_allclose(node.static.scan_points, [[1.0, 3.0, 0.0]], atol=1e-6)
        # the laser 0.5 m ahead of the centre, looking back: 1 m ahead of it is 0.5 m behind
        # the robot's centre
        node._on_scan(scan_message(ranges, '/laser'))
        np.testing.assert_allclose(node.static.scan_points, [[1.0, 1.5, 0.0]], atol=1e-6)
        rejected = node.stats.rejected
        node._on_scan(scan_message(ranges, 'base_scan'))
        assert node.stats.rejected == rejected + 1
        np.testing.assert_allclose(node.static.scan_points, [[1.0, 1.5, 0.0]], atol=1e-6)
    log = capfd.readouterr().err
    assert re.search(r"\[WARN\].*scan is in frame 'base_scan', expected 'base_link' or "
                     r"'laser' \(parameter scan_frame\)", log), log


def test_bad_scans_are_warned_about_and_the_commands_stay_within_the_limits(ros_env, capfd):
    from legible_nav.nodes.node_tools import Throttle

    with in_process_planner(ros_env, '-p', 'scan_timeout:=0.2') as node:
        node.throttle = Throttle(0.0)
        stamp = feed_robot(node, [0.0, 0.0, 0.0, 0.5], GOAL)
        wall = StaticObstacles(polygons=(np.array(WALL),))
        node._on_scan(scan_message(wall.ray_cast(np.zeros(2), beam_angles(), RANGE_MAX)))
        seen = len(node.static.scan_points)
        assert seen > 10
        node._on_scan(scan_message(np.full(BEAMS, np.nan)))       # all NaN: refused, kept
        assert len(node.static.scan_points) == seen and node.stats.rejected == 1
        assert within_limits(node.plan_and_publish(stamp))
        node._on_scan(scan_message(np.full(BEAMS, np.inf)))       # all inf: nothing in range
        assert len(node.static.scan_points) == 0
        assert within_limits(node.plan_and_publish(stamp))
        dense = wall.ray_cast(np.zeros(2), beam_angles(100_000), RANGE_MAX)
        node._on_scan(scan_message(dense))
        assert seen / 2 < len(node.static.scan_points) < 2_000
        assert within_limits(node.plan_and_publish(stamp))
        assert node.diagnostic_values()['obstacle_points'] > 10
        time.sleep(0.25)                                          # older than scan_timeout
        stamp = feed_robot(node, [0.0, 0.0, 0.0, 0.5])
        assert within_limits(node.plan_and_publish(stamp))
        assert node.diagnostic_values()['obstacle_points'] == 0
    log = capfd.readouterr().err
    for pattern in (r'scan: scan has no reading in any of its 360 beams \(all NaN',
                    r'scan: none of its 360 beams has a reading within \[0.1, 10\] m',
                    r'scan has 100000 beams \(more than 10000\): its points are thinned to',
                    r'scan is 0\.\d\d s old \(scan_timeout 0.2 s\): its points are not used'):
        assert re.search(r'\[WARN\].*' + pattern, log), (pattern, log)


def test_scan_points_near_a_tracked_person_are_left_to_its_model(ros_env):
    from legible_nav.nodes.tracks import PlanarVelocity

    with in_process_planner(ros_env) as node:
        stamp = feed_robot(node, [0.0, 0.0, 0.0, 0.0], GOAL)
        node.inputs.set_pose('human', (3.0, 0.0, math.pi), stamp, stamp)
        node.inputs.set_velocity('human', PlanarVelocity(0.0, 0.0, False), stamp)
        person = StaticObstacles(np.array([[3.0, 0.0, 0.25]]))      # the legs the laser sees
        node._on_scan(scan_message(person.ray_cast(np.zeros(2), beam_angles(), RANGE_MAX)))
        assert len(node.static.scan_points) > 3
        node.plan_and_publish(stamp)
        assert node.diagnostic_values()['obstacle_points'] == 0
        node.set_parameters([__import__('rclpy').parameter.Parameter(
            'human_filter_radius', value=0.0)])
        node.plan_and_publish(stamp)
        assert node.diagnostic_values()['obstacle_points'] == len(node.static.scan_points)


def test_a_costmap_becomes_points_once_per_message_and_a_huge_one_is_pooled(ros_env, capfd):
    from legible_nav.nodes.node_tools import Throttle

    with in_process_planner(ros_env) as node:
        node.throttle = Throttle(0.0)
        stamp = feed_robot(node, [0.0, 0.0, 0.0, 0.5], GOAL)
        msg = grid_message(wall_grid(), 0.05, (-1.0, -4.0, 0.0))
        node._on_costmap(msg)
        points = node.static.costmap_points
        assert 50 < len(points) < 200 and node.static.costmap_pool == 1
        np.testing.assert_allclose(points[:, 2], 0.025)
        assert StaticObstacles(polygons=(np.array(WALL),)).distance(points[:, :2]).max() < 0.05
        node._on_costmap(msg)             # the same message again (a second subscription)
        assert node.static.costmap_points is points
        node._on_costmap(grid_message(wall_grid(), 0.05, frame_id='map'))
        assert node.static.costmap_points is points and node.stats.rejected == 1
        assert within_limits(node.plan_and_publish(stamp))
        huge = np.zeros((4000, 4000), np.int8)
        huge[2000:2010, 2040:2100] = 100      # a block 2 m ahead of the robot
        msg = grid_message(huge, 0.05, (-100.0, -100.0, 0.0))
        started = time.perf_counter()
        node._on_costmap(msg)
        converted_s = time.perf_counter() - started
        assert node.static.costmap_pool == 4 and len(node.static.costmap_points) < 100
        assert within_limits(node.plan_and_publish(stamp))
        assert node.diagnostic_values()['obstacle_points'] == len(node.static.costmap_points)
    log = capfd.readouterr().err
    assert re.search(r"\[WARN\].*costmap: costmap is in frame 'map', expected 'odom'", log), log
    assert re.search(r'\[WARN\].*costmap of 4000 x 4000 cells: pooled to 0.2 m cells '
                     r'\(4 x 4 each\) to bound the work', log), log
    print(f'\n4000 x 4000 costmap converted in {converted_s * 1e3:.0f} ms')


def test_a_route_sets_each_steps_goal_ahead_on_it_and_an_empty_one_returns_to_goal_pose(
        ros_env, capfd):
    with in_process_planner(ros_env, '-p', 'route_lookahead:=2.0') as node:
        stamp = feed_robot(node, [0.0, 0.0, 0.0, 0.0], GOAL)
        node._on_route(path_message([(0.0, 0.0), (0.0, 5.0), (5.0, 5.0)], heading=1.0))
        np.testing.assert_allclose(node.inputs.goal, [5.0, 5.0, 1.0])
        scene, _, _ = node._with_static_obstacles(
            node.inputs.observation(stamp, node.ageing, node.walls))
        np.testing.assert_allclose(scene.observation.robot_goal, [0.0, 2.0])
        assert within_limits(node.plan_and_publish(stamp))
        # a goal_pose during a route waits for its end
        node._on_goal(path_message([(9.0, 9.0)]).poses[0])
        np.testing.assert_allclose(node.inputs.goal, [5.0, 5.0, 1.0])
        node._on_route(path_message([(1.0, 1.0)], heading=0.5))     # one point: the goal
        np.testing.assert_allclose(node.inputs.goal, [1.0, 1.0, 0.5])
        assert within_limits(node.plan_and_publish(stamp))
        long_route = np.column_stack([np.linspace(0.0, 500.0, 10_000), np.zeros(10_000)])
        node._on_route(path_message(long_route))
        assert node.diagnostic_values()['route_points'] == 10_000
        assert within_limits(node.plan_and_publish(stamp))
        node._on_route(path_message([(1.0, 1.0)], frame_id='map'))   # refused: kept
        assert node.diagnostic_values()['route_points'] == 10_000
        node._on_route(path_message([]))
        np.testing.assert_allclose(node.inputs.goal, [9.0, 9.0, 0.0])
        assert node.static.route is None
    log = capfd.readouterr().err
    assert re.search(r"\[WARN\].*plan: plan is in frame 'map', expected 'odom'", log), log
    assert 'empty plan: the route is over, back to goal_pose' in log, log


def test_a_route_through_an_obstacle_and_a_goal_inside_one_are_said_at_once(ros_env, capfd):
    with in_process_planner(ros_env) as node:
        stamp = feed_robot(node, [0.0, 0.0, 0.0, 0.5], GOAL)
        node._on_costmap(grid_message(wall_grid(), 0.05, (-1.0, -4.0, 0.0)))
        node._on_route(path_message([(0.0, 0.0), (6.0, 0.0)]))     # straight through
        assert within_limits(node.plan_and_publish(stamp))
        values = node.diagnostic_values()
        assert re.fullmatch(r'the route passes 0\.\d\d m from an obstacle at \[2\.\d\d, 0\.00\], '
                            r'nearer than safety.obstacle_stop_distance 0.45 m: the robot '
                            r'keeps its distance and may not get past',
                            values['route_blocked']), values['route_blocked']
        assert values['goal_blocked'] == ''
        # a goal on the wall: blocked at once, the robot still goes as near as it safely can
        node._on_route(path_message([]))
        node._on_goal(path_message([(2.5, 0.0)]).poses[0])
        assert within_limits(node.plan_and_publish(stamp))
        level, message = node.diagnostic_status()
        assert level == 1 and re.fullmatch(
            r'goal blocked: the goal is 0\.0\d m from an obstacle surface, within the robot '
            r'clearance 0\.5 m; the robot stops as close as it can', message), message
        assert node.diagnostic_values()['goal_blocked'] == message
    log = capfd.readouterr().err
    assert re.search(r'\[WARN\].*the route passes', log), log
    assert re.search(r'\[WARN\].*goal blocked: the goal is 0\.0\d m from an obstacle', log), log


# ------------------------------------------------------------ over DDS
class ObstacleWorld(SafetyWorld):
    """The safety test's robot base (no person), a 10 Hz laser, a goal of its own."""

    def __init__(self, ros, obstacles: StaticObstacles, goal=GOAL, laser: bool = True) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import LaserScan

        super().__init__(ros, None, track=lambda t: 'none')
        self.obstacles, self.goal = obstacles, goal
        self.scan_pub = self.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
        if laser:
            self.node.create_timer(0.1, self._scan)

    def _scan(self) -> None:
        with self.lock:
            x, y, th = self.x, self.y, self.th
        ranges = self.obstacles.ray_cast(np.array([x, y]), th + beam_angles(), RANGE_MAX)
        self.scan_pub.publish(scan_message(ranges, stamp=self.node.get_clock().now().to_msg()))

    def send_goal(self) -> None:
        """Latch this world's goal."""
        from legible_nav.nodes import conversions as conv
        with self.lock:
            self.goal_time = self.now()
        self.goal_pub.publish(conv.goal_to_pose(self.goal,
                                                self.node.get_clock().now().to_msg(), 'odom'))

    def to_goal(self) -> float:
        """Return the robot's distance to this world's goal now."""
        log = self.log()
        return math.hypot(log[-1].x - self.goal[0], log[-1].y - self.goal[1]) if log \
            else math.inf

    def closest_to_obstacles(self) -> float:
        """Return the robot centre's least distance to the obstacles' surfaces."""
        log = self.log()
        return float(self.obstacles.distance(np.array([[s.x, s.y] for s in log])).min())


def start_world(start_node, ros_node, obstacles: StaticObstacles, *, laser: bool = True,
                route=None) -> tuple:
    """Start the planner (its defaults) and the world; send the route (if any) and goal."""
    from nav_msgs.msg import Path

    planner = start_node('planner')
    world = ObstacleWorld(ros_node, obstacles, laser=laser)
    plan_pub = ros_node.node.create_publisher(Path, 'plan', 1)
    world.wait_for_planner(planner)
    ros_node.wait_for(lambda: plan_pub.get_subscription_count() > 0
                      and world.scan_pub.get_subscription_count() > 0, 30,
                      f'plan and scan matched:\n{planner.output()}')
    world.begin()
    if route is not None:
        plan_pub.publish(path_message(route))
        planner.wait_for_output(r'route of \d+ points', 10)
    world.send_goal()
    return planner, world


def run_to_goal(world: ObstacleWorld, planner, limit: float) -> float:
    """Run until the robot is within REACHED of the goal; return the time it took."""
    world.run(limit, lambda w: w.to_goal() <= REACHED)
    assert world.to_goal() <= REACHED, \
        f'not at the goal after {limit} s:\n{summary(world, planner)}'
    return world.now() - world.goal_time


def test_robot_follows_a_route_round_a_wall_its_laser_sees_to_the_goal(start_node, ros_node):
    started = time.monotonic()
    wall = StaticObstacles(polygons=(np.array(WALL),))
    planner, world = start_world(start_node, ros_node, wall, route=ROUTE)
    took = run_to_goal(world, planner, 25.0)
    closest = world.closest_to_obstacles()
    assert closest >= STOP_DISTANCE, f'{closest:.3f} m from the wall:\n{summary(world, planner)}'
    assert_commands_within_limits(world, planner)
    print(f'\n[scan + route] at the goal after {took:.1f} s, closest to the wall '
          f'{closest:.3f} m; test {time.monotonic() - started:.1f} s')


@pytest.mark.slow
def test_robot_follows_a_route_round_a_wall_in_a_latched_then_a_volatile_costmap(
        start_node, ros_node):
    from nav_msgs.msg import OccupancyGrid
    from rclpy.event_handler import PublisherEventCallbacks
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    started = time.monotonic()
    node = ros_node.node
    events = []
    latched = node.create_publisher(
        OccupancyGrid, 'costmap', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                             durability=DurabilityPolicy.TRANSIENT_LOCAL))
    # as Nav2 publishes its costmaps: latched, here once, before the planner starts
    latched.publish(grid_message(wall_grid(), 0.05, (-1.0, -4.0, 0.0)))
    wall = StaticObstacles(polygons=(np.array(WALL),))
    planner, world = start_world(start_node, ros_node, wall, laser=False, route=ROUTE)
    planner.wait_for_output(r'costmap 160 x 160 cells of 0.05 m: \d+ occupied', 10)
    took = run_to_goal(world, planner, 25.0)
    closest = world.closest_to_obstacles()
    assert closest >= STOP_DISTANCE, f'{closest:.3f} m from the wall:\n{summary(world, planner)}'
    # a volatile publisher (no latched publisher left): its grids arrive, with no QoS
    # complaint on either side
    node.destroy_publisher(latched)       # (Publisher.destroy would stall the executor)
    # the planner drops the subscription that took the latched sample (its 1 Hz look)
    ros_node.wait_for(lambda: node.count_subscribers('/costmap') == 1, 10,
                      f'one costmap subscription left:\n{planner.output()}')
    volatile = node.create_publisher(
        OccupancyGrid, 'costmap', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=PublisherEventCallbacks(incompatible_qos=events.append))
    ros_node.wait_for(lambda: volatile.get_subscription_count() == 1, 10,
                      f'the costmap subscription matched:\n{planner.output()}')
    cells = np.zeros((4000, 4000), np.int8)
    cells[:10, :10] = 100
    huge = grid_message(cells, 0.05, (-100.0, -100.0, 0.0))     # 16 MB
    sent = world.now()
    volatile.publish(huge)
    planner.wait_for_output(r'costmap 4000 x 4000 cells of 0.05 m: 100 occupied', 20)
    planner.wait_for_output(r'costmap of 4000 x 4000 cells: pooled to 0.2 m cells', 1)
    world.run(world.now() + 2.0)
    times = [c[0] for c in world.received() if c[0] >= sent]
    gap = max(np.diff([sent, *times, world.now()]))
    assert len(times) >= 10 and gap < 1.5, \
        f'the planner stopped publishing commands ({gap:.2f} s):\n{summary(world, planner)}'
    assert events == [] and 'incompatible' not in planner.output().lower()
    assert_commands_within_limits(world, planner)
    print(f'\n[costmap + route] at the goal after {took:.1f} s, closest to the wall '
          f'{closest:.3f} m; longest gap between commands after the 4000 x 4000 costmap '
          f'{gap:.2f} s; test {time.monotonic() - started:.1f} s')


@pytest.mark.slow
def test_robot_without_a_route_never_touches_a_wall_across_its_way_and_says_why(
        start_node, ros_node):
    started = time.monotonic()
    wall = StaticObstacles(polygons=(np.array([[1.5, -20.0], [1.5, 20.0]]),))
    planner, world = start_world(start_node, ros_node, wall)
    # scans in a frame the planner does not know (a few: best effort): refused, naming it
    for _ in range(5):
        world.scan_pub.publish(scan_message(np.full(BEAMS, 1.0), 'laser_link'))
        time.sleep(0.1)
    # blocked after GOAL_BLOCKED_AFTER_S (10 s) without progress, then in /diagnostics; the
    # robot creeps its last centimetres to the wall, so the 10 s may start 9 s after the goal
    world.run(30.0, lambda w: any(d.get('goal_blocked') for d in w.diags()))
    blocked = [d['goal_blocked'] for d in world.diags() if d.get('goal_blocked')]
    closest = world.closest_to_obstacles()
    assert closest >= STOP_DISTANCE, f'{closest:.3f} m from the wall:\n{summary(world, planner)}'
    assert blocked and re.fullmatch(r'goal blocked: no progress for \d+ s \(\d\.\d\d m to go\), '
                                    r'nobody tracked near the goal, an obstacle 0\.\d\d m from '
                                    r'the robot', blocked[0]), summary(world, planner)
    assert re.search(r'\[WARN\].*goal blocked: no progress', planner.output())
    assert re.search(r"\[WARN\].*scan is in frame 'laser_link', expected 'base_link'",
                     planner.output())
    assert_commands_within_limits(world, planner)
    print(f'\n[scan, no route] stopped {closest:.3f} m from the wall, said why after '
          f'{world.now() - world.goal_time:.1f} s; test {time.monotonic() - started:.1f} s')
