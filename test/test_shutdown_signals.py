"""
Two shutdown signals in quick succession: the node still finishes its clean shutdown.

A terminal's double Ctrl-C, a SIGTERM right after the SIGINT, or a launcher and a terminal
both signalling send a second signal while the node shuts down -- during the spin's last
wake-up, the clean-up, or the interpreter's exit, which takes a few hundred ms after the
clean-up. Each node under test is a separate process; pairs 10-300 ms apart cover all three.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import time

import pytest
from ros_harness import mcap_messages, NodeProcess
import yaml


pytestmark = pytest.mark.ros

TEST_DIR = Path(__file__).resolve().parent
INT, TERM = signal.SIGINT, signal.SIGTERM
#: (first, second, seconds between them)
PAIRS = [(INT, TERM, 0.01), (INT, TERM, 0.05), (INT, TERM, 0.1), (INT, TERM, 0.15),
         (INT, TERM, 0.3), (INT, INT, 0.05), (INT, INT, 0.15), (TERM, TERM, 0.1)]


def _signal_pair(process, first, second, gap: float) -> int | None:
    process.send_signal(first)
    time.sleep(gap)
    process.send_signal(second)
    return process.wait(15.0)


def test_recorder_closes_its_bag_when_a_second_signal_follows_the_first(
        start_node, ros_node, tmp_path):
    from nav_msgs.msg import Odometry

    odom = ros_node.node.create_publisher(Odometry, '/odom', 10)
    ros_node.node.create_timer(0.01, lambda: odom.publish(Odometry()))
    recorders = [start_node('recorder', '-p', f'output:={tmp_path / f"bag_{k}"}',
                            '-p', 'topics:=[odom]') for k in range(len(PAIRS))]
    for recorder in recorders:
        recorder.wait_for_output(r'recording /odom \(', 30)
    time.sleep(0.5)                       # messages in every bag
    for k, ((first, second, gap), recorder) in enumerate(zip(PAIRS, recorders)):
        what = f'{first.name} then {second.name} {gap * 1e3:g} ms later'
        assert _signal_pair(recorder, first, second, gap) == 0, (what, recorder.output())
        bag = tmp_path / f'bag_{k}'
        assert (bag / 'metadata.yaml').exists(), (what, recorder.output())
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
        counts = {t['topic_metadata']['name']: t['message_count'] for t in
                  info['rosbag2_bagfile_information']['topics_with_message_count']}
        messages = mcap_messages(bag)          # the independent reader opens the bag
        assert counts['/odom'] == len(messages) > 10, (what, counts, len(messages))
        assert f'{first.name}: shutting down' in recorder.output(), what


def _slow_cleanup_node(ros_env, tmp_path, name: str) -> NodeProcess:
    env = dict(ros_env, PYTHONPATH=os.pathsep.join([str(TEST_DIR), ros_env['PYTHONPATH']]))
    return NodeProcess('slow_cleanup_node', env=env, log_path=tmp_path / f'{name}.log',
                       cwd=tmp_path).start()


def test_a_signal_during_a_slow_clean_up_is_noted_and_a_third_one_forces_the_exit(
        ros_env, tmp_path):
    patient = _slow_cleanup_node(ros_env, tmp_path, 'patient')
    forced = _slow_cleanup_node(ros_env, tmp_path, 'forced')
    try:
        for node in (patient, forced):
            node.wait_for_output('spinning', 30)
        for node in (patient, forced):
            node.send_signal(INT)
        for node in (patient, forced):
            node.wait_for_output('cleaning up', 10)
            node.send_signal(TERM)
        forced.wait_for_output('SIGTERM during the shutdown', 10)
        forced.send_signal(INT)
        assert forced.wait(15.0) == -INT, forced.output()
        assert patient.wait(15.0) == 0, patient.output()
    finally:
        for node in (patient, forced):
            node.stop()
    for node in (patient, forced):
        assert 'SIGTERM during the shutdown: finishing it cleanly (one more signal forces ' \
            'the exit)' in node.output(), node.output()
    assert 'clean-up done' in patient.output()
    log = forced.output()
    assert 'SIGINT (signal 3): exiting now, before the clean shutdown is done' in log, log
    assert 'clean-up done' not in log


def test_planner_shuts_down_cleanly_when_a_second_signal_follows_the_first(start_node):
    pairs = PAIRS[::2] + [PAIRS[-1]]
    planners = [start_node('planner') for _ in pairs]
    for planner in planners:
        planner.wait_for_output(r'\[planner\]', 60)
    time.sleep(0.5)
    for (first, second, gap), planner in zip(pairs, planners):
        what = f'{first.name} then {second.name} {gap * 1e3:g} ms later'
        assert _signal_pair(planner, first, second, gap) == 0, (what, planner.output())
        assert f'{first.name}: shutting down' in planner.output(), (what, planner.output())
