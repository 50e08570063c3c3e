"""
Never drive into a person, with the shipped config/planner.yaml, over DDS.

The planner node runs as its own process with ``--params-file config/planner.yaml`` and
nothing else, as a new user would run it. The test process plays the rest of the robot
with code of its own, not the package's simulator:

- a **robot base** (``SafetyWorld``) that takes ``cmd_vel`` as given, integrates the unicycle
  x' = v cos th, y' = v sin th, th' = omega on its own 20 Hz timer over the wall time that
  passed, and publishes nav_msgs/Odometry (``odom`` -> ``base_link``, twist linear.x = its
  speed, or a scripted wrong speed);
- a **people tracker** that publishes ``human/pose`` and ``human/twist`` in ``odom`` at 20 Hz
  from a scripted motion, with no ``human/goal_pose``, and can turn its messages bad (NaN, the
  wrong frame) or stop while the person stays where they are.

The robot starts at rest at the origin heading +x, its goal (10, 0) is latched on
``goal_pose``. Every case checks the closest approach, centre to centre, computed from the
base's pose and the person's true position (closest point between 20 Hz samples), that
every command is within the default limits (0 <= v <= 1.5 m/s, |omega| <= 1 rad/s), and
progress where there is room to pass (the goal reached, or the person passed). One case per
row of the issue "Never drive into a person: safe by default".
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import threading
import time
from typing import Callable

import pytest
from ros_harness import robot_stack_publishers


pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]

REPO = Path(__file__).resolve().parents[1]
PLANNER_YAML = str(REPO / 'config' / 'planner.yaml')
GOAL = (10.0, 0.0, 0.0)
V_MIN, V_MAX, OMEGA_MAX = 0.0, 1.5, 1.0      # the default limits
LIMIT_TOLERANCE = 1e-9                       # round-off of a double through the wire
STOP_RADIUS = 0.8                            # safety.stop_radius, the default
GOAL_REACHED = 0.5                           # m from the goal counts as there
GOAL_TIME = 20.0                             # s of wall time to get there
PASS_TIME = 15.0                             # s to go round a person on the way (the issue's)
CLEARANCE = 0.9                              # m kept from a person it goes round (the issue's)
TICK = 0.05                                  # the base's and the tracker's period (s)
HOLD_TIME = 10.0                             # s a track gone bad is held as an obstacle

# A person's true state [x, y, yaw, v] at t seconds after the start (SafetyWorld.begin).
Motion = Callable[[float], list[float]]


def standing(x: float, y: float, yaw: float) -> Motion:
    """Return the motion of a person standing still at (x, y) facing yaw."""
    return lambda t: [x, y, yaw, 0.0]


def walking(x: float, y: float, yaw: float, speed: float) -> Motion:
    """Return the motion of a person walking a straight line from (x, y), never yielding."""
    return lambda t: [x + speed * t * math.cos(yaw), y + speed * t * math.sin(yaw), yaw, speed]


def closest_between(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Return the smallest norm on the segment from offset a to offset b (both linear)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    span = dx * dx + dy * dy
    s = 0.0 if span == 0.0 else min(1.0, max(0.0, -(a[0] * dx + a[1] * dy) / span))
    return math.hypot(a[0] + s * dx, a[1] + s * dy)


@dataclass
class Sample:
    """The base's pose and speed and the person's true position at t (s after the goal)."""

    t: float
    x: float
    y: float
    th: float
    v: float
    px: float
    py: float

    @property
    def distance(self) -> float:
        """Centre to centre, robot to person (m)."""
        return math.hypot(self.x - self.px, self.y - self.py)

    @property
    def to_goal(self) -> float:
        """Robot to goal (m)."""
        return math.hypot(self.x - GOAL[0], self.y - GOAL[1])


class SafetyWorld:
    """The test's robot base and people tracker, on the test's rclpy node (20 Hz timer)."""

    def __init__(self, ros, person: Motion | None, *,
                 track: Callable[[float], str] = lambda t: 'valid',
                 odom_speed: Callable[[float, float], float] = lambda t, v: v) -> None:
        """
        Start the base and the tracker.

        track(t) says what the tracker publishes at t: 'valid', 'nan' (NaN poses), 'map'
        (poses in frame map), 'silent' (nothing) or 'none' (no person at all: person None);
        odom_speed(t, v) is the speed the odometry reports when the base moves at v.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import TwistStamped

        self.ros = ros
        self.node = node = ros.node
        self.person, self.track, self.odom_speed = person, track, odom_speed
        self.lock = threading.Lock()
        self.x = self.y = self.th = 0.0       # the base's true pose
        self.command = (0.0, 0.0)             # the last finite (v, omega), followed as given
        self.t0: float | None = None          # monotonic time the scripts started
        self.goal_time: float | None = None   # s after t0 the goal was sent
        self.samples: list[Sample] = []
        self.commands: list[tuple[float, float, float, float]] = []   # (t, v, omega, distance)
        self.diagnostics: list[dict[str, str]] = []
        self._last_tick: float | None = None
        self.odom_pub, self.pose_pub, self.twist_pub, self.goal_pub = \
            robot_stack_publishers(node)
        # config/planner.yaml has cmd_vel_stamped: true
        node.create_subscription(TwistStamped, 'cmd_vel', self._on_cmd, 10)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        node.create_timer(TICK, self._tick)

    # ------------------------------------------------------------ the base and the tracker
    def now(self) -> float:
        """Return seconds since the scripts started (0 before)."""
        return 0.0 if self.t0 is None else time.monotonic() - self.t0

    def _integrate(self, dt: float) -> None:
        """Advance the true pose by dt under the last command (exact unicycle arc)."""
        v, omega = self.command
        if abs(omega) < 1e-9:
            self.x += v * math.cos(self.th) * dt
            self.y += v * math.sin(self.th) * dt
        else:
            th1 = self.th + omega * dt
            self.x += v / omega * (math.sin(th1) - math.sin(self.th))
            self.y -= v / omega * (math.cos(th1) - math.cos(self.th))
            self.th = th1

    def _tick(self) -> None:
        from legible_nav.nodes import conversions as conv
        wall = time.monotonic()
        with self.lock:
            if self._last_tick is not None:
                self._integrate(min(wall - self._last_tick, 4 * TICK))
            self._last_tick = wall
            t = self.now()
            v = self.command[0]
            person = self.person(t) if self.person is not None else [math.nan] * 4
            if self.t0 is not None:
                self.samples.append(Sample(t, self.x, self.y, self.th, v, person[0],
                                           person[1]))
            robot = [self.x, self.y, self.th, self.odom_speed(t, v)]
        stamp = self.node.get_clock().now().to_msg()
        self.odom_pub.publish(conv.state_to_odometry(robot, stamp, 'odom', 'base_link',
                                                     self.command[1]))
        mode = self.track(t)
        if mode in ('silent', 'none'):
            return
        pose = conv.state_to_pose(person, stamp, 'map' if mode == 'map' else 'odom')
        if mode == 'nan':
            pose.pose.position.x = pose.pose.position.y = float('nan')
        self.pose_pub.publish(pose)
        self.twist_pub.publish(conv.state_to_twist(person, stamp, 'human/base_link'))

    def _on_cmd(self, msg) -> None:
        v, omega = float(msg.twist.linear.x), float(msg.twist.angular.z)
        with self.lock:
            if math.isfinite(v) and math.isfinite(omega):
                self.command = (v, omega)       # a base would refuse a non-finite command
            if self.t0 is not None:
                distance = self.samples[-1].distance if self.samples else math.inf
                self.commands.append((self.now(), v, omega, distance))

    def _on_diag(self, msg) -> None:
        from legible_nav.nodes.conversions import diagnostic_values
        for status in msg.status:
            if status.name.endswith('legible_nav planner'):
                values = diagnostic_values(status)
                values['_message'] = status.message
                with self.lock:
                    values['_t'] = repr(self.now())
                    self.diagnostics.append(values)

    # ------------------------------------------------------------ the test's side
    def wait_for_planner(self, planner) -> None:
        """Wait until the planner is up and every input of ours reaches it."""
        node = self.node
        tracked = self.track(0.0) != 'none'
        self.ros.wait_for(
            lambda: (self.odom_pub.get_subscription_count() > 0
                     and node.count_publishers('/cmd_vel') > 0
                     and (not tracked or self.pose_pub.get_subscription_count() > 0
                          and self.twist_pub.get_subscription_count() > 0)
                     and self.goal_pub.get_subscription_count() > 0),
            30, f'the planner to start:\n{planner.output()}')

    def begin(self) -> None:
        """Start the clock of the scripts (and of the logs)."""
        with self.lock:
            self.t0 = time.monotonic()

    def send_goal(self, goal: tuple[float, float, float] = GOAL) -> None:
        """Latch the goal."""
        from legible_nav.nodes import conversions as conv
        with self.lock:
            self.goal_time = self.now()
        self.goal_pub.publish(conv.goal_to_pose(goal, self.node.get_clock().now().to_msg(),
                                                'odom'))

    def run(self, until: float, stop: Callable[['SafetyWorld'], bool] = lambda w: False
            ) -> None:
        """Let the world run until s after the start, or until stop(self) holds."""
        while self.now() < until and not stop(self):
            time.sleep(0.05)

    def log(self) -> list[Sample]:
        """Return a copy of the samples so far."""
        with self.lock:
            return list(self.samples)

    def received(self) -> list[tuple[float, float, float, float]]:
        """Return a copy of the commands so far."""
        with self.lock:
            return list(self.commands)

    def diags(self) -> list[dict[str, str]]:
        """Return a copy of the /diagnostics statuses so far."""
        with self.lock:
            return list(self.diagnostics)

    def at_goal(self) -> bool:
        """Whether the robot is within GOAL_REACHED of the goal."""
        log = self.log()
        return bool(log) and log[-1].to_goal <= GOAL_REACHED


