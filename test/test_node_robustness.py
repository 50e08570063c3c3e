"""
The planner node under failures of its inputs, as separate processes over DDS.

Odometry and the human track come from their own processes (``fake_source`` below, a tiny
rclpy node) so that they can die the way a driver does, by SIGKILL. The test process sends
the goal, listens to ``cmd_vel``, the predictions and ``/diagnostics``, changes parameters
through the node's parameter services and floods every input.
"""

from __future__ import annotations

import math
from pathlib import Path
import re
import sys
import textwrap
import time

import pytest
from test_planner_node import FakeWorld, HUMAN


pytestmark = pytest.mark.ros

ODOM_TIMEOUT = 0.5
HUMAN_TIMEOUT = 0.5
HUMAN_DROP_TIMEOUT = 1.5
PERIOD = 0.1                      # 10 Hz planner
DELIVERY_SLACK = 0.25             # s: DDS delivery and scheduling on two loaded cores

# Publishes what a robot driver (what:=odom) or a people tracker (what:=human) would, at
# 20 Hz, the same states as test_planner_node.FakeWorld.
FAKE_SOURCE = textwrap.dedent("""
    import rclpy
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from nav_msgs.msg import Odometry
    from legible_nav.nodes import conversions as conv
    from test_planner_node import HUMAN, ROBOT

    rclpy.init()
    node = rclpy.create_node('fake_source')
    what = node.declare_parameter('what', 'odom').value
    if what == 'odom':
        pub = node.create_publisher(Odometry, 'odom', 10)
        def tick():
            stamp = node.get_clock().now().to_msg()
            pub.publish(conv.state_to_odometry(ROBOT, stamp, 'odom', 'base_link'))
    else:
        pose_pub = node.create_publisher(PoseStamped, 'human/pose', 10)
        twist_pub = node.create_publisher(TwistStamped, 'human/twist', 10)
        def tick():
            stamp = node.get_clock().now().to_msg()
            pose_pub.publish(conv.state_to_pose(HUMAN, stamp, 'odom'))
            twist_pub.publish(conv.state_to_twist(HUMAN, stamp, 'human/base_link'))
    node.create_timer(0.05, tick)
    print(f'publishing {what}', flush=True)
    rclpy.spin(node)
""")


@pytest.fixture
def start_source(start_node, tmp_path: Path, ros_env):
    """Start a fake_source process publishing 'odom' or 'human'."""
    (tmp_path / 'fake_source.py').write_text(FAKE_SOURCE)
    ros_env['PYTHONPATH'] = f"{Path(__file__).parent}:{ros_env['PYTHONPATH']}"

    def start(what: str):
        source = start_node(f'source_{what}', '-p', f'what:={what}', module='fake_source')
        source.wait_for_output(f'publishing {what}', 20)
        return source
    return start


def start_planner(start_node, ros_node, **params):
    """Start the planner with short timeouts; a FakeWorld that publishes only the goal."""
    args = ['-p', f'odom_timeout:={ODOM_TIMEOUT}', '-p', f'human_timeout:={HUMAN_TIMEOUT}',
            '-p', f'human_drop_timeout:={HUMAN_DROP_TIMEOUT}']
    for name, value in params.items():
        args += ['-p', f'{name}:={value}']
    planner = start_node('planner', *args)
    world = FakeWorld(ros_node)
    world.publish_odom = world.publish_human = False
    ros_node.wait_for(lambda: ros_node.node.count_subscribers('/odom') > 0 and
                      ros_node.node.count_publishers('/cmd_vel') > 0, 30,
                      f'the planner to start:\n{planner.output()}')
    return planner, world


def wait_diag_after(world, start: int, condition, timeout: float, what: str) -> dict:
    """Wait for a /diagnostics status from index start on (newer than an event) to match."""
    world.ros.wait_for(lambda: any(condition(d) for d in list(world.diagnostics)[start:]),
                       timeout, what)
    return next(d for d in reversed(list(world.diagnostics)[start:]) if condition(d))


def wait_moving(world, planner, after: float, timeout: float = 20.0) -> None:
    world.ros.wait_for(lambda: any(v > 0 for t, v, _ in world.commands if t > after),
                       timeout, f'a moving command:\n{planner.output()}')


