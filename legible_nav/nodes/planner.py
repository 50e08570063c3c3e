"""
ROS 2 node ``planner``: the legible & proactive IBR planner on standard topics.

Subscriptions only store the latest valid message; planning happens in one place:
- real time (default): a timer at ``rate_hz`` plans from the latest inputs and publishes
  ``cmd_vel``, or zero velocity with the reason when it cannot (no goal, stale odometry);
- lockstep (``lockstep: true``): the node plans once for every new state set, i.e. as soon
  as odometry and every track in ``humans``/``peripheral`` carry the same header stamp, and
  answers with a TwistStamped carrying that stamp. The ``simulator`` in lockstep mode waits
  for exactly that answer before it steps, so a ROS run repeats the in-process episode.

Topics (relative names, so namespaces and remaps work): subscribes ``odom``, ``goal_pose``,
``<id>/pose``, ``<id>/twist``, ``<id>/goal_pose`` (of the fixed ids, and of every person
found under ``people_namespace``: see ``_discover_people``), and what is in the way: ``scan``
(sensor_msgs/LaserScan), ``costmap`` (nav_msgs/OccupancyGrid, as Nav2's local costmap) and a
route on ``plan`` (nav_msgs/Path, as Nav2's planner server publishes it); publishes
``cmd_vel``, ``local_plan`` (Nav2's name for a controller's own plan),
``<id>/predicted_path``, ``markers`` and ``/diagnostics`` (1 Hz, on the steady clock); see
README.md.

Static obstacles (no TF: frames are checked, not transformed): a scan in ``robot_frame`` or
``scan_frame`` (at ``scan_pose`` on the robot) is placed in the world frame with the latest
odometry; a costmap in the world frame becomes points once per message
(``core.occupancy``); the walls and obstacles of ``walls_file``. Each planning step hands
the planner the points within its reach of the robot and of the people it models, less
those a tracked person explains (``human_filter_radius``). A route replaces ``goal_pose``
while it is not empty: each step's goal is ``route_lookahead`` ahead on it.

Stop means stop: before the node ends (SIGINT, SIGTERM, a callback ending it, an error) its
last command is a zero one, as a managed node's is at deactivation; ``cmd_vel``'s stamp is
the node's clock at the command (in lockstep: the stamp of the state it answers).

Every published command is within the core's limits whatever the policy answered
(``commands``); during a careful period (a track forgotten within ``hold_time``) its speed
is capped at ``careful_speed``. Reaching the goal is logged once (INFO); planning for
``GOAL_BLOCKED_AFTER_S`` without getting nearer is a warning and a WARN ``/diagnostics``
status naming the agent nearest the goal (or the obstacle near the robot); a goal inside an
obstacle is said at once. Under ``use_sim_time`` with no ``/clock`` (or a
paused one) a steady-clock watchdog publishes zero velocity and says why.

The logic lives in ``PlannerCore``, shared by ``PlannerNode`` (this module's ``main``) and
the managed node of ``planner_lifecycle``.

Parameters (declared from the core's schema, validated at start-up and on ``ros2 param set``)
are in ``ros_params``; the latest inputs, track ageing and the Observation in ``tracks``.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from typing import Any, Callable, TypeVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from legible_nav.core.conditioning import range_problem
from legible_nav.core.datatypes import Observation, PlanResult
from legible_nav.core.deadline import unservable
from legible_nav.core.obstacles import StaticObstacles
from legible_nav.core.occupancy import grid_points, laser_points, placed_points, within_any
from legible_nav.core.params import METHODS, PlannerParams
from legible_nav.core.planner import goal_blocked, Planner
from legible_nav.core.route import RouteFollower
from legible_nav.core.selection import ModelledCap, PeopleSelection
from legible_nav.evaluation.metrics import PLANNER_STATUS_SUFFIX, timing_stats
from legible_nav.nodes import conversions as conv
from legible_nav.nodes.commands import braking_command, command_within_limits, LimitedCommand
from legible_nav.nodes.common import run_node
from legible_nav.nodes.node_tools import (GOAL_QOS, NamesUndeclaredParameters,
                                          quiet_after_shutdown, release_freed_memory,
                                          subscribe_goal, Throttle)
from legible_nav.nodes.ros_params import (declare_planner_parameters, PlannerNodeParams,
                                          split_changes, updated)
from legible_nav.nodes.tracks import (DiscoverySettling, FORGOTTEN, LatestInputs, overlaps,
                                      people_in_graph, Scene, TrackAgeing)
from legible_nav.sim.policies import make_robot_policy
from legible_nav.sim.scenarios import load_scenario_file
from nav_msgs.msg import OccupancyGrid, Odometry, Path
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray


T = TypeVar('T')

NODE_NAME = 'planner'
PLANNING = 'planning'
WAITING = 'waiting_for_input'
STOPPED = 'stopped'
FALLBACK_BRAKE = 'fallback_brake'
NS_PER_S = 1_000_000_000

#: Planning this long (s) without getting GOAL_PROGRESS_M (m) nearer the goal: blocked.
GOAL_BLOCKED_AFTER_S = 10.0
GOAL_PROGRESS_M = 0.1
#: A tracked agent this near (m) the goal of a blocked robot is named as the likely cause.
NEAR_GOAL_M = 3.0
#: Longest wait (s) for cmd_vel's subscribers to acknowledge the zero command at a stop.
STOP_ACK_S = 0.5
#: Under use_sim_time, a ROS clock standing still this long (s, at least three planning
#: periods) holds the robot.
CLOCK_STALL_S = 1.0
#: A scan of more beams than this is warned about (its points are thinned all the same).
MAX_SCAN_BEAMS = 10_000
#: A person's pose this far (m) from its last one is a jump (a reused id?): warned about.
PERSON_JUMP_M = 5.0
#: m between the samples of the route ahead checked against the obstacles.
ROUTE_CHECK_SPACING = 0.1
#: An obstacle this near (m) the robot is named when its goal counts as blocked.
NEAR_OBSTACLE_M = 1.5
#: A costmap subscription that takes the latched sample of a transient-local publisher (Nav2's
#: costmaps, a map server); the volatile one beside it takes any publisher's updates.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
COSTMAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: Odometry and people's tracks: only the latest sample is kept. A busy executor takes one
#: sample per subscription per turn, the oldest kept; with a deeper history the robot it
#: planned for was that history's length of ticks behind (and braked from that old speed).
ODOM_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
TRACK_QOS = QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability,
                       durability=qos_profile_sensor_data.durability)


def _track_pose(msg: PoseStamped, frame_id: str, topic: str) -> tuple[float, float, float]:
    """Return (x, y, yaw) of a track's pose; InvalidMessage in another frame or if bad."""
    conv.check_frame(msg.header.frame_id, frame_id, topic)
    return conv.pose_to_xy_yaw(msg.pose, 'pose')


class RecentTimes:
    """
    The last ``capacity`` planning times (ms) in a ring filled at start, and how many in all.

    Filled at once, so its memory does not grow with the steps (a deque of floats grew about
    32 bytes a step until it was full, hours into a run).
    """

    def __init__(self, capacity: int = 100_000) -> None:
        self._ring = np.full(capacity, np.nan)
        self.count = 0                       # every time recorded, also those overwritten

    def append(self, value: float) -> None:
        """Keep one time, in place of the oldest once the ring is full."""
        self._ring[self.count % len(self._ring)] = value
        self.count += 1

    @property
    def last(self) -> float:
        """Return the newest time kept, NaN before any."""
        return float(self._ring[(self.count - 1) % len(self._ring)]) if self.count else math.nan

    def recent(self) -> np.ndarray:
        """Return the times kept, oldest first (a copy)."""
        n = len(self._ring)
        if self.count <= n:
            return self._ring[:self.count].copy()
        cut = self.count % n
        return np.concatenate([self._ring[cut:], self._ring[:cut]])