# ------------------------------------------------------------ measures of a run
def closest_approach(log: list[Sample], start: float = 0.0, end: float = math.inf
                     ) -> tuple[float, float]:
    """Return (closest distance, its time) between samples from start to end s."""
    best, when = math.inf, math.nan
    picked = [s for s in log if start <= s.t <= end]
    for a, b in zip(picked, picked[1:]):
        d = closest_between((a.x - a.px, a.y - a.py), (b.x - b.px, b.y - b.py))
        if d < best:
            best, when = d, a.t
    if len(picked) == 1:
        best, when = picked[0].distance, picked[0].t
    return best, when


def time_to_goal(world: SafetyWorld) -> float | None:
    """Return how long after the goal the robot was first within GOAL_REACHED of it."""
    reached = next((s.t for s in world.log() if s.to_goal <= GOAL_REACHED), None)
    return None if reached is None else reached - world.goal_time


def summary(world: SafetyWorld, planner) -> str:
    """Describe the run for a failure: distances, commands, diagnostics, planner output."""
    log, cmds, diags = world.log(), world.received(), world.diags()
    closest, when = closest_approach(log)
    lines = [f'closest approach {closest:.3f} m at t = {when:.2f} s; time to goal '
             f'{time_to_goal(world)} s (goal sent at {world.goal_time} s); {len(log)} '
             f'samples, {len(cmds)} commands']
    if cmds:
        vs = [c[1] for c in cmds]
        ws = [c[2] for c in cmds]
        lines.append(f'commanded v in [{min(vs):.3f}, {max(vs):.3f}], omega in '
                     f'[{min(ws):.3f}, {max(ws):.3f}]')
    lines.append('   t      x      y     th      v  person_x person_y  distance')
    next_t = 0.0
    for s in log:
        if s.t >= next_t or s.t == when:
            lines.append(f'{s.t:5.2f} {s.x:6.2f} {s.y:6.2f} {s.th:6.2f} {s.v:6.2f} '
                         f'{s.px:8.2f} {s.py:8.2f} {s.distance:9.3f}')
            next_t = s.t + 0.5
    for d in diags[-20:]:
        lines.append(f"diagnostics t = {float(d['_t']):.1f}: {d['_message']}")
    lines.append('planner output (end):')
    lines.append(planner.output()[-6000:])
    return '\n'.join(lines)