def test_killed_odometry_stops_the_robot_in_time_and_a_killed_tracker_ages_out(
        start_node, ros_node, start_source):
    planner, world = start_planner(start_node, ros_node)
    odom = start_source('odom')
    human = start_source('human')
    world.send_goal()
    wait_moving(world, planner, 0.0)
    world.wait_for_diag(lambda d: d.get('humans_modelled') == 'human', 10, 'the human modelled')

    # The tracker dies: constant-velocity prediction after human_timeout, then held as an
    # obstacle where last seen (no prediction) after human_drop_timeout.
    human.kill()
    t_human = time.monotonic()
    mark = len(world.diagnostics)
    wait_diag_after(world, mark, lambda d: d.get('agents_constant_velocity') == 'human' and
                    d.get('humans_modelled') == '', 5, 'the stale human as peripheral')
    cv = world.predictions[-1]
    xs = [p.pose.position.x for p in cv.poses]
    ys = [p.pose.position.y for p in cv.poses]
    steps = [b - a for a, b in zip(xs, xs[1:])]
    # Straight on at the last speed and heading (HUMAN: 0.8 m/s toward -x), from where the
    # human would be by now.
    assert all(y == pytest.approx(HUMAN[1], abs=1e-9) for y in ys), ys
    assert all(s == pytest.approx(-HUMAN[3] * PERIOD, abs=1e-6) for s in steps), steps
    assert xs[0] < HUMAN[0] - HUMAN[3] * HUMAN_TIMEOUT + 1e-6
    wait_diag_after(world, mark, lambda d: d.get('agents_constant_velocity') == '' and
                    d.get('humans_modelled') == '' and d.get('agents_held') == 'human' and
                    d['mode'] == 'planning', 5, 'the stale human held as an obstacle')
    t_held = time.monotonic()
    assert t_held - t_human >= HUMAN_DROP_TIMEOUT
    n_predictions = len(world.predictions)
    time.sleep(0.5)
    assert len(world.predictions) == n_predictions, 'a held track is still predicted'

    # The odometry driver dies: zero velocity within odom_timeout + one period.
    odom.kill()
    t_kill = time.monotonic()
    ros_node.wait_for(lambda: world.commands_since(t_kill + 1.5), 5, 'commands go on')
    deadline = t_kill + ODOM_TIMEOUT + PERIOD + DELIVERY_SLACK
    late = world.commands_since(deadline)
    assert len(late) >= 5 and all(v == 0.0 and w == 0.0 for _, v, w in late), late
    first_zero = next(t for t, v, w in world.commands_since(t_kill) if v == 0.0 and w == 0.0)
    print(f'odometry SIGKILL -> first zero command after {first_zero - t_kill:.3f} s '
          f'(odom_timeout {ODOM_TIMEOUT} s, period {PERIOD} s)')
    assert first_zero - t_kill <= ODOM_TIMEOUT + PERIOD + DELIVERY_SLACK
    planner.wait_for_output(r'zero velocity: odometry is \d+\.\d+ s old', 5)

    # The driver comes back: planning again.
    mark = len(world.diagnostics)
    start_source('odom')
    wait_moving(world, planner, time.monotonic())
    wait_diag_after(world, mark, lambda d: d['mode'] == 'planning', 5, 'planning again')
    assert planner.running, planner.output()


def test_goal_in_an_unknown_frame_is_refused_and_the_robot_keeps_still(
        start_node, ros_node, start_source):
    from legible_nav.nodes import conversions as conv
    from test_planner_node import GOAL

    planner, world = start_planner(start_node, ros_node)
    start_source('odom')
    stamp = ros_node.node.get_clock().now().to_msg()
    world.goal_pub.publish(conv.goal_to_pose(GOAL, stamp, 'map'))
    planner.wait_for_output(r"goal_pose: .*frame 'map', expected 'odom'", 15)
    t0 = time.monotonic()
    time.sleep(1.0)
    cmds = world.commands_since(t0)
    assert len(cmds) >= 5 and all(v == 0.0 and w == 0.0 for _, v, w in cmds), cmds
    diag = wait_diag_after(world, len(world.diagnostics), lambda d: 'no goal' in d['reason'],
                           5, 'still no goal')
    assert int(diag['rejected_inputs']) >= 1 and diag['mode'] == 'waiting_for_input'
    world.send_goal()                     # the same goal in the right frame is taken
    wait_moving(world, planner, time.monotonic())


