"""
The recorder node, run as its own process over real DDS, checked with the mcap reader.

The test process publishes known messages (reliable, best-effort, transient-local and mixed
publishers), stops the recorder the way users do (SIGINT, SIGTERM; SIGKILL for a crash) and
reads the bag with ``mcap`` + ``mcap_ros2.decoder`` only.
"""

from __future__ import annotations

from pathlib import Path
import re
import signal
import time

from legible_nav.recording.bag_reader import read_bag
from legible_nav.recording.bag_recovery import recover_bag
import numpy as np
import pytest
from ros_harness import mcap_messages, param_args
import yaml


pytestmark = pytest.mark.ros


def qos(reliable: bool = True, latched: bool = False, depth: int = 10):
    """Make a publisher QoS profile."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def wait_subscribed(ros_node, *publishers, timeout: float = 15.0) -> None:
    """Wait until the recorder has subscribed to what each publisher publishes."""
    for pub in publishers:
        ros_node.wait_for(lambda p=pub: p.get_subscription_count() > 0, timeout,
                          f'the recorder to subscribe to {pub.topic_name}')


def wait_delivered(*publishers, settle_s: float = 0.5) -> None:
    """Wait for reliable publishers' acknowledgements, then a moment for best-effort ones."""
    from rclpy.duration import Duration
    for pub in publishers:
        assert pub.wait_for_all_acked(Duration(seconds=5)), pub.topic_name
    time.sleep(settle_s)


def metadata(bag_dir: Path) -> dict:
    """Load the rosbag2_bagfile_information of a closed bag."""
    text = (bag_dir / 'metadata.yaml').read_text()
    return yaml.safe_load(text)['rosbag2_bagfile_information']


def counts_in(info: dict) -> dict[str, int]:
    """Topic -> message count from metadata.yaml."""
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


def odometry(x: float):
    """Make an Odometry message with a recognisable x."""
    from nav_msgs.msg import Odometry
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
    msg.pose.pose.position.x = x
    return msg


def test_sigint_closes_the_bag_with_every_message_of_mixed_qos_publishers(
        start_node, ros_node, tmp_path):
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from std_msgs.msg import String
    node = ros_node.node
    # Latched before the recorder exists: only a transient-local subscription gets it.
    metrics_pub = node.create_publisher(String, '/episode/metrics', qos(latched=True))
    metrics_pub.publish(String(data='{"success": true}'))
    odom_pub = node.create_publisher(type(odometry(0.0)), '/odom', qos())
    pose_pub = node.create_publisher(PoseStamped, '/human/pose', qos(reliable=False))
    twist_reliable = node.create_publisher(TwistStamped, '/human/twist', qos())
    twist_best_effort = node.create_publisher(TwistStamped, '/human/twist', qos(False))

    bag_dir = tmp_path / 'bags' / 'run'
    t_start = time.time_ns()
    recorder = start_node('recorder', *param_args({
        'output': bag_dir,
        'topics': ['odom', 'human/pose', 'human/twist', 'episode/metrics', 'cmd_vel']}))
    wait_subscribed(ros_node, metrics_pub, odom_pub, pose_pub, twist_reliable,
                    twist_best_effort)
    for k in range(10):
        odom_pub.publish(odometry(0.1 * k))
        pose = PoseStamped()
        pose.header.frame_id, pose.pose.position.y = 'odom', float(k)
        pose_pub.publish(pose)
        for offset, pub in ((0.0, twist_reliable), (100.0, twist_best_effort)):
            if k < 5:
                twist = TwistStamped()
                twist.twist.linear.x = offset + k
                pub.publish(twist)
        time.sleep(0.01)
    wait_delivered(odom_pub, twist_reliable)

    # An impatient double Ctrl-C: the second one must not tear the bag being closed.
    recorder.send_signal(signal.SIGINT)
    time.sleep(0.03)
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(10.0) == 0, recorder.output()
    t_end = time.time_ns()
    assert recorder.signals_sent == [signal.SIGINT, signal.SIGINT]
    log = recorder.output()
    assert f'bag closed: {bag_dir}' in log
    assert '/odom: 10' in log and '/human/pose: 10' in log
    assert 'never published: /cmd_vel' in log

    info = metadata(bag_dir)
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert counts_in(info) == {'/episode/metrics': 1, '/odom': 10, '/human/pose': 10,
                               '/human/twist': 10}
    offered = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
               for t in info['topics_with_message_count']}
    assert [q['durability'] for q in offered['/episode/metrics']] == ['transient_local']
    assert [q['reliability'] for q in offered['/human/pose']] == ['best_effort']
    twist_offers = sorted(q['reliability'] for q in offered['/human/twist'])
    assert twist_offers == ['best_effort', 'reliable']
    assert 'recording /human/twist (geometry_msgs/msg/TwistStamped, best_effort' in log

    got = mcap_messages(bag_dir)
    by_topic: dict[str, list] = {}
    for topic, _, stamp, decoded in got:
        assert t_start <= stamp <= t_end  # receive time, from the recorder's (system) clock
        by_topic.setdefault(topic, []).append(decoded)
    assert [m.data for m in by_topic['/episode/metrics']] == ['{"success": true}']
    assert [round(m.pose.pose.position.x, 9) for m in by_topic['/odom']] == \
        [round(0.1 * k, 9) for k in range(10)]
    assert {m.child_frame_id for m in by_topic['/odom']} == {'base_link'}
    assert [m.pose.position.y for m in by_topic['/human/pose']] == [float(k) for k in range(10)]
    twists = [m.twist.linear.x for m in by_topic['/human/twist']]
    assert sorted(twists) == [0.0, 1.0, 2.0, 3.0, 4.0, 100.0, 101.0, 102.0, 103.0, 104.0]
    stamps = [stamp for _, _, stamp, _ in got]
    assert stamps == sorted(stamps)