class PlanningStats:
    """What ``/diagnostics`` reports about the planning steps so far."""

    def __init__(self) -> None:
        self.counts: collections.Counter[str] = collections.Counter()     # steps per mode
        self.qp_status: collections.Counter[str] = collections.Counter()
        self.planning_ms = RecentTimes()
        # the planning thread's own CPU time: wall minus CPU is time other work took the core
        self.planning_cpu_ms = RecentTimes()
        self.last_result: PlanResult | None = None
        self.last_stamp: int | None = None
        self.rejected = 0
        self.modelled: list[str] = []       # humans in the last plan's IBR
        self.peripheral: list[str] = []     # agents it predicted at constant velocity
        self.held: list[str] = []           # agents it kept clear of as obstacles
        self.careful: list[str] = []        # agents forgotten within hold_time
        self.left_out: list[str] = []       # agents too far to take part in the last plan
        self.over_cap: list[str] = []       # fresh people not modelled: max_modelled_humans
        self.beyond_caps: list[str] = []    # people in no role: too many
        self.overlaps: list[str] = []       # people on the robot or on each other
        self.inconvenience: dict[str, float] = {}   # the last plan's, by track id
        self.guard = ''                     # the last step's command guard action
        self.safety = ''                    # the last step's safety layer action
        self.guard_actions: collections.Counter[str] = collections.Counter()
        self.commands_limited = 0           # commands brought within the limits
        self.commands_careful = 0           # commands slowed down by a careful period
        self.overruns = 0
        self.deadline_hits = 0

    def record_plan(self, result: PlanResult | None, elapsed_ms: float,
                    budget_ms: float, cpu_ms: float | None = None) -> bool:
        """
        Count one planning step (result None: planning raised) that took elapsed_ms.

        cpu_ms is the planning thread's CPU time in that step, where it was measured.

        Return whether it was cut short: the deadline cut its IBR, or it overran.
        """
        self.guard = self.safety = ''
        hit = False
        if result is not None:
            diag = result.diagnostics
            self.last_result = result
            for s in diag.qp_stats:
                self.qp_status[s.status] += 1
            hit = diag.deadline_cut
            self.deadline_hits += hit
            self.guard, self.safety = diag.guard, diag.safety
            self.guard_actions[diag.guard] += 1
        overran = elapsed_ms > budget_ms
        self.overruns += overran
        self.planning_ms.append(elapsed_ms)
        if cpu_ms is not None:
            self.planning_cpu_ms.append(cpu_ms)
        return hit or overran

    def record_scene(self, scene: Scene, result: PlanResult | None) -> None:
        """Keep which agent took which part in the step, by track id."""
        self.modelled, self.peripheral = list(scene.modelled), list(scene.peripheral)
        self.held, self.careful = list(scene.held), list(scene.careful)
        self.over_cap, self.beyond_caps = list(scene.over_cap), list(scene.beyond_caps)
        self.left_out = scene.track_ids(result.diagnostics.left_out) if result else []
        # a person left out as too far took no part in the plan
        self.modelled = [n for n in self.modelled if n not in self.left_out]
        self.peripheral = [n for n in self.peripheral if n not in self.left_out]
        if result is not None:
            # the planner labels the humans it planned with 'human_<i>': the kept ones
            kept = {f'human_{i}': name for i, name in enumerate(self.modelled)}
            self.inconvenience = {kept.get(agent, agent): float(v)
                                  for agent, v in result.diagnostics.inconvenience.items()}

    def record_command(self, command: LimitedCommand) -> None:
        """Count a command the node had to change."""
        self.commands_limited += bool(command.limited)
        self.commands_careful += command.capped

    def _cpu_values(self) -> dict[str, float | None]:
        """Return the mean and p95 of the planning thread's CPU time per step."""
        cpu = self.planning_cpu_ms.recent() if self.planning_cpu_ms.count else np.zeros(0)
        p95 = timing_stats(cpu, 'planning_cpu_ms_{}')['planning_cpu_ms_p95']
        return {'planning_cpu_ms_mean': float(cpu.mean()) if cpu.size else None,
                'planning_cpu_ms_p95': p95}

    def values(self, mode: str, reason: str, method: str) -> dict[str, Any]:
        """Return everything /diagnostics reports."""
        times = self.planning_ms.recent() if self.planning_ms.count else None
        spread = timing_stats(times if times is not None else (), 'planning_ms_{}')
        values: dict[str, Any] = {
            'mode': mode, 'reason': reason, 'method': method,
            'plans': self.planning_ms.count,
            'planning_ms_last': float(times[-1]) if times is not None else None,
            'planning_ms_mean': float(times.mean()) if times is not None else None,
            # max before median and p95: the order /diagnostics has always had
            'planning_ms_max': spread.pop('planning_ms_max'), **spread,
            **self._cpu_values(),
            'deadline_overruns': self.overruns, 'deadline_hits': self.deadline_hits,
            'fallback_steps': sum(n for m, n in self.counts.items()
                                  if m.startswith('fallback')),
            'last_stamp_ns': self.last_stamp, 'rejected_inputs': self.rejected,
            'humans_modelled': ','.join(self.modelled),
            'agents_constant_velocity': ','.join(self.peripheral),
            'agents_held': ','.join(self.held),
            'agents_left_out': ','.join(self.left_out),
            'humans_over_cap': ','.join(self.over_cap),
            'people_beyond_caps': ','.join(self.beyond_caps),
            'people_overlapping': '; '.join(self.overlaps),
            'careful_period': bool(self.careful), 'agents_careful': ','.join(self.careful),
            'guard': self.guard, 'safety': self.safety,
            'guard_brake_steps': self.guard_actions['brake'],
            'guard_stopped_steps': self.guard_actions['stopped'],
            'guard_kept_steps': self.guard_actions['kept'],
            'guard_evade_steps': self.guard_actions['evade'],
            'commands_limited': self.commands_limited,
            'commands_careful': self.commands_careful,
        }
        for step_mode, n in sorted(self.counts.items()):
            values[f'steps_{step_mode}'] = n
        for status, n in sorted(self.qp_status.items()):
            values[f'qp_status_{status.replace(" ", "_")}'] = n
        res = self.last_result
        if res is not None:
            d = res.diagnostics
            values['ibr_rounds'] = d.ibr_rounds
            values['max_slack'] = float(d.max_slack)
            values['qp_failures_last'] = d.qp_failures
            for agent, v in self.inconvenience.items():
                values[f'inconvenience_{agent}'] = v
        return values


class ClockWatch:
    """
    Tells when the ROS clock stands still under ``use_sim_time`` (no ``/clock``, or paused).

    Timers on the ROS clock never fire then, so the node would go silent; a watchdog on the
    steady clock asks this each period and holds the robot while it answers a reason.
    """

    def __init__(self, stall_s: float) -> None:
        self.stall_ns = int(stall_s * NS_PER_S)
        self._ros_ns: int | None = None        # the ROS time last seen to change
        self._changed_ns = 0                   # when (steady clock) it last changed

    def stalled(self, sim_time: bool, ros_ns: int, steady_ns: int) -> str | None:
        """Return why the clock counts as stalled now, or None while it advances."""
        if not sim_time:
            self._ros_ns = None
            return None
        if ros_ns != self._ros_ns:
            self._ros_ns, self._changed_ns = ros_ns, steady_ns
            if ros_ns != 0:
                return None
        still_s = (steady_ns - self._changed_ns) / NS_PER_S
        if still_s * NS_PER_S < self.stall_ns:
            return None
        if ros_ns == 0:
            return f'use_sim_time is true and no /clock has arrived ({still_s:.1f} s)'
        return (f'use_sim_time is true and /clock stopped at {ros_ns / NS_PER_S:.2f} s '
                f'({still_s:.1f} s ago)')