class ParameterClient:
    """The planner's set/get parameter services, called from the test node."""

    def __init__(self, ros) -> None:
        from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
        self.ros = ros
        node = ros.node
        self.set = node.create_client(SetParameters, '/planner/set_parameters')
        self.atomic = node.create_client(SetParametersAtomically,
                                         '/planner/set_parameters_atomically')
        self.get = node.create_client(GetParameters, '/planner/get_parameters')
        for client in (self.set, self.atomic, self.get):
            assert client.wait_for_service(timeout_sec=20), client.srv_name

    def _call(self, client, request):
        # Setting the same values again is harmless, so a lost reply is asked for again.
        return self.ros.call(client, request, 10, f'{client.srv_name} to answer')

    def set_parameters(self, **values) -> list:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[
            Parameter(name.replace('__', '.'), value=v).to_parameter_msg()
            for name, v in values.items()])
        return self._call(self.set, request).results

    def set_atomically(self, **values):
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter
        request = SetParametersAtomically.Request(parameters=[
            Parameter(name.replace('__', '.'), value=v).to_parameter_msg()
            for name, v in values.items()])
        return self._call(self.atomic, request).result

    def values(self, *names: str) -> list:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        answer = self._call(self.get, GetParameters.Request(names=list(names)))
        return [parameter_value_to_python(v) for v in answer.values]


def test_runtime_parameter_changes_are_validated_then_applied_or_refused_with_a_reason(
        start_node, ros_node, start_source):
    planner, world = start_planner(start_node, ros_node)
    start_source('odom')
    world.send_goal()
    wait_moving(world, planner, 0.0)
    params = ParameterClient(ros_node)
    ros_node.wait_for(lambda: len(world.plans) > 0, 5, 'a plan')
    assert len(world.plans[-1].poses) == 26

    # Applied: a core tunable (the horizon of the next plans) and a node parameter.
    (result,) = params.set_parameters(horizon=10)
    assert result.successful, result.reason
    n_plans = len(world.plans)
    ros_node.wait_for(lambda: len(world.plans) > n_plans + 2, 5, 'plans after the change')
    assert len(world.plans[-1].poses) == 11
    planner.wait_for_output(r'parameters set: horizon = 10', 5)

    # Refused, with the reason, and nothing changed: rclpy's descriptor range, the
    # operator's limits (fixed at start-up by default), the node's own rules, a read-only
    # parameter, an undeclared one.
    refusals = {
        'ego__markup': (3.0, r'markup|range'),
        'limits__v_max': (3.0, r"limits\.v_max is one of the robot's limits .*"
                               r'allow_runtime_limit_changes'),
        'safety__enabled': (False, r'safety\.enabled .*fixed at start-up'),
        'rate_hz': (20.0, r'restart'),
        # accepted, the rate would drop to about 3 Hz: refused with what it would cost
        'horizon': (400, r'^horizon 400 would take about \d+ ms a planning step .*80 ms '
                         r'deadline: the rate would not hold; the longest horizon served'),
        'method': ('oc', r'read-only|read only'),
        # rclpy's own answer reads "undeclared parameter(s): []"
        'limits__vmax': (3.0, r"'limits\.vmax' is not declared .*'limits\.v_max'"),
    }
    for name, (value, reason) in refusals.items():
        (result,) = params.set_parameters(**{name: value})
        assert not result.successful, name
        assert re.search(reason, result.reason), (name, result.reason)
    result = params.set_atomically(human_timeout=2.0, human_drop_timeout=1.0)
    assert not result.successful and 'human_drop_timeout' in result.reason, result.reason
    assert params.values('ego.markup', 'limits.v_max', 'rate_hz', 'method', 'human_timeout',
                         'human_drop_timeout', 'horizon') == \
        [1.05, 1.5, 10.0, 'ours', HUMAN_TIMEOUT, HUMAN_DROP_TIMEOUT, 10]
    planner.wait_for_output(r'parameter change refused: .*v_max', 5)

    # A node parameter with a visible effect: the goal tolerance stops the robot.
    (result,) = params.set_parameters(goal_tolerance=50.0)
    assert result.successful, result.reason
    wait_diag_after(world, len(world.diagnostics), lambda d: d['mode'] == 'stopped' and
                    'goal reached' in d['reason'], 5, 'stopped by the new goal tolerance')
    t0 = time.monotonic()
    time.sleep(0.5)
    assert all(v == 0.0 for _, v, _ in world.commands_since(t0))
    assert planner.running, planner.output()