def test_sigterm_closes_the_bag_and_relative_names_follow_the_namespace(
        start_node, ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    node = ros_node.node
    own_odom = node.create_publisher(type(odometry(0.0)), '/robot1/odom', qos())
    other_odom = node.create_publisher(type(odometry(0.0)), '/odom', qos())
    diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', qos())

    bag_dir = tmp_path / 'ns_bag'
    recorder = start_node('recorder', '-r', '__ns:=/robot1', *param_args({
        'output': bag_dir, 'topics': ['odom', '/diagnostics'], 'discovery_period': 0.2}))
    wait_subscribed(ros_node, own_odom, diagnostics)
    for k in range(8):
        own_odom.publish(odometry(float(k)))
        other_odom.publish(odometry(-1.0))
        if k % 3 == 0:
            diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(name=f'd{k}')]))
    wait_delivered(own_odom, diagnostics)
    assert other_odom.get_subscription_count() == 0  # /odom is not the recorder's odom

    assert recorder.stop(signal.SIGTERM) == 0, recorder.output()
    assert recorder.signals_sent == [signal.SIGTERM]
    assert counts_in(metadata(bag_dir)) == {'/robot1/odom': 8, '/diagnostics': 3}
    got = mcap_messages(bag_dir)
    assert [d.pose.pose.position.x for t, _, _, d in got if t == '/robot1/odom'] == \
        [float(k) for k in range(8)]
    assert [d.status[0].name for t, _, _, d in got if t == '/diagnostics'] == ['d0', 'd3', 'd6']
    assert read_bag(bag_dir).decoded('/robot1/odom')[7].pose.pose.position.x == 7.0


@pytest.mark.parametrize('case', ['existing_output', 'bad_period'])
def test_invalid_output_or_parameter_exits_non_zero_with_a_clear_message(
        start_node, tmp_path, case):
    bag_dir = tmp_path / 'old_bag'
    bag_dir.mkdir()
    (bag_dir / 'metadata.yaml').write_text('precious\n')
    if case == 'existing_output':
        params, expected = {'output': bag_dir}, f"parameter output = '{bag_dir}'.*exists"
    else:
        params = {'output': tmp_path / 'new_bag', 'discovery_period': -1.0}
        expected = 'parameter discovery_period = -1.0 is outside the allowed range'
    recorder = start_node('recorder', *param_args(params))
    assert recorder.wait(20.0) == 2, recorder.output()
    assert recorder.signals_sent == []
    assert re.search('recorder: invalid parameter: ' + expected, recorder.output()), \
        recorder.output()
    assert 'Traceback' not in recorder.output()
    assert (bag_dir / 'metadata.yaml').read_text() == 'precious\n'
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith('bag')) == ['old_bag']