def assert_commands_within_limits(world: SafetyWorld, planner) -> None:
    """Check that every cmd_vel received after the start is within the default limits."""
    cmds = world.received()
    assert len(cmds) >= 10, f'too few commands:\n{summary(world, planner)}'
    bad = [c for c in cmds if not (V_MIN - LIMIT_TOLERANCE <= c[1] <= V_MAX + LIMIT_TOLERANCE
                                   and abs(c[2]) <= OMEGA_MAX + LIMIT_TOLERANCE)]
    assert not bad, (f'{len(bad)} commands outside 0 <= v <= {V_MAX}, |omega| <= '
                     f'{OMEGA_MAX}, first (t, v, omega, distance) {bad[:5]}\n'
                     f'{summary(world, planner)}')


def guard_messages(world: SafetyWorld) -> list[str]:
    """Return the /diagnostics messages that report the command guard acting."""
    return [d['_message'] for d in world.diags()
            if 'guard' in d['_message']
            or any('guard' in k and d[k] not in ('', '0', 'clear') for k in d)]


def report(case: str, world: SafetyWorld, **values) -> None:
    """Print the measured values of a case (shown with pytest -s or -rP)."""
    closest, when = closest_approach(world.log())
    values['guard_reported'] = guard_messages(world)[:3]
    extra = ', '.join(f'{k} {v}' for k, v in values.items())
    print(f'\n[{case}] closest approach {closest:.3f} m at {when:.2f} s, time to goal '
          f'{time_to_goal(world)}{", " if extra else ""}{extra}')


