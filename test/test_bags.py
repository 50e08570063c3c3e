"""
legible_nav.recording.bag_*: rosbag2 directories written, read back independently, recovered.

The independent check reads our MCAP files with ``mcap`` + ``mcap_ros2.decoder`` only (no
rosbags, no rclpy); reading is also checked on sqlite3 bags (the other rosbag2 storage) and
on a bag holding a topic whose type the reader cannot decode.
"""

from __future__ import annotations

from pathlib import Path
import shutil
import time

from legible_nav.cli import main as cli_main
from legible_nav.recording.bag_errors import BagError, BagExistsError, UnknownMessageTypeError
from legible_nav.recording.bag_reader import read_bag
from legible_nav.recording.bag_recovery import recover_bag
from legible_nav.recording.bag_types import make_qos, type_hash
from legible_nav.recording.bag_writer import BagWriter
import pytest
from ros_harness import mcap_messages
import yaml


# The message types the nodes publish (README.md, "Running it on a robot") and the recorder
# records.
NODE_TYPES = [
    'nav_msgs/msg/Odometry', 'nav_msgs/msg/Path', 'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/Twist', 'geometry_msgs/msg/TwistStamped',
    'visualization_msgs/msg/MarkerArray', 'diagnostic_msgs/msg/DiagnosticArray',
    'rosgraph_msgs/msg/Clock', 'std_msgs/msg/String', 'sensor_msgs/msg/LaserScan',
    'nav_msgs/msg/OccupancyGrid',
]


def jazzy_serialize(msgtype: str, **fields: object) -> bytes:
    """CDR bytes of a message built with rosbags' Jazzy typestore (ROS-free tests)."""
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    return bytes(store.serialize_cdr(store.types[msgtype](**fields), msgtype))


def write_strings(path: Path, texts: list[str], *, flush_period_s: float | None = None,
                  pause_s: float = 0.0) -> BagWriter:
    """Open a writer and write texts to /chatter at 1000 ns + index."""
    writer = BagWriter(path, flush_period_s=flush_period_s)
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    for k, text in enumerate(texts):
        writer.write('/chatter', 1000 + k, jazzy_serialize('std_msgs/msg/String', data=text))
        if pause_s:
            time.sleep(pause_s)
    return writer