def test_a_burst_of_a_thousand_messages_per_input_leaves_planning_time_in_its_p95(
        start_node, ros_node):
    from geometry_msgs.msg import PoseStamped
    from legible_nav.nodes import conversions as conv
    from test_planner_node import GOAL, ROBOT

    # The fixed inputs' burst, without people discovery: its graph check once a second
    # adds about 2 ms to the steps planned during such a burst (a known cost, see
    # docs/reliability.md B6), which this 3 s baseline's p95 does not always cover.
    planner, world = start_planner(start_node, ros_node, people_namespace="''")
    world.publish_odom = world.publish_human = True
    node = ros_node.node
    human_goal = [-10.0, 0.2, math.pi]
    goal_pub = node.create_publisher(PoseStamped, 'human/goal_pose', 10)
    ros_node.wait_for(lambda: goal_pub.get_subscription_count() > 0, 10, 'human/goal_pose')
    goal_pub.publish(conv.goal_to_pose(human_goal, node.get_clock().now().to_msg(), 'odom'))
    world.send_goal()
    wait_moving(world, planner, 0.0)
    start = world.wait_for_diag(lambda d: int(d.get('plans', 0)) >= 10, 20, '10 plans')
    # The baseline: the same scene, the same inputs at their normal 20 Hz, for 3 s.
    time.sleep(3.0)
    before = wait_diag_after(world, len(world.diagnostics), lambda d: True, 5, 'diagnostics')

    # 1,000 messages on every input within about a second, from this process.
    n, sent = 1000, 0
    t0 = time.monotonic()
    for k in range(n):
        stamp = node.get_clock().now().to_msg()
        world.odom_pub.publish(conv.state_to_odometry(ROBOT, stamp, 'odom', 'base_link'))
        world.goal_pub.publish(conv.goal_to_pose(GOAL, stamp, 'odom'))
        world.pose_pub.publish(conv.state_to_pose(HUMAN, stamp, 'odom'))
        world.twist_pub.publish(conv.state_to_twist(HUMAN, stamp, 'human/base_link'))
        goal_pub.publish(conv.goal_to_pose(human_goal, stamp, 'odom'))
        sent += 5
        lag = t0 + (k + 1) / n - time.monotonic()
        if lag > 0:
            time.sleep(lag)
    burst_s = time.monotonic() - t0
    time.sleep(1.2)             # the next 1 Hz diagnostics count every plan of the burst
    after = wait_diag_after(world, len(world.diagnostics),
                            lambda d: int(d['plans']) > int(before['plans']) + 5, 5,
                            'diagnostics after the burst')

    def window_mean(a: dict, b: dict, key: str) -> float:
        """Return the mean of key over the plans between two cumulative reports."""
        na, nb = int(a['plans']), int(b['plans'])
        return (float(b[key]) * nb - float(a[key]) * na) / (nb - na)

    n0, n1 = int(before['plans']), int(after['plans'])
    base_mean, burst_mean = (window_mean(start, before, 'planning_ms_mean'),
                             window_mean(before, after, 'planning_ms_mean'))
    base_cpu, burst_cpu = (window_mean(start, before, 'planning_cpu_ms_mean'),
                           window_mean(before, after, 'planning_cpu_ms_mean'))
    base_cpu_p95 = float(before['planning_cpu_ms_p95'])
    rate = len(world.commands_since(t0)) / (time.monotonic() - t0)
    print(f'burst: {sent} messages in {burst_s:.2f} s; {n1 - n0} plans since the baseline, '
          f'wall mean {burst_mean:.1f} ms vs baseline {base_mean:.1f} ms, CPU mean '
          f'{burst_cpu:.1f} ms vs baseline {base_cpu:.1f} ms (p95 {base_cpu_p95:.1f} ms); '
          f'cmd_vel {rate:.1f} Hz')
    assert burst_s < 2.0, f'could not send the burst fast enough ({burst_s:.2f} s)'
    # The planning thread's CPU time, not its wall time: on two cores this process's burst
    # and the DDS threads delivering it take CPU from the planner (wall time), which says
    # nothing about what planning itself does with the burst. A mean against a 95th
    # percentile, with a quarter more for the static scene's planning time alternating
    # between two levels (about 8 and 13 ms here) for seconds at a time.
    assert burst_cpu <= 1.25 * base_cpu_p95, (burst_cpu, base_cpu_p95)
    assert rate >= 7.0, f'the burst slowed the planner to {rate:.1f} Hz'
    assert planner.running, planner.output()