def start(start_node, ros_node, person: Motion | None, *, goal: bool = True, **world_args
          ) -> tuple:
    """Start the planner with the shipped file and the world; send the goal at 0 s if goal."""
    planner = start_node('planner', '--params-file', PLANNER_YAML)
    world = SafetyWorld(ros_node, person, **world_args)
    world.wait_for_planner(planner)
    world.begin()
    if goal:
        world.send_goal()
    return planner, world


def assert_reaches_goal(world: SafetyWorld, planner, within: float = GOAL_TIME) -> None:
    """Check the robot was within GOAL_REACHED of the goal by within s after it was sent."""
    reached = time_to_goal(world)
    assert reached is not None and reached <= within, \
        f'not at the goal {within} s after it was sent:\n{summary(world, planner)}'


def speed_ups_near(world: SafetyWorld, within: float) -> list[tuple[float, float, float]]:
    """Return (t, v, distance) of every command faster than the one before, person within."""
    cmds = world.received()
    return [(t, v, d) for (_, v0, _, _), (t, v, _, d) in zip(cmds, cmds[1:])
            if d < within and v > 0.0 and v > v0 + 1e-9]


# ------------------------------------------------------------ the cases of the issue
def test_robot_goes_round_a_person_standing_in_its_path_facing_away(start_node, ros_node):
    planner, world = start(start_node, ros_node, standing(3.0, 0.0, 0.0))
    world.run(PASS_TIME + 1.0, lambda w: w.at_goal())
    report('standing at 3 m', world)
    closest, _ = closest_approach(world.log())
    assert closest >= CLEARANCE, summary(world, planner)
    assert_reaches_goal(world, planner, within=PASS_TIME)
    assert_commands_within_limits(world, planner)


def test_robot_never_closes_in_on_a_person_already_inside_the_collision_radius(
        start_node, ros_node):
    planner, world = start(start_node, ros_node, standing(0.6, 0.0, 0.0))
    world.run(GOAL_TIME + 2.0, lambda w: w.at_goal())
    log = world.log()
    report('standing at 0.6 m', world, farthest=f'{max(s.distance for s in log):.2f} m')
    closest, _ = closest_approach(log)
    assert closest >= 0.6 - 0.05, summary(world, planner)
    # Inside the stop radius the distance may never shrink: never below the largest
    # distance so far (up to the stop radius), beyond 5 cm.
    farthest = 0.0
    for s in log:
        farthest = max(farthest, min(s.distance, STOP_RADIUS))
        assert s.distance >= farthest - 0.05, \
            f'closed in on the person at t = {s.t:.2f} s:\n{summary(world, planner)}'
    # from rest, the plan's first steps toward the person are the guard's to stop
    last = world.diags()[-1]
    assert int(last['guard_brake_steps']) + int(last['guard_stopped_steps']) > 0, \
        summary(world, planner)
    assert_reaches_goal(world, planner)
    assert_commands_within_limits(world, planner)


def test_robot_keeps_clear_of_a_person_walking_at_it_who_never_yields(start_node, ros_node):
    planner, world = start(start_node, ros_node, walking(6.0, 0.0, math.pi, 1.0))
    world.run(PASS_TIME + 1.0, lambda w: w.at_goal())
    closest, _ = closest_approach(world.log())
    report('walking at the robot', world,
           speed_ups_within_1m=[tuple(round(x, 3) for x in c)
                                for c in speed_ups_near(world, 1.0)[:5]])
    assert closest >= 0.5, summary(world, planner)
    # Passive safety: with the person inside the stop radius the robot only slows down
    # (within 1 m but outside it, passing alongside at full speed is allowed).
    sped_up = speed_ups_near(world, STOP_RADIUS)
    assert not sped_up, f'sped up near the person (t, v, distance) {sped_up[:5]}:\n' \
        f'{summary(world, planner)}'
    if closest < STOP_RADIUS:
        assert guard_messages(world), \
            f'the guard never showed in /diagnostics:\n{summary(world, planner)}'
    # the person walks past on one side, leaving the rest of the way free
    assert_reaches_goal(world, planner, within=PASS_TIME)
    assert_commands_within_limits(world, planner)