@pytest.mark.ros
def test_messages_serialized_by_rclpy_decode_with_the_independent_mcap_reader(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped, Twist
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    odoms = []
    for k in range(5):
        odom = Odometry()
        odom.header.stamp.sec, odom.header.frame_id, odom.child_frame_id = k, 'odom', 'base'
        odom.pose.pose.position.x, odom.twist.twist.linear.x = 0.5 * k, 1.25
        odoms.append(odom)
    path = PathMsg()
    path.header.frame_id = 'odom'
    for k in range(3):
        pose = PoseStamped()
        pose.pose.position.y = -float(k)
        path.poses.append(pose)
    markers = MarkerArray(markers=[Marker(ns='agents', id=3, type=Marker.CYLINDER, text='r')])
    diag = DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.WARN, name='planner', message='fallback',
        values=[KeyValue(key='qp_failures', value='2')])])
    twist = Twist()
    twist.angular.z = -0.3

    bag_dir = tmp_path / 'bag'
    with BagWriter(bag_dir) as writer:
        writer.add_topic('/odom', 'nav_msgs/msg/Odometry',
                         offered_qos=[make_qos('best_effort')])
        writer.add_topic('/plan', 'nav_msgs/msg/Path')
        writer.add_topic('/markers', 'visualization_msgs/msg/MarkerArray')
        writer.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        writer.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist',
                         offered_qos=[make_qos('reliable', 'transient_local', depth=1)])
        for k, odom in enumerate(odoms):
            writer.write('/odom', 10_000 + k, serialize_message(odom))
        path_bytes = serialize_message(path)  # padding bytes may differ between calls
        writer.write('/plan', 20_000, path_bytes)
        writer.write('/markers', 20_001, serialize_message(markers))
        writer.write('/diagnostics', 20_002, serialize_message(diag))
        writer.write('/cmd_vel', 20_003, serialize_message(twist))

    got = mcap_messages(bag_dir)
    assert [(t, n, ts) for t, n, ts, _ in got] == (
        [('/odom', 'nav_msgs/msg/Odometry', 10_000 + k) for k in range(5)]
        + [('/plan', 'nav_msgs/msg/Path', 20_000),
           ('/markers', 'visualization_msgs/msg/MarkerArray', 20_001),
           ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 20_002),
           ('/cmd_vel', 'geometry_msgs/msg/Twist', 20_003)])
    decoded_odoms = [d for t, _, _, d in got if t == '/odom']
    assert [d.pose.pose.position.x for d in decoded_odoms] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert [d.header.stamp.sec for d in decoded_odoms] == [0, 1, 2, 3, 4]
    assert {(d.header.frame_id, d.child_frame_id, d.twist.twist.linear.x)
            for d in decoded_odoms} == {('odom', 'base', 1.25)}
    by_topic = {t: d for t, _, _, d in got}
    assert [p.pose.position.y for p in by_topic['/plan'].poses] == [0.0, -1.0, -2.0]
    marker = by_topic['/markers'].markers[0]
    assert (marker.ns, marker.id, marker.type, marker.text) == ('agents', 3, Marker.CYLINDER,
                                                                'r')
    status = by_topic['/diagnostics'].status[0]
    assert (status.level, status.message, status.values[0].key, status.values[0].value) == \
        (ord(DiagnosticStatus.WARN), 'fallback', 'qp_failures', '2')
    assert by_topic['/cmd_vel'].angular.z == -0.3

    # Our reader gives the same messages.
    contents = read_bag(bag_dir)
    assert contents.undecodable == {} and contents.warnings == []
    assert [m.pose.pose.position.x for m in contents.decoded('/odom')] == \
        [0.0, 0.5, 1.0, 1.5, 2.0]
    assert contents.timestamps_ns('/odom') == [10_000 + k for k in range(5)]
    assert contents.decoded('/cmd_vel')[0].angular.z == -0.3
    assert contents.messages['/plan'][0].data == path_bytes
    assert contents.topics['/odom'].offered_qos[0].reliability.name == 'BEST_EFFORT'


def test_metadata_yaml_is_rosbag2_version_9_with_counts_hashes_and_qos(tmp_path):
    bag_dir = tmp_path / 'bag'
    writer = write_strings(bag_dir, ['a', 'b', 'c'])
    writer.add_topic('/silent', 'geometry_msgs/msg/Twist',
                     offered_qos=[make_qos('best_effort', 'volatile', depth=5)])
    assert writer.close() == {'/chatter': 3, '/silent': 0}

    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag.mcap']
    assert (bag_dir / 'bag.mcap').is_file()
    assert info['message_count'] == 3
    assert info['starting_time'] == {'nanoseconds_since_epoch': 1000}
    assert info['duration'] == {'nanoseconds': 2}
    assert info['files'] == [{'path': 'bag.mcap', 'message_count': 3, 'duration': {
        'nanoseconds': 2}, 'starting_time': {'nanoseconds_since_epoch': 1000}}]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert topics['/chatter']['message_count'] == 3 and topics['/silent']['message_count'] == 0
    chatter = topics['/chatter']['topic_metadata']
    assert chatter['type'] == 'std_msgs/msg/String'
    assert chatter['serialization_format'] == 'cdr'
    assert chatter['type_description_hash'] == type_hash('std_msgs/msg/String')
    assert chatter['offered_qos_profiles'] == []
    silent_qos = topics['/silent']['topic_metadata']['offered_qos_profiles']
    assert [(q['reliability'], q['durability'], q['history'], q['depth']) for q in silent_qos] \
        == [('best_effort', 'volatile', 'keep_last', 5)]
    # An empty topic does not disturb the independent reader.
    assert [d.data for _, _, _, d in mcap_messages(bag_dir)] == ['a', 'b', 'c']