def test_sigkill_loses_at_most_about_one_flush_period_and_the_rest_recovers(
        start_node, ros_node, tmp_path):
    node = ros_node.node
    odom_pub = node.create_publisher(type(odometry(0.0)), '/odom', qos())
    bag_dir = tmp_path / 'killed'
    recorder = start_node('recorder', *param_args({'output': bag_dir, 'topics': ['odom'],
                                                   'flush_period': 1.0}))
    wait_subscribed(ros_node, odom_pub)
    rate_hz, sent = 20.0, 50
    for k in range(sent):
        odom_pub.publish(odometry(float(k)))
        time.sleep(1.0 / rate_hz)
    wait_delivered(odom_pub, settle_s=0.0)
    assert recorder.kill() == -signal.SIGKILL
    assert not (bag_dir / 'metadata.yaml').exists()

    result = recover_bag(bag_dir)
    kept = result.counts.get('/odom', 0)
    lost = sent - kept
    print(f'SIGKILL at {rate_hz:g} Hz: {kept} of {sent} messages recovered, {lost} lost '
          f'({lost / rate_hz:.2f} s of data)')
    # Flush every 1 s, checked every 0.25 s: at most ~1.25 s of messages are unflushed.
    assert 0 <= lost <= 1.25 * rate_hz + 2
    got = mcap_messages(result.output)
    assert [d.pose.pose.position.x for _, _, _, d in got] == [float(k) for k in range(kept)]


def test_a_later_best_effort_publisher_makes_the_recorder_resubscribe(
        start_node, ros_node, tmp_path):
    from geometry_msgs.msg import PoseStamped
    node = ros_node.node
    reliable = node.create_publisher(PoseStamped, '/human/pose', qos())
    bag_dir = tmp_path / 'resub'
    recorder = start_node('recorder', *param_args({
        'output': bag_dir, 'topics': ['human/pose'], 'discovery_period': 0.2}))
    wait_subscribed(ros_node, reliable)

    def pose(x: float) -> PoseStamped:
        msg = PoseStamped()
        msg.pose.position.x = x
        return msg

    for k in range(3):
        reliable.publish(pose(float(k)))
    wait_delivered(reliable, settle_s=0.3)
    best_effort = node.create_publisher(PoseStamped, '/human/pose', qos(reliable=False))
    wait_subscribed(ros_node, best_effort)  # only a best-effort subscription matches it
    time.sleep(0.3)
    for k in range(3):
        reliable.publish(pose(10.0 + k))
        best_effort.publish(pose(20.0 + k))
        time.sleep(0.01)
    wait_delivered(reliable)
    assert recorder.stop() == 0, recorder.output()
    assert 're-subscribing' in recorder.output()
    xs = [d.pose.position.x for _, _, _, d in mcap_messages(bag_dir)]
    assert xs[:3] == [0.0, 1.0, 2.0]
    assert sorted(xs[3:]) == [10.0, 11.0, 12.0, 20.0, 21.0, 22.0]