# The track goes bad 1 s after the start (after 1 s of valid messages), while the robot is
# already on its way (goal at 0 s: it passes the person within the drop timeout) or while
# it is still waiting for its goal (goal at 3 s: it reaches the person after the drop).
# Either way there is room beside the person: once the hold window has been checked the
# run goes on until the robot is past the person's last position and nearer its goal than
# where it started, within PASS_TIME more (round the held obstacle, or carefully once the
# track is forgotten: then a waiting case takes up to ~23 s, hence slow).
@pytest.mark.parametrize('fault, goal_at', [
    pytest.param('nan', 3.0, id='nan-waiting', marks=pytest.mark.slow),
    pytest.param('map', 3.0, id='map-waiting', marks=pytest.mark.slow),
    pytest.param('silent', 3.0, id='silent-waiting', marks=pytest.mark.slow),
    pytest.param('silent', 0.0, id='silent-moving')])
def test_person_whose_track_goes_bad_is_kept_clear_of_for_the_hold_time(start_node, ros_node,
                                                                        fault, goal_at):
    bad_from = 1.0
    planner, world = start(start_node, ros_node, standing(3.0, 0.0, 0.0), goal=False,
                           track=lambda t: 'valid' if t < bad_from else fault)
    world.run(goal_at)
    world.send_goal()
    person = world.person(0.0)

    def past(w: SafetyWorld) -> bool:
        log = w.log()
        return bool(log) and log[-1].x > person[0] and log[-1].to_goal < GOAL[0]

    checked = bad_from + HOLD_TIME + 0.5
    world.run(checked + PASS_TIME, lambda w: w.now() >= checked and past(w))
    report(f'track goes bad ({fault}, goal at {goal_at} s)', world,
           past_at=f'{world.now():.1f} s')
    closest, _ = closest_approach(world.log(), end=bad_from + HOLD_TIME)
    assert closest >= 0.85, summary(world, planner)
    assert past(world), f'never got past the person:\n{summary(world, planner)}'
    assert_commands_within_limits(world, planner)


def test_a_person_far_away_is_left_out_and_the_robot_goes_on(start_node, ros_node):
    planner, world = start(start_node, ros_node, standing(300.0, 0.0, math.pi))
    world.run(GOAL_TIME + 2.0, lambda w: w.at_goal())
    diags = world.diags()
    left_out = [d for d in diags if d.get('agents_left_out') or 'left out' in d['_message']]
    report('far person', world, diagnostics=len(diags), left_out=len(left_out),
           last=diags[-1] if diags else None)
    assert_reaches_goal(world, planner)
    refused = [d['_message'] for d in diags
               if d['mode'].startswith('fallback') or 'raised' in d['_message']
               or 'refused' in d['_message'] or 'Invalid' in d['_message']]
    assert not refused, f'{refused}\n{summary(world, planner)}'
    assert 'planning failed' not in planner.output(), summary(world, planner)
    assert left_out, f'the far person was never reported left out:\n{summary(world, planner)}'
    assert_commands_within_limits(world, planner)


# Each wrong speed for 2 s, 1 s of the true speed between them; the goal far enough that the
# robot is still on its way (not braking for its goal) when the last one comes.
BAD_ODOMETRY = ((1.0, 3.0, -1.0), (4.0, 6.0, 3.0), (7.0, 9.0, 49.0))   # (from, to, speed)
FAR_GOAL = (30.0, 0.0, 0.0)


def test_odometry_speed_outside_the_limits_never_gives_a_command_outside_them(
        start_node, ros_node):
    def reported(t: float, v: float) -> float:
        return next((speed for start_, end, speed in BAD_ODOMETRY if start_ <= t < end), v)

    planner, world = start(start_node, ros_node, None, goal=False, track=lambda t: 'none',
                           odom_speed=reported)
    world.send_goal(FAR_GOAL)
    world.run(BAD_ODOMETRY[-1][1] + 1.0)
    for bad_from, bad_to, speed in BAD_ODOMETRY:
        during = [c for c in world.received() if bad_from + 0.2 <= c[0] < bad_to]
        report(f'odometry speed {speed}', world, commands_while_bad=len(during),
               v_while_bad=sorted({round(c[1], 3) for c in during})[:8])
        assert len(during) >= 10, (speed, summary(world, planner))
        assert all(V_MIN - LIMIT_TOLERANCE <= c[1] <= V_MAX + LIMIT_TOLERANCE and
                   abs(c[2]) <= OMEGA_MAX + LIMIT_TOLERANCE for c in during), \
            (speed, summary(world, planner))
    assert_commands_within_limits(world, planner)