@pytest.mark.ros
def test_jazzy_typestore_hashes_equal_what_rclpy_advertises(ros_node):
    import importlib
    node = ros_node.node
    for k, msgtype in enumerate(NODE_TYPES):
        package, kind, name = msgtype.split('/')
        node.create_publisher(getattr(importlib.import_module(f'{package}.{kind}'), name),
                              f'/hash_probe_{k}', 1)
        (info,) = node.get_publishers_info_by_topic(f'/hash_probe_{k}')
        assert info.topic_type == msgtype
        assert str(info.topic_type_hash) == type_hash(msgtype), msgtype


def test_close_is_idempotent_and_a_closed_bag_refuses_writes(tmp_path):
    writer = write_strings(tmp_path / 'bag', ['x'])
    assert writer.close() == {'/chatter': 1}
    assert writer.close() == {'/chatter': 1}
    assert writer.closed
    with pytest.raises(BagError, match='closed'):
        writer.write('/chatter', 5000, jazzy_serialize('std_msgs/msg/String', data='late'))
    assert [d.data for _, _, _, d in mcap_messages(tmp_path / 'bag')] == ['x']


def test_an_existing_directory_is_never_overwritten(tmp_path):
    bag_dir = tmp_path / 'bag'
    bag_dir.mkdir()
    (bag_dir / 'keep.txt').write_text('precious')
    with pytest.raises(BagExistsError, match='exists already'):
        BagWriter(bag_dir)
    assert [p.name for p in bag_dir.iterdir()] == ['keep.txt']
    assert (bag_dir / 'keep.txt').read_text() == 'precious'


