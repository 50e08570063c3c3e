"""
Messages <-> arrays (legible_nav.nodes.conversions, legible_nav.core.planar), without DDS.

The exactness tests pin down why a lockstep ROS run can equal the in-process episode: every
state crosses the wire unchanged, and the simulator turns cmd_vel back into the control the
in-process episode applies.
"""

import dataclasses
import math

from legible_nav.core import planar
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import head_on
from legible_nav.sim.world import run_episode, World
import numpy as np
import pytest


# ROS 2 message packages (no graph, no DDS); the module is skipped where they are missing.
conv = pytest.importorskip('legible_nav.nodes.conversions', reason='ROS 2 messages needed')
geometry = pytest.importorskip('geometry_msgs.msg')
Quaternion, Twist, TwistStamped = geometry.Quaternion, geometry.Twist, geometry.TwistStamped
DiagnosticStatus = pytest.importorskip('diagnostic_msgs.msg').DiagnosticStatus
Marker = pytest.importorskip('visualization_msgs.msg').Marker
Time = pytest.importorskip('builtin_interfaces.msg').Time

STAMP = Time(sec=3, nanosec=200_000_000)


def _level_of(status) -> int:
    """Return the level of a DiagnosticStatus as an int (rclpy gives bytes)."""
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def test_every_heading_survives_the_quaternion_round_trip_to_the_last_bit():
    rng = np.random.default_rng(0)
    yaws = np.concatenate([rng.uniform(-2 * math.pi, 2 * math.pi, 5000),
                           rng.uniform(-1e-3, 1e-3, 500),
                           [0.0, math.pi, -math.pi, 2 * math.pi, 1e-300, 0.1 * 7]])
    misses = [y for y in yaws if planar.quaternion_yaw(0.0, 0.0, *planar.yaw_to_zw(y)) != y]
    assert misses == []
    # The plain (sin, cos)(yaw / 2) encoding is not exact: the search is what makes it so.
    plain = sum(2 * math.atan2(math.sin(y / 2), math.cos(y / 2)) != y for y in yaws)
    assert plain > 100


def test_encoded_quaternions_are_unit_and_the_right_rotation():
    for yaw in np.linspace(-2 * math.pi, 2 * math.pi, 101):
        q = conv.yaw_to_quaternion(yaw)
        assert abs(math.hypot(q.z, q.w) - 1.0) < 1e-15
        assert (q.x, q.y) == (0.0, 0.0)
        assert abs(math.atan2(2 * q.w * q.z, 1 - 2 * q.z ** 2) - planar.unwrap_yaw(
            math.remainder(yaw, 2 * math.pi), 0.0)) < 1e-12


def test_yaw_of_a_general_rotation_and_bad_quaternions():
    # 90 deg about z after 30 deg of roll: yaw pi/2 (z-y-x Euler angles).
    roll, yaw = math.radians(30), math.pi / 2
    q = Quaternion(x=math.sin(roll / 2) * math.cos(yaw / 2),
                   y=math.sin(roll / 2) * math.sin(yaw / 2),
                   z=math.cos(roll / 2) * math.sin(yaw / 2),
                   w=math.cos(roll / 2) * math.cos(yaw / 2))
    assert conv.quaternion_to_yaw(q) == pytest.approx(yaw, abs=1e-12)
    with pytest.raises(conv.InvalidMessage, match='not finite'):
        conv.quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=float('nan'), w=1.0))
    with pytest.raises(conv.InvalidMessage, match='norm'):
        conv.quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0))


def test_unwrap_keeps_headings_continuous_and_exact():
    assert planar.unwrap_yaw(-math.pi + 0.1, math.pi - 0.05) == pytest.approx(math.pi + 0.1)
    assert planar.unwrap_yaw(0.3, None) == 0.3
    exact = 3.0000000000000004
    assert planar.unwrap_yaw(exact, 2.9) == exact      # no arithmetic when already close
    assert planar.unwrap_yaw(0.2, 4 * math.pi) == pytest.approx(0.2 + 4 * math.pi)