def test_use_sim_time_stamps_messages_with_the_simulated_clock(
        start_node, ros_node, tmp_path):
    from rosgraph_msgs.msg import Clock
    node = ros_node.node
    clock_pub = node.create_publisher(Clock, '/clock', qos())
    odom_pub = node.create_publisher(type(odometry(0.0)), '/odom', qos())
    sim_start_ns = 1_000 * 10**9
    ticks = [0]

    def tick() -> None:
        stamp = sim_start_ns + ticks[0] * 50_000_000
        ticks[0] += 1
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(stamp, 10**9)
        clock_pub.publish(msg)

    node.create_timer(0.05, tick)
    # No output parameter: the default bags/run_<UTC time> in the working directory (tmp_path).
    recorder = start_node('recorder', *param_args({'topics': ['odom', '/clock'],
                                                   'use_sim_time': True}))
    wait_subscribed(ros_node, odom_pub)
    time.sleep(0.5)  # the recorder's time source has seen /clock by now
    for k in range(5):
        odom_pub.publish(odometry(float(k)))
        time.sleep(0.02)
    wait_delivered(odom_pub)
    assert recorder.stop() == 0, recorder.output()
    sim_now_ns = sim_start_ns + ticks[0] * 50_000_000
    (bag_dir,) = (tmp_path / 'bags').iterdir()
    assert re.fullmatch(r'run_\d{8}T\d{6}Z', bag_dir.name)
    assert f'bag closed: bags/{bag_dir.name}' in recorder.output()
    got = mcap_messages(bag_dir)
    odom_stamps = [stamp for topic, _, stamp, _ in got if topic == '/odom']
    assert len(odom_stamps) == 5
    assert all(sim_start_ns <= s <= sim_now_ns for s in odom_stamps), odom_stamps
    assert any(topic == '/clock' for topic, _, _, _ in got)


def stamp(message) -> int:
    """Return the header stamp of a decoded message in nanoseconds."""
    return message.header.stamp.sec * 10**9 + message.header.stamp.nanosec


def test_the_simulators_scan_costmap_and_route_are_recorded_one_scan_in_scan_every(
        start_node, ros_node, tmp_path):
    from legible_nav.core.obstacles import StaticObstacles
    from legible_nav.sim.occupancy_map import occupancy_map
    from legible_nav.sim.scenarios import parse_scenario

    room_file = Path(__file__).parent / 'data' / 'obstacle_room.yaml'
    bag_dir = tmp_path / 'room_bag'
    sim = start_node('simulator', *param_args({
        'scenario': room_file, 'mode': 'realtime', 'human_mode': 'constant_velocity',
        'duration': 0.0}))
    recorder = start_node('recorder', *param_args({
        'output': bag_dir, 'topics': ['odom', 'scan', 'costmap', 'plan'], 'scan_every': 3,
        'discovery_period': 0.2}))
    recorder.wait_for_output(r'recording /scan \(sensor_msgs/msg/LaserScan, best_effort, '
                             r'volatile, one message in 3\)', 30)
    recorder.wait_for_output(r'recording /costmap \(nav_msgs/msg/OccupancyGrid, reliable, '
                             r'transient_local\)', 10)
    time.sleep(2.0)                           # about 20 states and scans
    assert recorder.stop() == 0, recorder.output()
    assert sim.running, sim.output()

    by_topic: dict[str, list] = {}
    for topic, _, _, decoded in mcap_messages(bag_dir):
        by_topic.setdefault(topic, []).append(decoded)
    room = parse_scenario(str(room_file))
    # The latched costmap and route, recorded although published before the recorder came.
    (costmap,), (plan,) = by_topic['/costmap'], by_topic['/plan']
    grid = occupancy_map(StaticObstacles(room.obstacle_points(), room.obstacle_polygons()),
                         0.05, 1.0)
    assert (costmap.info.width, costmap.info.height) == (grid.width, grid.height)
    assert list(costmap.data) == grid.cells.ravel().tolist()
    assert [(p.pose.position.x, p.pose.position.y) for p in plan.poses] == list(room.route)
    # Every state's odom is recorded; of the scans, one per three states.
    states = [stamp(m) for m in by_topic['/odom']]
    # (a state's scan is sent just before it: the last scan may beat its state to the stop)
    scans = [stamp(m) for m in by_topic['/scan'] if states[0] <= stamp(m) <= states[-1]]
    assert len(states) >= 12 and len(scans) >= 4, (len(states), len(scans))
    assert set(scans) <= set(states)
    steps = np.diff([states.index(s) for s in scans])
    assert np.all(steps == 3), steps
    assert all(len(m.ranges) == 360 and m.header.frame_id == 'base_link'
               for m in by_topic['/scan'])