class GoalProgress:
    """How long the robot has been planning toward the same goal without getting nearer."""

    def __init__(self, blocked_after_s: float = GOAL_BLOCKED_AFTER_S,
                 progress_m: float = GOAL_PROGRESS_M) -> None:
        self.blocked_after_s = blocked_after_s
        self.progress_m = progress_m
        self.reset()

    def reset(self) -> None:
        """Forget the progress (a new goal, or the robot held for another reason)."""
        self._goal: np.ndarray | None = None
        self._best = math.inf
        self._since_ns = 0

    def stalled_s(self, goal: np.ndarray, distance: float, now_ns: int) -> float | None:
        """Return how long (s) without progress once that is blocked_after_s or more."""
        if self._goal is None or not np.array_equal(goal, self._goal):
            self.reset()
            self._goal = goal.copy()
        if distance < self._best - self.progress_m or self._best == math.inf:
            self._best, self._since_ns = distance, now_ns
            return None
        still_s = (now_ns - self._since_ns) / NS_PER_S
        return still_s if still_s >= self.blocked_after_s else None


def nearest_to(point: np.ndarray, scene: Scene) -> tuple[str, float] | None:
    """Return the id of the tracked agent nearest to point and its distance, if any."""
    obs = scene.observation
    places = dict(zip(scene.modelled, obs.human_states[:, :2]))
    places.update({n: s[:2] for n, s in scene.peripheral.items()})
    places.update({n: s[:2] for n, s in scene.held.items()})
    if not places:
        return None
    name = min(places, key=lambda n: float(np.hypot(*(places[n] - point[:2]))))
    return name, float(np.hypot(*(places[name] - point[:2])))


class ObstacleInputs:
    """The latest scan's and costmap's obstacle points (world frame) and the route."""

    def __init__(self) -> None:
        self.scan_points: np.ndarray | None = None     # (P, 3) of the latest scan
        self.scan_received: int | None = None          # node clock, ns
        # the latest scan in the robot frame while it waits for odometry of its stamp
        self.scan_waiting: tuple[np.ndarray, int] | None = None
        self.costmap_points = np.zeros((0, 3))         # (P, 3) of the latest costmap
        self.costmap_key: tuple | None = None          # stamp and geometry of its message
        self.costmap_cells: np.ndarray | None = None   # its cells (to tell a repeat)
        self.costmap_pool = 1                          # cells pooled per side
        self.route: RouteFollower | None = None
        self.goal_pose: np.ndarray | None = None       # the latest goal_pose (no route)
        self.used_points = 0                           # handed to the planner last step
        self.route_blocked = ''                        # where the route ahead is blocked

    def scan_age(self, now_ns: int) -> float | None:
        """Return how long ago (s) the latest scan arrived (None: no scan yet)."""
        if self.scan_received is None:
            return None
        return (now_ns - self.scan_received) / NS_PER_S