def test_odometry_round_trip_and_frame_check():
    state = np.array([1.25, -3.5, 2.9, 0.7])
    msg = conv.state_to_odometry(state, STAMP, 'odom', 'base_link', omega=0.3)
    assert msg.child_frame_id == 'base_link' and msg.twist.twist.angular.z == 0.3
    assert np.array_equal(conv.odometry_to_state(msg, 'odom'), state)
    assert np.array_equal(conv.odometry_to_state(msg, '/odom'), state)   # tf2 style
    with pytest.raises(conv.InvalidMessage, match="frame 'odom', expected 'map'"):
        conv.odometry_to_state(msg, 'map')
    msg.pose.pose.position.x = float('inf')
    with pytest.raises(conv.InvalidMessage, match='not finite'):
        conv.odometry_to_state(msg, 'odom')
    msg = conv.state_to_odometry([1e7, 0.0, 0.0, 0.0], STAMP, 'odom', 'base_link')
    with pytest.raises(conv.InvalidMessage, match='absurd'):
        conv.odometry_to_state(msg)


def test_track_speed_from_a_body_or_a_world_frame_twist():
    state = [4.0, 1.0, math.pi / 3, 0.9]
    pose = conv.state_to_pose(state, STAMP, 'odom')
    body = conv.state_to_twist(state, STAMP, 'human/base_link')
    assert np.array_equal(conv.pose_twist_to_state(pose, body, 'odom'), state)
    world = TwistStamped()
    world.header.frame_id = 'odom'
    world.twist.linear.x = 0.9 * math.cos(math.pi / 3)
    world.twist.linear.y = 0.9 * math.sin(math.pi / 3)
    assert conv.pose_twist_to_state(pose, world, 'odom')[3] == pytest.approx(0.9, abs=1e-12)
    assert conv.pose_twist_to_state(pose, None, 'odom')[3] == 0.0
    pose.header.frame_id = 'map'
    with pytest.raises(conv.InvalidMessage, match='frame'):
        conv.pose_twist_to_state(pose, body, 'odom')


def test_goal_pose_keeps_its_heading():
    goal = conv.goal_from_pose(conv.goal_to_pose([10.0, 0.0, math.pi], STAMP, 'odom'))
    assert goal.tolist() == [10.0, 0.0, math.pi]
    assert conv.goal_to_pose([1.0, 2.0], STAMP, 'odom').pose.orientation.w == 1.0


def test_commands_as_twist_or_twist_stamped():
    plain = conv.command_message(0.4, -0.2, stamped=False)
    assert isinstance(plain, Twist) and conv.command_from_message(plain) == (0.4, -0.2)
    stamped = conv.command_message(0.4, -0.2, stamped=True, stamp=STAMP, frame_id='base_link')
    assert isinstance(stamped, TwistStamped)
    assert conv.stamp_to_ns(stamped.header.stamp) == 3_200_000_000
    assert conv.command_from_message(stamped) == (0.4, -0.2)
    plain.angular.z = float('nan')
    with pytest.raises(conv.InvalidMessage, match='not finite'):
        conv.command_from_message(plain)


def test_stamps_convert_exactly():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 123 * 100_000_000, 2**62):
        assert conv.stamp_to_ns(conv.ns_to_stamp(ns)) == ns


def test_plan_path_round_trip_with_step_stamps():
    states = np.array([[0.0, 0.0, 0.0, 0.5], [0.05, 0.0, 3.1, 0.6], [0.1, 0.01, 3.2, 0.7]])
    path = conv.states_to_path(states, STAMP, 'odom', dt=0.1)
    assert [conv.stamp_to_ns(p.header.stamp) for p in path.poses] == \
        [3_200_000_000, 3_300_000_000, 3_400_000_000]
    assert np.array_equal(conv.path_to_xy_yaw(path), states[:, :3])


