"""The viewer: headless frames that show the agents, and keyboard driving of the human."""

import math
from pathlib import Path
import time

import numpy as np
import pytest


pytestmark = pytest.mark.ros

ROBOT = [2.0, 0.0, 0.0, 0.5]
HUMAN = [8.0, 0.0, math.pi, 0.5]


def _pixels_near(image: np.ndarray, rgb, tol: float = 0.04) -> np.ndarray:
    """(row, col) of the pixels within tol of an RGB colour."""
    return np.argwhere(np.all(np.abs(image[:, :, :3] - np.asarray(rgb)) < tol, axis=2))


def test_headless_viewer_draws_the_robot_and_the_human(start_node, ros_node, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv
    from matplotlib.image import imread
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    frames = tmp_path / 'frames'
    viewer = start_node('viewer', '-p', 'headless:=true', '-p', f'frames_dir:={frames}',
                        '-p', 'view:=[-1.0, 11.0, -3.0, 3.0]', '-p', 'frame_rate:=10.0',
                        '-p', 'save_rate:=10.0')
    node = ros_node.node
    odom = node.create_publisher(Odometry, 'odom', 10)
    human = node.create_publisher(PoseStamped, 'human/pose', 10)
    plan = node.create_publisher(PathMsg, 'local_plan', 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    goal = node.create_publisher(PoseStamped, 'goal_pose', latched)

    def publish():
        stamp = node.get_clock().now().to_msg()
        odom.publish(conv.state_to_odometry(ROBOT, stamp, 'odom', 'base_link'))
        human.publish(conv.state_to_pose(HUMAN, stamp, 'odom'))
        line = np.array([[2.0 + 0.1 * k, 0.05 * k, 0.0, 0.5] for k in range(26)])
        plan.publish(conv.states_to_path(line, stamp, 'odom'))

    node.create_timer(0.1, publish)
    ros_node.wait_for(lambda: odom.get_subscription_count() > 0, 30,
                      f'the viewer:\n{viewer.output()}')
    goal.publish(conv.goal_to_pose([10.0, 0.0, 0.0], node.get_clock().now().to_msg(), 'odom'))
    # Frames as they are written (10 a second; fewer on a loaded machine: CI drew 4 in 1.5 s
    # once), until one drawn after the data arrived shows both (or the deadline passes).
    white = np.ones(3)
    deadline = time.monotonic() + 20
    while True:
        written = sorted(frames.glob('frame_*.png'))
        if len(written) >= 5:
            image = imread(written[-2])  # the newest may still be being written
            robot_disc = _pixels_near(image, 0.5 * np.array(conv.ROBOT_COLOR) + 0.5 * white)
            human_disc = _pixels_near(image, 0.5 * np.array(conv.HUMAN_COLOR) + 0.5 * white)
            if len(robot_disc) > 300 and len(human_disc) > 300:
                break
        if time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert len(written) >= 5, viewer.output()
    assert len(robot_disc) > 300 and len(human_disc) > 300, (len(robot_disc), len(human_disc))
    # The robot (x = 2 m) is drawn left of the human (x = 8 m), both on the centre line.
    width = image.shape[1]
    assert robot_disc[:, 1].mean() < 0.4 * width < 0.6 * width < human_disc[:, 1].mean()
    assert abs(robot_disc[:, 0].mean() - human_disc[:, 0].mean()) < 5
    assert len(_pixels_near(image, conv.ROBOT_COLOR)) > 50      # plan, heading, goal star
    assert viewer.running


def _axes_interior(image: np.ndarray) -> np.ndarray:
    """Return the image inside the axes' frame (the black spines), without labels or ticks."""
    black = np.all(image[:, :, :3] < 0.05, axis=2)
    rows = np.flatnonzero(black.mean(axis=1) > 0.5)
    cols = np.flatnonzero(black.mean(axis=0) > 0.5)
    return image[rows.min() + 2:rows.max() - 1, cols.min() + 2:cols.max() - 1]


def _frames(directory: Path) -> list[Path]:
    return sorted(directory.glob('frame_*.png'))


def test_headless_frames_are_bounded_by_save_rate_and_max_frames(start_node, tmp_path):
    # Defaults: 1 frame per second, at most MAX_FRAMES; and a small explicit cap.
    default_dir, capped_dir = tmp_path / 'default', tmp_path / 'capped'
    default = start_node('viewer', '-p', 'headless:=true', '-p', f'frames_dir:={default_dir}')
    capped = start_node('viewer', '-p', 'headless:=true', '-p', f'frames_dir:={capped_dir}',
                        '-p', 'save_rate:=4.0', '-p', 'max_frames:=3')
    capped.wait_for_output(r'3 frames written \(max_frames\): writing no more', 30)
    default.wait_for_output(r'headless', 30)
    started = time.monotonic()
    first = len(_frames(default_dir))
    time.sleep(2.5)
    during = time.monotonic() - started
    # Redrawn at frame_rate 10 Hz, written at 1 Hz: at most one frame per second passed.
    assert len(_frames(default_dir)) - first <= during + 1, default.output()
    assert len(_frames(capped_dir)) == 3 and capped.running, capped.output()
    for viewer in (default, capped):
        log = viewer.output()
        assert 'no keyboard: no display' in log and 'keys drive' not in log, log
    assert '(1 per s, at most 3600)' in default.output()
    assert '(4 per s, at most 3)' in capped.output()


def test_keys_drive_the_human_with_one_twist_per_press(ros_env, ros_node):
    from geometry_msgs.msg import Twist
    from legible_nav.nodes.viewer import ViewerNode
    import rclpy
    from rclpy.context import Context

    received: list[tuple[float, float]] = []
    ros_node.node.create_subscription(
        Twist, 'human/cmd_vel', lambda m: received.append((m.linear.x, m.angular.z)), 10)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']),
               args=['--ros-args', '-p', 'headless:=true', '-p', 'speed_step:=0.25'])
    viewer = ViewerNode(context=context)
    try:
        ros_node.wait_for(lambda: viewer.teleop_pub.get_subscription_count() > 0, 20,
                          'the test subscription')
        for key in ('up', 'up', 'w', 'left', 'd', 'd', 'q', ' '):
            viewer.on_key(key)
            time.sleep(0.05)
        ros_node.wait_for(lambda: len(received) >= 7, 10, 'the key presses')
    finally:
        viewer.destroy_node()
        rclpy.try_shutdown(context=context)
    assert received == [(0.25, 0.0), (0.5, 0.0), (0.75, 0.0), (0.75, 0.2), (0.75, 0.0),
                        (0.75, -0.2), (0.0, 0.0)]      # 'q' is not a driving key


def test_headless_viewer_draws_the_simulators_obstacles_scan_and_route(start_node, tmp_path):
    from legible_nav.nodes import conversions as conv
    from legible_nav.nodes.viewer import OBSTACLE_GREY, ROUTE_COLOR, SCAN_COLOR
    from matplotlib.image import imread
    from scipy.ndimage import distance_transform_edt

    room = Path(__file__).parent / 'data' / 'obstacle_room.yaml'
    frames = tmp_path / 'frames'
    viewer = start_node('viewer', '-p', 'headless:=true', '-p', f'frames_dir:={frames}',
                        '-p', 'view:=[-2.0, 10.0, -4.0, 3.0]', '-p', 'save_rate:=10.0')
    # Turned and off the origin: the scan, in the robot's frame, is placed with its pose.
    sim = start_node('simulator', '-p', f'scenario:={room}', '-p', 'mode:=realtime',
                     '-p', 'human_mode:=constant_velocity', '-p', 'duration:=0.0',
                     '-p', 'robot_start:=[0.5, -0.5, 0.6, 0.0]')
    sim.wait_for_output('costmap: 240 x 140 cells', 30)
    viewer.wait_for_output('headless', 30)
    # Under load the costmap, scan and route reach the viewer at different times: look at
    # frames as they are written until one has all three drawn (or the deadline passes).
    deadline = time.monotonic() + 45
    while True:
        written = _frames(frames)
        if len(written) >= 2:
            image = _axes_interior(imread(written[-2]))    # (the newest may be being written)
            grey = np.zeros(image.shape[:2], bool)
            grey[tuple(_pixels_near(image, [OBSTACLE_GREY] * 3).T)] = True
            scan = _pixels_near(image, SCAN_COLOR, tol=0.1)
            route = _pixels_near(image, ROUTE_COLOR, tol=0.1)
            if grey.sum() > 2000 and len(scan) > 50 and len(route) > 50:
                break
        if time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert len(written) >= 2, viewer.output()
    person = np.zeros_like(grey)
    person[tuple(_pixels_near(image, 0.5 * np.array(conv.HUMAN_COLOR) + 0.5).T)] = True
    # The box, the pillar and the 10 m wall as occupied cells; the wall spans the most.
    assert grey.sum() > 2000, grey.sum()
    rows, cols = np.nonzero(grey)
    wall = rows >= rows.max() - 3              # (orange returns drawn over parts of it)
    assert np.ptp(cols[wall]) > 0.6 * np.ptp(cols), (np.ptp(cols[wall]), np.ptp(cols))
    # Each laser return is drawn on an obstacle's cells or on the person's disc.
    assert len(scan) > 50 and len(route) > 50, (len(scan), len(route))
    to_grey = distance_transform_edt(~grey)[tuple(scan.T)]
    to_person = distance_transform_edt(~person)[tuple(scan.T)]
    assert np.all(np.minimum(to_grey, to_person) <= 4), np.minimum(to_grey, to_person).max()
    assert np.count_nonzero(to_person <= 4) > 5 and np.count_nonzero(to_grey <= 2) > 40
    # The route runs from the robot's start (x = 0) to its goal (x = 8): 8 of the 12 m.
    assert np.ptp(route[:, 1]) > 0.5 * np.ptp(cols), np.ptp(route[:, 1])
    assert viewer.running and sim.running, viewer.output() + sim.output()