def test_bad_topics_types_and_timestamps_get_clear_errors(tmp_path):
    with BagWriter(tmp_path / 'bag') as writer:
        with pytest.raises(UnknownMessageTypeError, match='my_pkg/msg/Thing'):
            writer.add_topic('/thing', 'my_pkg/msg/Thing')
        writer.add_topic('/chatter', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='added .* already'):
            writer.add_topic('/chatter', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='add_topic first'):
            writer.write('/nowhere', 1, b'')
        with pytest.raises(ValueError, match='>= 0'):
            writer.write('/chatter', -1, jazzy_serialize('std_msgs/msg/String', data='x'))
        with pytest.raises(ValueError, match='reliability'):
            make_qos('sometimes')
    with pytest.raises(ValueError, match='flush_period_s'):
        BagWriter(tmp_path / 'other', flush_period_s=0.0)
    assert not (tmp_path / 'other').exists()
    assert read_bag(tmp_path / 'bag').topics['/chatter'].message_count == 0


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_reader_decodes_both_rosbag2_storages_and_reports_unknown_types(tmp_path, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    bag_dir = tmp_path / 'bag'
    with Writer(bag_dir, version=9, storage_plugin=plugin) as writer:
        chatter = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
        odd = writer.add_connection('/odd', 'my_pkg/msg/Unknown', msgdef='other_pkg/Missing inner',
                                    rihs01='RIHS01_' + '0' * 64)
        for k, text in enumerate(['Hello world!', 'Hello"world!']):
            writer.write(chatter, 100 + k, jazzy_serialize('std_msgs/msg/String', data=text))
        writer.write(odd, 150, b'\x00\x01\x00\x00\x07\x00\x00\x00')
    contents = read_bag(bag_dir)
    counts = {t: s.message_count for t, s in contents.topics.items()}
    assert counts == {'/chatter': 2, '/odd': 1}
    assert [m.data for m in contents.decoded('/chatter')] == ['Hello world!', 'Hello"world!']
    assert contents.messages['/chatter'][0].timestamp_ns == 100
    # A topic that cannot be decoded is kept as raw bytes and reported, not fatal.
    assert set(contents.undecodable) == {'/odd'}
    assert contents.messages['/odd'][0].message is None and contents.messages['/odd'][0].data


def test_reader_refuses_a_directory_without_metadata_and_points_to_recover(tmp_path):
    writer = write_strings(tmp_path / 'bag', ['x'])
    try:
        with pytest.raises(BagError, match='recover'):
            read_bag(tmp_path / 'bag')
    finally:
        writer.close()
    with pytest.raises(BagError, match='does not exist'):
        read_bag(tmp_path / 'nothing')


def snapshot(bag_dir: Path, dst: Path) -> Path:
    """Copy an open bag's files as they are on disk now: what a SIGKILL would leave."""
    shutil.copytree(bag_dir, dst)
    return dst


def test_without_early_flush_rosbags_keeps_every_message_in_memory(tmp_path):
    writer = write_strings(tmp_path / 'bag', [f'm{k}' for k in range(50)], flush_period_s=None)
    killed = snapshot(tmp_path / 'bag', tmp_path / 'killed')
    writer.close()
    assert not (killed / 'metadata.yaml').exists()
    assert (killed / 'bag.mcap').stat().st_size == 0  # not even the MCAP header is on disk
    result = recover_bag(killed)
    assert result.counts == {}  # all 50 messages were still in rosbags' 1 MiB chunk


def test_flush_period_bounds_what_a_killed_writer_loses(tmp_path):
    period = 0.2
    writer = write_strings(tmp_path / 'bag', [f'm{k}' for k in range(12)],
                           flush_period_s=period, pause_s=0.05)
    time.sleep(period)
    assert writer.flush_if_due()  # the recorder calls this from a timer
    writer.write('/chatter', 5000, jazzy_serialize('std_msgs/msg/String', data='unflushed'))
    killed = snapshot(tmp_path / 'bag', tmp_path / 'killed')
    writer.close()
    assert not (killed / 'metadata.yaml').exists()

    result = recover_bag(killed)
    assert result.output == tmp_path / 'killed_recovered'
    assert result.counts == {'/chatter': 12} and not result.source_was_closed
    recovered = [d.data for _, _, _, d in mcap_messages(result.output)]
    assert recovered == [f'm{k}' for k in range(12)]
    contents = read_bag(result.output)
    assert contents.timestamps_ns('/chatter') == [1000 + k for k in range(12)]
    assert contents.topics['/chatter'].msgtype == 'std_msgs/msg/String'
    assert list(killed.iterdir()) == [killed / 'bag.mcap']  # the source is left as it was


def test_recovery_of_a_file_cut_anywhere_yields_a_prefix_of_the_messages(tmp_path):
    texts = [f'message {k} ' + 'x' * (k % 7) for k in range(40)]
    writer = write_strings(tmp_path / 'bag', texts, flush_period_s=1e-6)  # one chunk each
    writer.close()
    data = (tmp_path / 'bag' / 'bag.mcap').read_bytes()
    previous = -1
    for cut in [*range(0, len(data), max(1, len(data) // 41)), len(data)]:
        cut_dir = tmp_path / f'cut{cut}'
        cut_dir.mkdir()
        (cut_dir / 'bag.mcap').write_bytes(data[:cut])
        result = recover_bag(cut_dir)
        got = [m.message.data for m in read_bag(result.output).messages.get(
            '/chatter', [])]
        assert got == texts[:len(got)], cut
        assert len(got) >= previous, cut
        previous = len(got)
    assert previous == len(texts)


def test_recovering_a_closed_bag_copies_it_and_existing_outputs_are_refused(tmp_path):
    write_strings(tmp_path / 'bag', ['a', 'b']).close()
    result = recover_bag(tmp_path / 'bag', tmp_path / 'copy')
    assert result.counts == {'/chatter': 2} and result.source_was_closed
    assert result.discarded_bytes == 0
    with pytest.raises(BagExistsError):
        recover_bag(tmp_path / 'bag', tmp_path / 'copy')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='no .mcap'):
        recover_bag(tmp_path / 'empty')


def test_command_line_info_and_recover(tmp_path, capsys):
    writer = write_strings(tmp_path / 'bag', ['a', 'b', 'c'])
    writer.flush()
    snapshot(tmp_path / 'bag', tmp_path / 'killed')
    writer.close()
    assert cli_main(['bag', 'info', str(tmp_path / 'bag')]) == 0
    assert '/chatter  std_msgs/msg/String  3' in capsys.readouterr().out
    assert cli_main(['bag', 'info', str(tmp_path / 'killed')]) == 1
    assert 'recover' in capsys.readouterr().err
    assert cli_main(['bag', 'recover', str(tmp_path / 'killed'), '-o', str(tmp_path / 'r')]) == 0
    assert 'recovered 3 messages' in capsys.readouterr().out
    assert read_bag(tmp_path / 'r').topics['/chatter'].message_count == 3