def test_scene_markers_show_discs_goals_and_status():
    header = conv.Header(stamp=STAMP, frame_id='odom')
    markers = conv.scene_markers(header, [0.0, 0.0, 0.0, 0.0], [10.0, 0.0, 0.0],
                                 {'human': [8.0, 0.5, math.pi, 1.0]},
                                 {'human': [0.0, 0.0, math.pi]}, {}, 0.5, 'planning: ok')
    by_ns = {(m.ns, m.id): m for m in markers.markers}
    assert markers.markers[0].action == Marker.DELETEALL
    assert by_ns[('robot', 0)].scale.x == 1.0 and by_ns[('humans', 0)].pose.position.x == 8.0
    assert by_ns[('status', 0)].text == 'planning: ok'
    assert by_ns[('human_goals', 0)].type == Marker.ARROW
    assert not any(m.ns == 'held' for m in markers.markers)


def test_scene_markers_draw_a_held_obstacle_as_a_disc_of_its_own_radius():
    header = conv.Header(stamp=STAMP, frame_id='odom')
    markers = conv.scene_markers(header, [0.0, 0.0, 0.0, 0.0], [10.0, 0.0, 0.0], {}, {}, {},
                                 0.5, 'planning: ok', held={'human': [6.0, 0.2, 1.3]})
    (held,) = [m for m in markers.markers if m.ns == 'held']
    assert held.type == Marker.CYLINDER and held.scale.x == held.scale.y == 2.6
    assert (held.pose.position.x, held.pose.position.y) == (6.0, 0.2)


def test_diagnostics_round_trip():
    arr = conv.diagnostic_array(STAMP, 'planner: legible_nav planner', 1, 'fallback',
                                {'plans': 3, 'planning_ms_max': 12.5, 'last': None})
    status = arr.status[0]
    assert _level_of(status) == _level_of(DiagnosticStatus(level=DiagnosticStatus.WARN)) == 1
    assert conv.diagnostic_values(status) == {'plans': '3', 'planning_ms_max': '12.5',
                                              'last': ''}


def test_cmd_vel_round_trip_gives_back_the_planner_control():
    world = World(head_on(0), 'constant_velocity')
    for v0, a in ((0.0, 1.5), (0.7, -0.3), (1.4, 0.99), (0.2, -1.5)):
        v_cmd = v0 + a * world.dt                      # what the planner publishes
        u = world.velocity_command_control(v_cmd, 0.25, v0)
        assert u[0] == 0.25 and u[1] == pytest.approx(a, abs=1e-12)
    assert world.velocity_command_control(9.0, 5.0, 0.0).tolist() == [1.0, 1.5]   # clipped


class MessagePolicy:
    """The 'ours' planner fed through exactly what the ROS nodes send and receive."""

    def __init__(self) -> None:
        self.policy = make_robot_policy('ours')
        self.previous: dict[str, float] = {}

    def reset(self) -> None:
        self.policy.reset()
        self.previous = {}

    def _unwrap(self, key, yaw):
        self.previous[key] = planar.unwrap_yaw(yaw, self.previous.get(key))
        return self.previous[key]

    def plan(self, obs):
        odom = conv.state_to_odometry(obs.robot_state, STAMP, 'odom', 'base_link')
        robot = conv.odometry_to_state(odom, 'odom')
        robot[2] = self._unwrap('robot', robot[2])
        humans = []
        for i, h in enumerate(obs.human_states):
            state = conv.pose_twist_to_state(conv.state_to_pose(h, STAMP, 'odom'),
                                             conv.state_to_twist(h, STAMP, 'human/base_link'),
                                             'odom')
            state[2] = self._unwrap(i, state[2])
            humans.append(state)
        goals = [conv.goal_from_pose(conv.goal_to_pose(g, STAMP, 'odom'))
                 for g in obs.human_goals]
        obs = dataclasses.replace(
            obs, robot_state=robot, human_states=np.array(humans), human_goals=np.array(goals),
            robot_goal=conv.goal_from_pose(conv.goal_to_pose(obs.robot_goal, STAMP, 'odom')))
        # run_episode applies result.unicycle_command() as the simulator applies cmd_vel.
        return self.policy.plan(obs)