class PlannerCore(NamesUndeclaredParameters):
    """
    The planner's logic, shared by the plain ``PlannerNode`` and the managed one.

    A mixin of an rclpy ``Node`` (or ``LifecycleNode``): ``declare_and_validate`` reads the
    parameters, ``open_interfaces`` makes the publishers (through the factory the node
    passes: plain or lifecycle ones) and subscriptions, ``start_timers``/``stop_timers``
    start and stop publishing, ``close_interfaces`` releases them and the planner.
    """

    active = True                  # a managed node plans only while active

    def declare_and_validate(self) -> None:
        """Declare and check every parameter (ValueError naming a bad one); make the policy."""
        self.throttle = Throttle()
        self.method, core_params, settings = declare_planner_parameters(self)
        problem = self._rate_problem(core_params, settings)
        if problem:
            raise ValueError(f'parameter horizon = {core_params.horizon}: {problem}')
        self._use_settings(settings, core_params)
        self._configure(core_params)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def open_interfaces(self, make_publisher: Callable[..., Any]) -> None:
        """Make the policy (if released), the state, publishers and subscriptions."""
        if self.policy is None:
            self._configure(self.core_params)
        settings = self.settings
        self.stats = PlanningStats()
        # the yaw rate of the last command published (what the base is executing while the
        # next step plans: its inputs are carried forward along it, LatestInputs.observation)
        self._commanded_omega = 0.0
        self._last_mode = WAITING
        self._last_reason = 'no odometry yet'
        self.inputs = LatestInputs(settings.humans, settings.peripheral)
        self.selection = PeopleSelection(settings.max_modelled_humans,
                                         settings.max_peripheral_humans,
                                         self.core_params.horizon, self.core_params.dt)
        self.modelled_cap = ModelledCap(settings.max_modelled_humans)
        # people found under people_namespace: id -> (subscriptions, predicted_path, since)
        self.people: dict[str, tuple[list, Any, int]] = {}
        self.discovery = DiscoverySettling(settled=not settings.people_namespace)
        self._make_publisher = make_publisher
        self.static = ObstacleInputs()
        self.goal_progress = GoalProgress()
        self.blocked = ''              # why the goal counts as blocked ('' = it does not)
        self.clock_watch = ClockWatch(max(CLOCK_STALL_S, 3.0 / settings.rate_hz))
        # Lockstep: the state stamp last answered and its command (re-sent on a repeat).
        self._answered_stamp: int | None = None
        self._answered_msg: TwistStamped | None = None

        cmd_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type = TwistStamped if settings.cmd_vel_stamped else Twist
        self.cmd_pub = make_publisher(cmd_type, 'cmd_vel', cmd_qos)
        # Nav2's controllers publish their own plan as local_plan; plan is a route's input.
        self.plan_pub = make_publisher(Path, 'local_plan', 10)
        self.marker_pub = make_publisher(MarkerArray, 'markers', 10)
        self.diag_pub = make_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pred_pubs = {name: make_publisher(Path, f'{name}/predicted_path', 10)
                          for name in self.inputs.agent_ids}
        self.own_publishers = [self.cmd_pub, self.plan_pub, self.marker_pub, self.diag_pub,
                               *self.pred_pubs.values()]

        subs = [self.create_subscription(Odometry, 'odom', self._on_odom, ODOM_QOS),
                subscribe_goal(self, 'goal_pose', self._on_goal),
                self.create_subscription(LaserScan, 'scan', self._on_scan,
                                         qos_profile_sensor_data),
                # volatile: matches volatile and transient-local publishers alike; the
                # latched sample of the latter comes through _watch_costmap_publishers
                self.create_subscription(OccupancyGrid, 'costmap', self._on_costmap,
                                         COSTMAP_QOS),
                # reliable volatile, as Nav2's planner server publishes its path
                self.create_subscription(Path, 'plan', self._on_route, GOAL_QOS)]
        self._costmap_topic = subs[3].topic_name
        self._latched_costmap = None
        for name in self.inputs.agent_ids:
            subs += self._track_subscriptions(name)
        self.own_subscriptions = subs
        self.own_timers: list = []

    def start_timers(self) -> None:
        """Start planning (the timer, or answering in lockstep) and the diagnostics."""
        settings = self.settings
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = 1.0 / settings.rate_hz
        if not settings.lockstep:
            self.own_timers.append(self.create_timer(period, self._on_timer))
            # On the steady clock: it fires when the ROS clock (sim time) stands still.
            self.own_timers.append(self.create_timer(period, self._on_clock_watch,
                                                     clock=steady))
        self.own_timers.append(self.create_timer(1.0, self._publish_diagnostics, clock=steady))
        self.own_timers.append(self.create_timer(1.0, self._watch_costmap_publishers,
                                                 clock=steady))
        if settings.people_namespace:
            self.own_timers.append(self.create_timer(1.0, self._discover_people,
                                                     clock=steady))
        self.active = True

    def log_started(self) -> None:
        """Say how the node plans (once its interfaces are open)."""
        settings = self.settings
        timing = 'lockstep' if settings.lockstep else f'{settings.rate_hz:g} Hz'
        cmd_kind = 'TwistStamped' if settings.cmd_vel_stamped else 'Twist'
        self.get_logger().info(f'method {self.method}, humans {self.inputs.human_ids}, '
                               f'{timing}, cmd_vel {cmd_kind}, frame {settings.frame_id}')

    def stop_timers(self) -> None:
        """Stop planning and the diagnostics."""
        self.active = False
        for timer in self.own_timers:
            self.destroy_timer(timer)
        self.own_timers = []

    def close_interfaces(self, destroy_publisher: Callable[[Any], Any]) -> None:
        """Release the timers, subscriptions, publishers and the planner (its solvers)."""
        self.stop_timers()
        for sub in self.own_subscriptions:
            self.destroy_subscription(sub)
        for pub in self.own_publishers:
            destroy_publisher(pub)
        self.own_subscriptions, self.own_publishers, self.pred_pubs = [], [], {}
        self.people = {}
        self._latched_costmap = None
        self.policy = None
        release_freed_memory()

    # ------------------------------------------------------------ parameters
    def _configure(self, core_params: PlannerParams) -> None:
        """Load the walls and make the robot's policy (raises ValueError on a bad file)."""
        self.core_params = core_params
        walls_file = self.settings.walls_file
        self.walls: tuple = ()
        self.file_points = np.zeros((0, 3))
        self.file_polygons: tuple = ()
        if walls_file:
            try:
                scenario = load_scenario_file(walls_file)
                self.walls = scenario.walls
                self.file_points = scenario.obstacle_points()
                self.file_polygons = scenario.obstacle_polygons()
            except ValueError as err:
                raise ValueError(f'parameter walls_file = {walls_file!r}: {err}') from None
        if self.settings.lockstep and core_params.max_planning_ms > 0:
            self.get_logger().warning(
                'lockstep with max_planning_ms > 0: the deadline depends on the CPU, so runs '
                'are not exactly reproducible (set max_planning_ms: 0.0)')
        if self.method in METHODS:
            self._start_planner(core_params)
        else:
            self.get_logger().info(f'method {self.method}: the IBR parameters do not apply')
            self.policy = make_robot_policy(self.method)

    def _start_planner(self, core_params: PlannerParams) -> None:
        """Make a new IBR Planner (its warm start dropped), the old one's memory released."""
        self.policy = None
        release_freed_memory()
        self.policy = Planner(core_params, name='robot')

    def _rate_problem(self, core_params: PlannerParams, settings: PlannerNodeParams) -> str:
        """Say why the IBR planner could not keep rate_hz with these parameters ('' if it can)."""
        if settings.lockstep or self.method not in METHODS:
            return ''       # lockstep has no rate to keep; a baseline has no horizon
        return unservable(core_params.horizon, core_params.max_planning_ms,
                          1e3 / settings.rate_hz) or ''

    def _use_settings(self, settings: PlannerNodeParams, core_params: PlannerParams) -> None:
        """Take the node's own settings, and the track ageing they and the core radius give."""
        self.settings = settings
        if hasattr(self, 'selection'):
            sel, p = self.selection, core_params
            self.modelled_cap = ModelledCap(settings.max_modelled_humans)
            sel.max_modelled, sel.max_peripheral = (settings.max_modelled_humans,
                                                    settings.max_peripheral_humans)
            sel.horizon, sel.dt = p.horizon, p.dt
        # each agent's own radius: half the planner's collision radius of two agents
        self.agent_radius = 0.5 * core_params.ego.collision_radius
        self.ageing = TrackAgeing(settings.human_timeout, settings.human_drop_timeout,
                                  settings.hold_time, settings.hold_growth,
                                  self.agent_radius, settings.lockstep)
        # how far from the robot (or a modelled person) a static surface can make a row of
        # this step: the farthest a plan goes within the horizon, the rows' reach and the
        # largest clearance
        p = core_params
        speed = max(abs(p.limits.v_max), abs(p.limits.v_min))
        self.obstacle_reach = speed * p.horizon * p.dt + p.obstacle_reach + 0.5 * max(
            p.ego.collision_radius, p.other.collision_radius, p.safety.radius)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """
        Validate a run-time parameter change and apply it, or refuse it with the reason.

        rclpy has checked read-only flags, types and the descriptor ranges already; this
        checks the rest through the dataclasses (open ends, cross-field rules) and applies
        all changes or none. A new core parameter set starts a new Planner (its warm start is
        dropped); rate_hz, the ids and the read-only parameters need a restart.
        """
        try:
            core, node = split_changes(self.settings, params)
            settings = updated(self.settings, node)
            new_core = updated(self.core_params, core) if core else None
            problem = self._rate_problem(new_core or self.core_params, settings)
            if problem:
                raise ValueError(problem)
        except ValueError as err:
            self.get_logger().warning(f'parameter change refused: {err}')
            return SetParametersResult(successful=False, reason=str(err))
        self._use_settings(settings, new_core or self.core_params)
        if new_core is not None:
            self.core_params = new_core
            # a released planner (a managed node cleaned up) is made at the next configure
            if self.method in METHODS and self.policy is not None:
                self._start_planner(new_core)
        changed = ', '.join(f'{p.name} = {p.value!r}' for p in params)
        self.get_logger().info(f'parameters set: {changed}')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _reject(self, key: str, err: Exception) -> None:
        """Count and (throttled) warn about an input that is not used."""
        self.stats.rejected += 1
        if self.throttle.ready(key):
            self.get_logger().warning(f'{key}: {err} (ignored; {self.stats.rejected} inputs '
                                      f'rejected so far)')

    def _converted(self, key: str, convert: Callable[..., T], *args: Any) -> T | None:
        """Return convert(*args), or None after rejecting the input when it is invalid."""
        try:
            return convert(*args)
        except conv.InvalidMessage as err:
            self._reject(key, err)
            return None

    def _on_odom(self, msg: Odometry) -> None:
        state = self._converted('odom', conv.odometry_to_state, msg, self.settings.frame_id)
        if state is None:
            return
        self.inputs.set_odometry(state, conv.stamp_to_ns(msg.header.stamp), self._now_ns())
        waiting = self.static.scan_waiting
        if waiting is not None and self.inputs.odom_stamp >= waiting[1]:
            self._place_scan()
        self._on_input()

    def _on_goal(self, msg: PoseStamped) -> None:
        goal = self._converted('goal_pose', conv.goal_from_pose, msg, self.settings.frame_id)
        if goal is None:
            return
        robot = self.inputs.robot_state
        problem = range_problem('robot_goal', goal[:2], robot[:2]) if robot is not None \
            else None
        if problem:     # the planner's own limit and message: the last goal stays
            return self._reject('goal_pose', conv.InvalidMessage(problem))
        if self.static.route is not None:
            if self.static.goal_pose is None or not np.array_equal(goal, self.static.goal_pose):
                self.get_logger().info(f'goal [{goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}] '
                                       f'kept for later: following the route on plan (an '
                                       f'empty plan returns to goal_pose)')
            self.static.goal_pose = goal
            return
        if self.inputs.goal is None or not np.array_equal(goal, self.inputs.goal):
            self.get_logger().info(f'goal [{goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}]')
        self.static.goal_pose = self.inputs.goal = goal
        self._on_input()

    def _track_subscriptions(self, name: str) -> list:
        """Subscribe a track's <name>/pose, <name>/twist and <name>/goal_pose."""
        return [self.create_subscription(PoseStamped, f'{name}/pose',
                                         lambda m, n=name: self._on_pose(n, m),
                                         TRACK_QOS),
                self.create_subscription(TwistStamped, f'{name}/twist',
                                         lambda m, n=name: self._on_twist(n, m),
                                         TRACK_QOS),
                subscribe_goal(self, f'{name}/goal_pose',
                               lambda m, n=name: self._on_human_goal(n, m))]

    @quiet_after_shutdown
    def _discover_people(self) -> None:
        """
        Track the people of the graph under people_namespace; drop those gone.

        A person comes with a PoseStamped publisher on <namespace>/<id>/pose (our own
        subscription keeps a topic in the graph, so a topic without a publisher is gone). It
        is dropped -- its subscriptions and predicted_path publisher destroyed -- once its
        pose is older than human_drop_timeout (or none came for that long) and its pose has
        no publisher; its track still ages (held, careful) and is forgotten after that.
        """
        settings = self.settings
        ns = settings.people_namespace
        prefix = self.resolve_topic_name(ns).rstrip('/') + '/'
        types = {topic: [info.topic_type for info in self.get_publishers_info_by_topic(topic)]
                 for topic, _ in self.get_topic_names_and_types() if topic.startswith(prefix)}
        graph = people_in_graph(prefix, types)
        if graph.problems:
            self._warn('people topics', f'{len(graph.problems)} topic(s) under {prefix} '
                                        f'ignored: {"; ".join(graph.problems[:5])}')
        now = self._now_ns()
        fixed = set(self.inputs.human_ids + self.inputs.peripheral_ids)
        alive = {f'{ns.rstrip("/")}/{person}' for person in graph.alive} - fixed
        new = sorted(alive - set(self.people))
        if self.inputs.robot_state is not None and self.discovery.update(len(new)):
            self.get_logger().info(f'people discovery settled: {len(alive)} people under '
                                   f'{prefix} after {self.discovery.checks} graph checks')
        for name in new:
            self.inputs.add_track(name)
            pub = self._make_publisher(Path, f'{name}/predicted_path', 10)
            # a managed node's publisher made while it is active starts disabled
            getattr(pub, 'on_activate', lambda state: None)(None)
            subs = self._track_subscriptions(name)
            self.own_subscriptions += subs
            self.own_publishers.append(pub)
            self.pred_pubs[name] = pub
            self.people[name] = (subs, pub, now)
        for name, (subs, pub, since) in list(self.people.items()):
            seen = self.inputs.tracks[name].pose_received
            if name in alive or (now - (seen or since)) / NS_PER_S <= \
                    settings.human_drop_timeout:
                continue
            for sub in subs:
                self.own_subscriptions.remove(sub)
                self.destroy_subscription(sub)
            self.own_publishers.remove(pub)
            getattr(self, 'destroy_lifecycle_publisher', self.destroy_publisher)(pub)
            del self.people[name], self.pred_pubs[name]
        for name in list(self.inputs.discovered):
            track = self.inputs.tracks[name]
            if name not in self.people and (track.pose_received is None or self.ageing.stage(
                    (now - track.pose_received) / NS_PER_S) == FORGOTTEN):
                self.inputs.remove_track(name)

    def _on_pose(self, name: str, msg: PoseStamped) -> None:
        topic = f'{name}/pose'
        xy_yaw = self._converted(topic, _track_pose, msg, self.settings.frame_id, topic)
        if xy_yaw is None:
            return
        moved = self.inputs.set_pose(name, xy_yaw, conv.stamp_to_ns(msg.header.stamp),
                                     self._now_ns())
        if moved > PERSON_JUMP_M:
            self._warn('person jump', f'{topic} jumped {moved:.1f} m from its last pose (a '
                                      f'reused id?): taken as where the person is now')
        self._on_input()

    def _on_twist(self, name: str, msg: TwistStamped) -> None:
        velocity = self._converted(f'{name}/twist', conv.twist_velocity, msg,
                                   self.settings.frame_id)
        if velocity is None:
            return
        self.inputs.set_velocity(name, velocity, conv.stamp_to_ns(msg.header.stamp))
        self._on_input()

    def _on_human_goal(self, name: str, msg: PoseStamped) -> None:
        goal = self._converted(f'{name}/goal_pose', conv.goal_from_pose, msg,
                               self.settings.frame_id)
        robot = self.inputs.robot_state
        problem = range_problem('human_goals', goal[:2], robot[:2]) \
            if goal is not None and robot is not None else None
        if problem:
            self._reject(f'{name}/goal_pose', conv.InvalidMessage(problem))
        elif goal is not None:
            self.inputs.tracks[name].goal = goal

    def _warn(self, key: str, text: str) -> None:
        """Warn (throttled per key) about an input that is used, or used in part."""
        if self.throttle.ready(key):
            self.get_logger().warning(text)

    def _on_scan(self, msg: LaserScan) -> None:
        settings = self.settings
        scan = self._converted('scan', conv.scan_data, msg)
        on_robot = self._converted('scan', conv.scan_pose_on_robot, msg.header.frame_id,
                                   settings.robot_frame, settings.scan_frame,
                                   settings.scan_pose)
        robot = self.inputs.robot_state
        if scan is None or on_robot is None or robot is None:
            return          # (without odometry the robot is held anyway)
        beams = len(scan.ranges)
        # REP 117: +inf is nothing within range_max (open space), NaN a failed reading
        readable = np.isfinite(scan.ranges) | (scan.ranges == np.inf)
        if beams and not readable.any():
            self._reject('scan', conv.InvalidMessage(f'scan has no reading in any of its '
                                                     f'{beams} beams (all NaN or -inf)'))
            return
        # The robot's pose at the scan's stamp needs TF (odom -> base_link then); the
        # odometry stands in for it: the latest, or if that is older than the scan, the
        # first at or after the scan's stamp (in lockstep a state's scan comes just before
        # its odometry), a few centimetres at walking speeds either way.
        points = laser_points(scan.ranges, scan.angle_min, scan.angle_increment,
                              scan.range_min, scan.range_max, on_robot)
        stamp = conv.stamp_to_ns(msg.header.stamp)
        self.static.scan_waiting = (points, stamp)
        if self.inputs.odom_stamp is None or self.inputs.odom_stamp >= stamp:
            self._place_scan()
        if beams > MAX_SCAN_BEAMS:
            self._warn('scan beams', f'scan has {beams} beams (more than {MAX_SCAN_BEAMS}): '
                                     f'its points are thinned to {len(points)}')
        if not len(points):
            self._warn('scan empty', f'scan: none of its {beams} beams has a reading within '
                                     f'[{scan.range_min:g}, {scan.range_max:g}] m (NaN, inf '
                                     f'or out of range): no obstacle from this scan')
        self.static.scan_received = self._now_ns()

    def _place_scan(self) -> None:
        """Place the waiting scan's points in the world with the robot's odometry pose."""
        robot = self.inputs.robot_state
        local, _ = self.static.scan_waiting
        self.static.scan_points = placed_points(
            local, (float(robot[0]), float(robot[1]), float(robot[2])))
        self.static.scan_waiting = None

    def _on_costmap(self, msg: OccupancyGrid) -> None:
        grid = self._converted('costmap', conv.grid_data, msg, self.settings.frame_id)
        if grid is None:
            return
        static = self.static
        key = (conv.stamp_to_ns(msg.header.stamp), grid.cells.shape, grid.resolution,
               grid.origin)
        # a transient-local publisher's message comes on both subscriptions: convert it once
        if key == static.costmap_key and np.array_equal(grid.cells, static.costmap_cells):
            return
        result = grid_points(grid.cells, grid.resolution, grid.origin,
                             self.settings.occupied_threshold)
        rows, cols = grid.cells.shape
        if result.pool > 1:
            self._warn('costmap pooled', f'costmap of {cols} x {rows} cells: pooled to '
                                         f'{result.resolution:g} m cells ({result.pool} x '
                                         f'{result.pool} each) to bound the work')
        if static.costmap_key is None or key[1:3] != static.costmap_key[1:3]:
            self.get_logger().info(f'costmap {cols} x {rows} cells of {grid.resolution:g} m: '
                                   f'{result.occupied} occupied, {len(result.points)} '
                                   f'obstacle points')
        static.costmap_key, static.costmap_cells = key, grid.cells
        static.costmap_points, static.costmap_pool = result.points, result.pool

    @quiet_after_shutdown
    def _watch_costmap_publishers(self) -> None:
        """
        Take a transient-local costmap publisher's latched sample with a subscription of its own.

        A volatile subscription matches every publisher but never gets what was published
        before it matched (a map published once); a transient-local one gets that but does
        not match a volatile publisher, and both sides would report the incompatible QoS. So
        the transient-local subscription exists only while such a publisher does.
        """
        latched = any(info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      for info in self.get_publishers_info_by_topic(self._costmap_topic))
        if latched and self._latched_costmap is None:
            self._latched_costmap = self.create_subscription(
                OccupancyGrid, self._costmap_topic, self._on_costmap, LATCHED_QOS,
                # a volatile publisher beside the latched one is served by the other one
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda e: None))
            self.own_subscriptions.append(self._latched_costmap)
        elif not latched and self._latched_costmap is not None:
            self.own_subscriptions.remove(self._latched_costmap)
            self.destroy_subscription(self._latched_costmap)
            self._latched_costmap = None

    def _on_route(self, msg: Path) -> None:
        route = self._converted('plan', conv.route_from_path, msg, self.settings.frame_id)
        if route is None:
            return
        points, heading = route
        static = self.static
        if not len(points):
            if static.route is not None:
                self.get_logger().info('empty plan: the route is over, back to goal_pose')
                static.route, self.inputs.goal = None, static.goal_pose
                self._on_input()
            return
        old = static.route
        if old is not None and old.final_heading == heading and \
                np.array_equal(RouteFollower(points).points, old.points):
            return                          # the same route again: keep its progress
        static.route = RouteFollower(points, heading)
        self.inputs.goal = static.route.final_goal
        if old is None:
            end = ', '.join(f'{c:.2f}' for c in self.inputs.goal)
            self.get_logger().info(f'route of {len(points)} points, '
                                   f'{static.route.length:.2f} m, to [{end}]')
        self._on_input()

    @quiet_after_shutdown
    def _on_input(self) -> None:
        """Lockstep: plan as soon as a complete state set with a new stamp is in."""
        if not self.settings.lockstep or not self.active:
            return
        stamp = self.inputs.complete_state_stamp()
        if stamp is None:
            return
        if stamp == self._answered_stamp:
            # The simulator repeated the state (a lost message): repeat the same answer
            # without planning again, so the planner's warm starts stay as in process.
            self.cmd_pub.publish(self._answered_msg)
            return
        if self.inputs.goal is None:
            self._set_mode(WAITING, 'lockstep: waiting for goal_pose')
            if self.throttle.ready('lockstep goal'):
                self.get_logger().warning('lockstep: a state arrived but no goal_pose yet; '
                                          'not answering until the goal arrives')
            return
        msg = self.plan_and_publish(stamp)
        self._answered_stamp, self._answered_msg = stamp, msg

    # ------------------------------------------------------------ planning
    @quiet_after_shutdown
    def _on_timer(self) -> None:
        inputs, settings = self.inputs, self.settings
        if inputs.robot_state is None:
            return self._hold(WAITING, 'no odometry yet')
        age = inputs.odometry_age(self._now_ns())
        if age > settings.odom_timeout:
            return self._hold(WAITING, f'odometry is {age:.2f} s old (odom_timeout '
                                       f'{settings.odom_timeout:g} s)')
        if inputs.goal is None:
            return self._hold(WAITING, 'no goal yet (goal_pose, or a route on plan)')
        # a goal taken before odometry, or the robot gone far from it: the planner's limit
        far = range_problem('robot_goal', inputs.goal[:2], inputs.robot_state[:2]) \
            if self.static.route is None else None
        if far:
            return self._hold(WAITING, f'goal_pose: {far}')
        dist = inputs.goal_distance()
        if settings.goal_tolerance > 0 and dist <= settings.goal_tolerance:
            # the end of a task, not a problem: the mode change logs it once, at INFO
            return self._hold(STOPPED, f'goal reached ({dist:.2f} m <= goal_tolerance '
                                       f'{settings.goal_tolerance:g} m)')
        if not self.discovery.settled:
            return self._hold(WAITING, f'people discovery under {settings.people_namespace} '
                                       f'not settled yet ({self.discovery.checks} graph '
                                       'checks since odometry)')
        self.plan_and_publish(inputs.odom_stamp)

    @quiet_after_shutdown
    def _on_clock_watch(self) -> None:
        """Steady-clock watchdog: hold the robot while the ROS clock (sim time) stands still."""
        clock = self.get_clock()
        reason = self.clock_watch.stalled(clock.ros_time_is_active, clock.now().nanoseconds,
                                          time.monotonic_ns())
        if reason is not None:
            self._hold(WAITING, reason)

    def _hold(self, mode: str, reason: str) -> None:
        """Zero velocity, with the reason in the log (throttled) and the diagnostics."""
        self._set_mode(mode, reason)
        self.goal_progress.reset()
        self.blocked = ''
        self.stats.counts[mode] += 1
        self._publish_command(0.0, 0.0, self.get_clock().now().to_msg())
        if mode != STOPPED and self.throttle.ready(f'hold {reason.split(" ")[0]}'):
            self.get_logger().warning(f'zero velocity: {reason}')
        self._publish_markers(conv.ns_to_stamp(self.inputs.odom_stamp or 0))

    def _publish_command(self, v: float, omega: float, stamp) -> Twist | TwistStamped:
        """Publish a command on cmd_vel and keep its yaw rate (the next step's carry)."""
        msg = conv.command_message(v, omega, self.settings.cmd_vel_stamped, stamp,
                                   self.settings.robot_frame)
        self.cmd_pub.publish(msg)
        self._commanded_omega = omega
        return msg

    def publish_zero_command(self) -> None:
        """
        Publish one zero command now and wait (briefly) until its subscribers have it.

        The last command before planning stops (a managed node deactivating, the node
        shutting down): a base without a command timeout of its own keeps the last one.
        """
        self._publish_command(0.0, 0.0, self.get_clock().now().to_msg())
        # reliable: a publisher destroyed at once can take the sample with it
        self.cmd_pub.wait_for_all_acked(Duration(seconds=STOP_ACK_S))

    def destroy_node(self) -> None:
        """Stop the robot (one zero command if it was planning), then destroy the node."""
        if self.active and getattr(self, 'cmd_pub', None) is not None and self.context.ok():
            self.active = False
            try:
                self.publish_zero_command()
                self.get_logger().info('stopping: one zero command sent')
            except Exception as err:  # noqa: B902 - rclpy raises RCLError, not exported
                self.get_logger().error(f'could not send the zero command: {err}')
        super().destroy_node()

    # ------------------------------------------------------------ static obstacles
    def _static_points(self, obs: Observation) -> np.ndarray:
        """
        Return (P, 3) every static point of this step, less those a tracked person explains.

        The walls file's circles, the costmap's cells and the latest scan's returns, if that
        is not older than scan_timeout.
        """
        static, settings = self.static, self.settings
        if static.scan_waiting is not None:
            self._place_scan()      # no odometry of its stamp came: the latest stands in
        parts = [self.file_points, static.costmap_points]
        age = static.scan_age(self._now_ns())
        if age is not None and age > settings.scan_timeout:
            self._warn('scan old', f'scan is {age:.2f} s old (scan_timeout '
                                   f'{settings.scan_timeout:g} s): its points are not used')
        elif static.scan_points is not None:
            parts.append(static.scan_points)
        points = np.concatenate(parts)
        people = np.concatenate([obs.human_states[:, :2], obs.peripheral_states[:, :2]])
        if len(points) and len(people) and settings.human_filter_radius > 0:
            # a person seen by the laser (or marked in a costmap) is the person's model's
            points = points[~within_any(points, people, settings.human_filter_radius)]
        return points

    def _with_static_obstacles(self, scene: Scene) -> tuple[Scene, StaticObstacles, str]:
        """
        Return (the scene with this step's goal and obstacles, those obstacles, goal problem).

        The goal problem says why the goal cannot be reached ('' if it can). Only the points
        a plan of this step can reach are handed over, those within obstacle_reach of the
        robot or of a modelled person (the planner crops again).
        """
        obs = scene.observation
        robot = obs.robot_state[:2]
        points = self._static_points(obs)
        goal_problem = self._static_goal_problem(self.inputs.goal, points)
        centres = np.vstack([robot[None], obs.human_states[:, :2]])
        reach = self.obstacle_reach + (float(points[:, 2].max()) if len(points) else 0.0)
        near = points[within_any(points, centres, reach)]
        static = StaticObstacles(near, self.file_polygons)
        goal = obs.robot_goal
        self.static.route_blocked = ''
        if self.static.route is not None:
            goal = self.static.route.goal(robot, self.settings.route_lookahead)
            self._check_route(static)
        self.static.used_points = len(near)
        obs = dataclasses.replace(obs, robot_goal=goal, obstacle_points=near,
                                  obstacle_polygons=self.file_polygons)
        return dataclasses.replace(scene, observation=obs), static, goal_problem

    def _static_goal_problem(self, goal: np.ndarray, points: np.ndarray) -> str:
        """
        Say why the goal cannot be reached among this step's obstacles ('' if it can).

        The planner says it too (PlanDiagnostics.goal_blocked), of the obstacles within its
        reach; this asks the same of every obstacle near the goal, however far it is.
        """
        clearance = self.agent_radius
        g = goal[:2]
        near = points[within_any(points, g[None], clearance + float(points[:, 2].max()))] \
            if len(points) else points
        return goal_blocked(StaticObstacles(near, self.file_polygons), g, clearance)

    def _check_route(self, static: StaticObstacles) -> None:
        """Warn when the route ahead passes nearer an obstacle than the robot may go."""
        route, stop = self.static.route, self.core_params.safety.obstacle_stop_distance
        start = route.progress
        end = min(route.length, start + self.settings.route_lookahead)
        if not len(static):
            return
        # RouteFollower.point_at for every sample at once
        along = np.clip(np.arange(start, end + ROUTE_CHECK_SPACING, ROUTE_CHECK_SPACING),
                        0.0, route.length)
        samples = np.column_stack([np.interp(along, route.arc, route.points[:, 0]),
                                   np.interp(along, route.arc, route.points[:, 1])])
        distance = static.distance(samples)
        k = int(np.argmin(distance))
        if distance[k] < stop:
            x, y = samples[k]
            self.static.route_blocked = (
                f'the route passes {max(distance[k], 0.0):.2f} m from an obstacle at '
                f'[{x:.2f}, {y:.2f}], nearer than safety.obstacle_stop_distance {stop:g} m: '
                f'the robot keeps its distance and may not get past')
            self._warn('route blocked', self.static.route_blocked)

    def _to_go(self) -> float:
        """Return how far (m) the robot still has to go: along its route, or to its goal."""
        route = self.static.route
        return route.length - route.progress if route is not None \
            else self.inputs.goal_distance()

    def _check_progress(self, scene: Scene, static: StaticObstacles,
                        goal_problem: str = '') -> None:
        """Warn, with the reason, when planning does not bring the robot nearer its goal."""
        goal = self.inputs.goal
        still_s = self.goal_progress.stalled_s(goal, self._to_go(), self._now_ns())
        if goal_problem:
            blocked = goal_problem
        elif still_s is None:
            if self.blocked:
                self.get_logger().info('goal no longer blocked: the robot is getting nearer')
            self.blocked = ''
            return
        else:
            nearest = nearest_to(goal, scene)
            who = (f'{nearest[0]!r} {nearest[1]:.1f} m from the goal' if nearest is not None
                   and nearest[1] <= NEAR_GOAL_M else 'nobody tracked near the goal')
            blocked = (f'goal blocked: no progress for {still_s:.0f} s '
                       f'({self._to_go():.2f} m to go), {who}')
            robot = scene.observation.robot_state[:2]
            distance = float(static.distance(robot)[0]) if len(static) else math.inf
            if distance <= NEAR_OBSTACLE_M:
                blocked += f', an obstacle {distance:.2f} m from the robot'
            if self.static.route_blocked:
                blocked += f'; {self.static.route_blocked}'
        self.blocked = blocked
        if self.throttle.ready('goal blocked'):
            self.get_logger().warning(self.blocked)

    def _set_mode(self, mode: str, reason: str) -> None:
        if mode != self._last_mode:
            self.get_logger().info(f'mode {self._last_mode} -> {mode}: {reason}')
        self._last_mode, self._last_reason = mode, reason

    def _plan(self, scene: Scene) -> tuple[PlanResult | None, LimitedCommand, str, str]:
        """
        Plan for the scene: (result or None, the command to publish, mode, reason).

        Brakes on a planning error; the command is within the limits whatever the policy
        answered, and capped at careful_speed in a careful period.
        """
        obs = scene.observation
        start, start_cpu = time.perf_counter(), time.thread_time()
        try:
            result = self.policy.plan(obs)
        except Exception as err:   # never crash on a planning error: brake and say why
            if self.throttle.ready('plan error'):
                self.get_logger().error(f'planning failed ({type(err).__name__}: {err}); '
                                        f'braking within the limits')
            result = None
        elapsed_ms = 1e3 * (time.perf_counter() - start)
        cpu_ms = 1e3 * (time.thread_time() - start_cpu)
        if result is None:
            v, omega = braking_command(obs.robot_state, self.core_params)
            mode, reason = FALLBACK_BRAKE, 'planning raised an error'
        else:
            v, omega = result.unicycle_command()
            # the planner numbers the agents it mentions; the node names them by track id
            mode, reason = result.diagnostics.mode, scene.named(result.diagnostics.message) or 'ok'
        budget_ms = self.core_params.max_planning_ms if self.core_params.max_planning_ms > 0 \
            else 1e3 / self.settings.rate_hz
        cut_short = self.stats.record_plan(result, elapsed_ms, budget_ms, cpu_ms)
        if self.core_params.max_planning_ms > 0:
            # a step the deadline cut short: model one person fewer (core/selection.py)
            self.selection.max_modelled = self.modelled_cap.update(cut_short)
        careful_speed = self.settings.careful_speed if scene.careful else None
        command = command_within_limits(v, omega, obs.robot_state, self.core_params,
                                        careful_speed)
        return result, command, mode, reason

    def _report_tracks(self, scene: Scene) -> None:
        """Log when agents start being held as obstacles and when a careful period starts/ends."""
        self.stats.overlaps = overlaps(scene, 2.0 * self.agent_radius)
        if self.stats.overlaps:
            self._warn('people overlap', f'{"; ".join(self.stats.overlaps[:5])}'
                                         f'{"; ..." if len(self.stats.overlaps) > 5 else ""}')
        if scene.beyond_caps:
            self._warn('people beyond caps', (
                f'{len(scene.modelled) + len(scene.peripheral) + len(scene.beyond_caps)} '
                f'people tracked: {len(scene.modelled)} modelled (max_modelled_humans '
                f'{self.settings.max_modelled_humans}), {len(scene.peripheral)} at constant '
                f'velocity (max_peripheral_humans {self.settings.max_peripheral_humans}); '
                f'{len(scene.beyond_caps)} that interact least with the plan take no part in '
                f'it: {", ".join(scene.beyond_caps[:10])}'
                f'{", ..." if len(scene.beyond_caps) > 10 else ""}'))
        newly_held = [name for name in scene.held if name not in self.stats.held]
        if newly_held:
            self.get_logger().warning(
                f'no valid pose of {", ".join(newly_held)} for human_drop_timeout '
                f'{self.settings.human_drop_timeout:g} s: held as obstacles where last seen, '
                f'for hold_time {self.settings.hold_time:g} s')
        if bool(scene.careful) != bool(self.stats.careful):
            if scene.careful:
                self.get_logger().warning(
                    f'{", ".join(scene.careful)} forgotten: proceeding carefully (speed at most '
                    f'careful_speed {self.settings.careful_speed:g} m/s) for hold_time '
                    f'{self.settings.hold_time:g} s')
            else:
                self.get_logger().info('careful period over')

    def _report_command(self, command: LimitedCommand) -> None:
        """Count a changed command, and say why (throttled)."""
        self.stats.record_command(command)
        if command.limited and self.throttle.ready('command limited'):
            self.get_logger().warning(
                f'command brought within the limits: {command.limited} '
                f'({self.stats.commands_limited} commands limited so far)')

    def plan_and_publish(self, stamp_ns: int) -> Twist | TwistStamped:
        """
        Plan from the latest inputs, publish the command and return it: the command path.

        Publishes the plans and the markers, too. The timer (or, in lockstep, a complete
        state set) calls it once its inputs are there: odometry and a goal.
        """
        settings = self.settings
        last = self.stats.last_result
        # the inputs as they will be when this step's command takes effect: about one
        # planning time from now (the last step's, at most a period)
        times = self.stats.planning_ms
        ahead_s = min(times.last, 1e3 / settings.rate_hz) / 1e3 if times.count else 0.0
        scene = self.inputs.observation(self._now_ns(), self.ageing, self.walls,
                                        self.selection,
                                        last.robot_states if last is not None else None,
                                        ahead_s=ahead_s, yaw_rate=self._commanded_omega)
        scene, static, goal_problem = self._with_static_obstacles(scene)
        self._report_tracks(scene)
        result, command, mode, reason = self._plan(scene)
        self.stats.record_scene(scene, result)
        self._check_progress(scene, static, goal_problem)
        self._report_command(command)
        stamp = conv.ns_to_stamp(stamp_ns)
        self.stats.counts[mode] += 1
        self.stats.last_stamp = stamp_ns
        self._set_mode(mode, reason)
        if mode != PLANNING and self.throttle.ready(f'mode {mode}'):
            self.get_logger().warning(f'{mode}: {reason}')
        # the command's time is when it is given (the odometry stamp can be anything: 0 s
        # from a fresh simulator, a stale clock); in lockstep it names the state it answers
        command_stamp = stamp if settings.lockstep else self.get_clock().now().to_msg()
        msg = self._publish_command(command.v, command.omega, command_stamp)
        if result is not None:
            self._publish_paths(result, scene, stamp)
        self._publish_markers(stamp, scene)
        return msg

    # ------------------------------------------------------------ outputs
    def _publish_paths(self, result: PlanResult, scene: Scene, stamp) -> None:
        """Publish the robot's plan and every agent's predicted path."""
        dt, frame_id = result.dt, self.settings.frame_id
        self.plan_pub.publish(conv.states_to_path(result.robot_states, stamp, frame_id, dt))
        horizon = len(result.robot_states) - 1
        paths = {**dict(zip(scene.modelled, result.human_states)),
                 **scene.peripheral_predictions(horizon, dt)}
        for name, states in paths.items():
            if name in self.pred_pubs:      # (a person dropped since its scene was made)
                self.pred_pubs[name].publish(conv.states_to_path(states, stamp, frame_id, dt))

    def _publish_markers(self, stamp, scene: Scene | None = None) -> None:
        header = Header(stamp=stamp, frame_id=self.settings.frame_id)
        obs = scene.observation if scene is not None else None
        robot = obs.robot_state if obs is not None else self.inputs.robot_state
        humans = dict(zip(scene.modelled, obs.human_states)) if obs is not None else {}
        goals = self.inputs.human_goals(humans)
        status = f'{self._last_mode}: {self._last_reason}'
        self.marker_pub.publish(conv.scene_markers(
            header, robot, self.inputs.goal, humans, goals,
            scene.peripheral if scene is not None else {}, self.agent_radius, status,
            held=scene.held if scene is not None else {}))

    def diagnostic_values(self) -> dict[str, Any]:
        """Return everything /diagnostics reports."""
        values = self.stats.values(self._last_mode, self._last_reason, self.method)
        values['goal_blocked'] = self.blocked
        static = self.static
        values['obstacle_points'] = static.used_points
        values['scan_points'] = len(static.scan_points) if static.scan_points is not None \
            else 0
        values['scan_age_s'] = static.scan_age(self._now_ns())
        values['costmap_points'] = len(static.costmap_points)
        values['costmap_pool'] = static.costmap_pool
        route = static.route
        values['route_points'] = len(route.points) if route is not None else 0
        values['route_to_go_m'] = route.length - route.progress if route is not None else None
        values['route_blocked'] = static.route_blocked
        values['people_discovered'] = ','.join(self.people)
        values['people_tracked'] = len(self.inputs.tracks)
        values['max_modelled_humans'] = self.settings.max_modelled_humans
        values['humans_modelled_cap'] = self.modelled_cap.now
        return values

    def diagnostic_status(self) -> tuple[int, str]:
        """Return the /diagnostics level (DiagnosticStatus.OK/WARN as int) and message."""
        mode = self._last_mode
        if mode == PLANNING and self.blocked:
            return DiagnosticStatus.WARN[0], self.blocked
        # at the goal is where the robot should be: OK; waiting for input or braking: WARN
        level = DiagnosticStatus.OK if mode in (PLANNING, STOPPED) else DiagnosticStatus.WARN
        return level[0], f'{mode}: {self._last_reason}'

    @quiet_after_shutdown
    def _publish_diagnostics(self) -> None:
        level, message = self.diagnostic_status()
        self.diag_pub.publish(conv.diagnostic_array(
            self.get_clock().now().to_msg(),
            f'{self.get_fully_qualified_name()}: {PLANNER_STATUS_SUFFIX}',
            level, message, self.diagnostic_values(), hardware_id='robot'))


class PlannerNode(PlannerCore, Node):
    """The plain planner node; raises ValueError at construction on a bad parameter."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.declare_and_validate()
        self.open_interfaces(self.create_publisher)
        self.start_timers()
        self.log_started()


def main(args: list[str] | None = None) -> int:
    """Console entry point ``planner``."""
    return run_node(PlannerNode, args, declare_planner_parameters)


if __name__ == '__main__':
    raise SystemExit(main())
