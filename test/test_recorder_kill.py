"""
Recorders stopped by SIGINT, SIGTERM and SIGKILL in the middle of a closed-loop run.

One real-time closed loop (simulator + planner, separate processes) runs while three
recorders record it; then, at the same moment, one gets SIGINT, one SIGTERM and one SIGKILL.
The two closed bags, and the killed one after ``recover_bag``, must read back with the
independent ``mcap`` reader, complete up to the signal (SIGINT, SIGTERM) or up to the last
flushed chunk (SIGKILL, flush_period 1 s).
"""

from __future__ import annotations

from pathlib import Path
import signal
import time

from legible_nav.recording.bag_recovery import recover_bag
import pytest
from ros_harness import mcap_messages
import yaml


pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
FLUSH_PERIOD = 1.0
TOPICS = '[odom, cmd_vel, local_plan, /clock, human/pose, human/odom, human/predicted_path]'
STEADY = ('/odom', '/cmd_vel', '/human/odom')     # published every 0.1 s step


def counts_from_metadata(bag_dir: Path) -> dict[str, int]:
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['rosbag2_bagfile_information']['topics_with_message_count']}


def log_times(messages, topic: str) -> list[int]:
    return [t for name, _, t, _ in messages if name == topic]


def assert_no_holes(times_ns: list[int], what: str) -> None:
    gaps = [(b - a) / 1e9 for a, b in zip(times_ns, times_ns[1:])]
    assert times_ns and max(gaps) < 0.6, (what, max(gaps, default=None))


def test_sigint_sigterm_and_sigkill_mid_run_leave_bags_the_mcap_reader_reads(
        start_node, ros_node, tmp_path):
    simulator = start_node(
        'simulator', '--params-file', str(REPO / 'config' / 'simulator.yaml'),
        '-p', 'mode:=realtime', '-p', 'duration:=0.0', '-p', 'human_mode:=constant_velocity')
    planner = start_node('planner', '--params-file', str(REPO / 'config' / 'planner.yaml'),
                         '-p', 'cmd_vel_stamped:=true')
    signals = {'sigint': signal.SIGINT, 'sigterm': signal.SIGTERM, 'sigkill': signal.SIGKILL}
    recorders = {name: start_node('recorder', '-p', f'output:={tmp_path / name}',
                                  '-p', f'topics:={TOPICS}',
                                  '-p', f'flush_period:={FLUSH_PERIOD}')
                 for name in signals}
    node = ros_node.node
    ros_node.wait_for(lambda: node.count_subscribers('/odom') >= 4 and
                      node.count_subscribers('/cmd_vel') >= 4 and
                      node.count_subscribers('/human/predicted_path') >= 3, 30,
                      'the planner and three recorders to subscribe:\n' +
                      '\n'.join(r.output() for r in recorders.values()) + planner.output())
    for name, recorder in recorders.items():
        recorder.wait_for_output(r'recording /cmd_vel \(', 20)
    time.sleep(3.0)                  # well into the run: several flushes, the robot moving
    sent_ns = {}
    for name, signum in signals.items():
        sent_ns[name] = time.time_ns()
        recorders[name].send_signal(signum)
    status = {name: recorders[name].wait(15) for name in signals}
    assert status == {'sigint': 0, 'sigterm': 0, 'sigkill': -signal.SIGKILL}, \
        {n: (s, recorders[n].output()[-2000:]) for n, s in status.items()}
    assert simulator.running and planner.running

    for name in ('sigint', 'sigterm'):
        bag_dir = tmp_path / name
        messages = mcap_messages(bag_dir)
        counts = {}
        for topic, _, _, _ in messages:
            counts[topic] = counts.get(topic, 0) + 1
        assert counts == counts_from_metadata(bag_dir), name
        for topic in STEADY:
            times = log_times(messages, topic)
            assert_no_holes(times, (name, topic))
            # Everything received up to the signal is in the bag.
            assert (sent_ns[name] - times[-1]) / 1e9 < 0.4, (name, topic)
        assert counts.get('/local_plan', 0) >= 20, counts
        assert any(d.twist.linear.x > 0 for t, _, _, d in messages if t == '/cmd_vel')

    killed = tmp_path / 'sigkill'
    assert not (killed / 'metadata.yaml').exists()
    result = recover_bag(killed)
    messages = mcap_messages(result.output)
    assert result.counts == {t: c for t, c in counts_from_metadata(result.output).items()
                             if c}
    lost_s = []
    for topic in STEADY:
        times = log_times(messages, topic)
        assert_no_holes(times, ('sigkill', topic))
        lost_s.append((sent_ns['sigkill'] - times[-1]) / 1e9)
    print(f'SIGKILL with flush_period {FLUSH_PERIOD:g} s: the last '
          f'{min(lost_s):.2f}-{max(lost_s):.2f} s before the kill were lost; '
          f'{sum(result.counts.values())} messages recovered')
    # Flushed every 1 s, checked every 0.25 s: at most ~1.25 s (+ the 0.1 s step) unflushed.
    assert max(lost_s) <= FLUSH_PERIOD + 0.25 + 0.1 + 0.2, lost_s