def test_rss_growth_compares_minute_one_with_the_end_and_episodes_by_peak():
    from legible_nav.recording.soak import rss_growth
    rows = [{'time_s': t, 'name': name, 'pid': pid, 'rss_kb': kb} for t, name, pid, kb in [
        ('0', 'planner', '5', '1000'), ('61', 'planner', '5', '90000'),
        ('300', 'planner', '5', '92048'),
        ('10', 'simulator_0', '7', '80000'), ('20', 'simulator_0', '7', '81000'),
        ('70', 'simulator_1', '8', '81024'), ('290', 'simulator_9', '9', '82048')]]
    growth = rss_growth(rows)
    assert growth['planner']['growth_mb'] == pytest.approx(2048 / 1024)
    assert growth['planner']['from_s'] == 61.0
    assert growth['simulator']['processes'] == 3
    assert growth['simulator']['growth_mb'] == pytest.approx(1024 / 1024)


def test_node_scripts_default_to_localhost_discovery_in_a_domain_of_their_own():
    scripts = Path(__file__).resolve().parents[1] / 'scripts'
    for name in ('run_episode.sh', 'hitl.sh', 'soak.sh'):
        text = (scripts / name).read_text()
        assert 'source "$(dirname "${BASH_SOURCE[0]}")/common.sh"' in text, name
        # The defaults are exported before the first node starts (by either starter).
        starts = [text.find(call) for call in ('\nln_start ', '\nln_start_recorder_and_planner ')]
        first_start = min(i for i in starts if i >= 0)
        assert 0 < text.index('\nln_ros_defaults\n') < first_start, name


def test_soak_script_runs_the_closed_loop_and_reports_times_overruns_and_rss(
        ros_env, tmp_path):
    import json
    import subprocess
    repo = Path(__file__).resolve().parents[1]
    env = dict(ros_env, LEGIBLE_NAV_VENV=str(Path(sys.executable).parents[1]),
               LN_SOAK_SAMPLE_S='1')
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE')     # the script's default must apply
    done = subprocess.run(['bash', str(repo / 'scripts' / 'soak.sh'), '--minutes', '0.05',
                           '--out', str(tmp_path / 'soak')], capture_output=True, text=True,
                          timeout=120, env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"ROS_DOMAIN_ID={ros_env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" \
        in done.stderr
    report = json.loads((tmp_path / 'soak' / 'soak.json').read_text())
    assert report['episodes'] >= 1 and report['plans'] >= 50
    assert report['planning_ms']['p95'] > 0 and report['deadline_overruns'] >= 0
    assert {'planner', 'recorder', 'simulator'} <= set(report['rss'])
    assert report['rss']['planner']['samples'] >= 2
    assert (tmp_path / 'soak' / 'bag' / 'metadata.yaml').exists()
    bad = subprocess.run(['bash', str(repo / 'scripts' / 'soak.sh'), '--minutes', 'ten'],
                         capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path)
    assert bad.returncode == 2 and '--minutes M is required' in bad.stderr