def test_an_episode_through_the_messages_equals_the_in_process_episode_bit_for_bit():
    # In head-on:150 the human turns past pi: headings beyond +-pi cross the wire too.
    scenario = dataclasses.replace(head_on(150), duration=2.0)
    plain = run_episode(scenario, make_robot_policy('ours'), 'ibr', seed=3)
    wired = run_episode(scenario, MessagePolicy(), 'ibr', seed=3)
    assert np.array_equal(plain.robot_states, wired.robot_states)
    assert np.array_equal(plain.human_states, wired.human_states)


def _path(points, orientation=None):
    from nav_msgs.msg import Path
    msg = Path()
    msg.header.frame_id = 'odom'
    for x, y in points:
        pose = conv.goal_to_pose([x, y, 0.7], STAMP, 'odom')
        if orientation is not None:
            pose.pose.orientation = orientation
        msg.poses.append(pose)
    return msg


def test_a_route_takes_the_positions_and_the_last_heading_or_else_its_last_direction():
    points, heading = conv.route_from_path(_path([(0.0, 0.0), (1.0, 0.0), (1.0, 2.0)]), 'odom')
    np.testing.assert_array_equal(points, [[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    assert heading == pytest.approx(0.7)
    zero = Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)         # a planner's unset orientation
    _, heading = conv.route_from_path(_path([(0.0, 0.0), (1.0, 0.0), (1.0, 2.0)], zero),
                                      'odom')
    assert heading == pytest.approx(math.pi / 2)
    assert conv.route_from_path(_path([(3.0, 4.0)], zero), 'odom')[1] is None
    assert conv.route_from_path(_path([]), 'odom')[0].shape == (0, 2)
    with pytest.raises(conv.InvalidMessage, match=r"plan is in frame 'odom', expected 'map'"):
        conv.route_from_path(_path([(0.0, 0.0)]), 'map')
    with pytest.raises(conv.InvalidMessage, match='plan pose 1 of 2 is not finite'):
        conv.route_from_path(_path([(0.0, 0.0), (math.nan, 0.0)]), 'odom')


def test_a_scan_frame_is_the_robot_frame_or_the_named_scan_frame_at_its_pose():
    assert conv.scan_pose_on_robot('/base_link', 'base_link', '', (1.0, 2.0, 3.0)) == \
        (0.0, 0.0, 0.0)
    assert conv.scan_pose_on_robot('laser', 'base_link', 'laser', (1.0, 2.0, 3.0)) == \
        (1.0, 2.0, 3.0)
    with pytest.raises(conv.InvalidMessage, match=r"scan is in frame 'laser', expected "
                       r"'base_link' \(parameter robot_frame; set scan_frame and scan_pose"):
        conv.scan_pose_on_robot('laser', 'base_link', '', (0.0, 0.0, 0.0))


def test_scan_and_grid_geometry_is_checked():
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import LaserScan

    scan = LaserScan(angle_min=-1.0, angle_increment=0.5, range_min=0.1, range_max=5.0)
    scan.ranges = [1.0, math.nan, math.inf]
    data = conv.scan_data(scan)
    assert data.ranges.dtype == np.float32 and np.isnan(data.ranges[1])
    scan.angle_increment = math.nan
    with pytest.raises(conv.InvalidMessage, match='scan geometry is not finite'):
        conv.scan_data(scan)
    grid = OccupancyGrid()
    grid.header.frame_id = 'odom'
    grid.info.width, grid.info.height, grid.info.resolution = 3, 2, 0.1
    grid.info.origin.orientation.w = 1.0
    grid.data = [0, 100, -1, 0, 0, 50]
    cells = conv.grid_data(grid, 'odom').cells
    np.testing.assert_array_equal(cells, [[0, 100, -1], [0, 0, 50]])
    grid.info.width = 4
    with pytest.raises(conv.InvalidMessage, match=r'costmap has 6 cells, not width x height'):
        conv.grid_data(grid, 'odom')
    grid.info.width, grid.info.resolution = 3, 0.0
    with pytest.raises(conv.InvalidMessage, match='costmap resolution 0.0 m is not > 0'):
        conv.grid_data(grid, 'odom')
