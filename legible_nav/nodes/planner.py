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
``<id>/pose``, ``<id>/twist``, ``<id>/goal_pose``; publishes ``cmd_vel``, ``plan``,
``<id>/predicted_path``, ``markers`` and ``/diagnostics`` (1 Hz). See ros_interface.md.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass
import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from legible_nav.core.datatypes import Observation, PlanResult
from legible_nav.core.params import AgentCost, method_preset, PlannerParams
from legible_nav.core.prediction import inferred_goal
from legible_nav.core.safety import braking_control
from legible_nav.nodes import conversions as conv
from legible_nav.nodes.node_tools import check_range, declare, quiet_after_shutdown, Throttle
from legible_nav.sim.policies import make_robot_policy, ROBOT_METHODS
from nav_msgs.msg import Odometry, Path
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray


NODE_NAME = 'planner'
PLANNING = 'planning'
WAITING = 'waiting_for_input'
STOPPED = 'stopped'
FALLBACK_BRAKE = 'fallback_brake'

# Ranges of the core's tunables as the parameter descriptors advertise them (closed); the
# dataclasses then check open ends, e.g. dt > 0, and cross-field rules, e.g. v_max > v_min.
TOP_RANGES = {
    'dt': (0.0, 1.0, 'planner time step (s)'),
    'horizon': (2, 400, 'planning horizon N (steps)'),
    'ibr_rounds': (1, 50, 'IBR rounds K'),
    'ibr_tolerance': (0.0, 10.0, 'stop IBR early when no plan moves more (m); 0 = never'),
    'respond': (None, None, 'modelled humans respond to the robot (false = OC)'),
    'wall_slack_weight': (0.0, 1e9, 'weight of the wall-constraint slack'),
    'max_planning_ms': (0.0, 1e6, 'deadline per planning step (ms): no IBR round starts '
                        'that would end after it; 0 = none'),
}
COST_RANGES = {
    'control_weights': (None, None, 'R = diag(w_omega, w_a) of the running control cost'),
    'markup': (0.5, 2.0, 'markup mu: running control cost weighted mu^(t+1)'),
    'goal_weights': (None, None, 'Q_N on the final position [wx, wy]'),
    'trust_weight': (0.0, 1e6, 'beta, proximal cost around the previous iterate'),
    'slack_weight': (0.0, 1e7, 'gamma_0 on collision slack squared'),
    'slack_discount': (0.0, 1.0, 'gamma: slack at step t weighted gamma^t'),
    'budget': (-1.0, 100.0, 'inconvenience budget rho; negative = off'),
    'collision_radius': (0.0, 10.0, 'collision radius r = sum of both radii (m)'),
    'inconvenience_weights': (None, None, 'convenience weights [w1, w2, w3]'),
    'ideal_iterations': (1, 50, 'SCP iterations of the ideal problem'),
    'follower_iterations': (1, 50, 'SCP iterations per follower solve (per IBR round)'),
}
LIMIT_RANGES = {
    'omega_max': (0.0, 10.0, 'yaw-rate limit (rad/s)'),
    'accel_max': (0.0, 20.0, 'acceleration limit (m/s^2)'),
    'v_min': (-5.0, 5.0, 'lowest speed (m/s)'),
    'v_max': (-5.0, 10.0, 'highest speed (m/s), > v_min'),
}
SOLVER_RANGES = {
    'eps_abs': (0.0, 1.0, 'OSQP absolute tolerance'),
    'eps_rel': (0.0, 1.0, 'OSQP relative tolerance'),
    'max_iter': (10, 10**6, 'OSQP iteration limit'),
    'check_termination': (1, 1000, 'OSQP termination check interval'),
    'polishing': (None, None, 'OSQP solution polishing'),
    'budget_iterations': (1, 100, 'most budget corrections per solve'),
}


SAFETY_RANGES = {
    'enabled': (None, None, 'safety layer: re-plan against constant-velocity predictions'),
    'radius': (0.0, 10.0, 'clearance wanted from the predictions (m)'),
    'check_time': (0.0, 60.0, 'how far ahead the predictions are trusted (s)'),
    'slack_weight': (0.0, 1e7, 'gamma_0 of the re-solve'),
    'iterations': (1, 20, 'SCP iterations of the re-solve'),
    'brake_radius': (0.0, 10.0, 'closer than this: brake if that helps (m)'),
}
SECTION_RANGES = {'': TOP_RANGES, 'ego': COST_RANGES, 'other': COST_RANGES,
                  'limits': LIMIT_RANGES, 'solver': SOLVER_RANGES, 'safety': SAFETY_RANGES}
#: Node parameters (besides every core tunable) that may change while the node runs.
RUNTIME_NODE_PARAMETERS = ('goal_tolerance', 'odom_timeout', 'human_timeout',
                           'human_drop_timeout')


def _core_value(name: str, value: Any) -> Any:
    """Convert a ROS parameter value to what the core dataclass field wants."""
    if name.rpartition('.')[2] == 'budget' and value is not None and value < 0:
        return None
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return tuple(float(v) for v in value)
    return value


def updated_core_parameters(current: PlannerParams,
                            changes: dict[str, Any]) -> PlannerParams:
    """
    Return current with the ROS parameters in changes (``dt``, ``ego.markup``...) applied.

    Raises ValueError naming the parameter when a name is not a core tunable or the
    dataclasses refuse a value (their own range and cross-field checks, e.g. v_max > v_min).
    """
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = collections.defaultdict(dict)
    for name, value in changes.items():
        section, _, field = name.rpartition('.')
        holder = getattr(current, section, None) if section else current
        if holder is None or not dataclasses.is_dataclass(holder) or \
                field not in {f.name for f in dataclasses.fields(holder)} or \
                (not section and dataclasses.is_dataclass(getattr(current, field))):
            raise ValueError(f'parameter {name} is not a planner tunable')
        low, high, _ = SECTION_RANGES.get(section, {}).get(field, (None, None, ''))
        if low is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            check_range(name, value, low, high)
        (nested[section] if section else top)[field] = _core_value(name, value)
    try:
        for section, values in nested.items():
            try:
                top[section] = dataclasses.replace(getattr(current, section), **values)
            except ValueError as err:
                text = str(err)
                for key in values:
                    text = text.replace(f'parameter {key} ', f'parameter {section}.{key} ')
                raise ValueError(text) from None
        return dataclasses.replace(current, **top)
    except TypeError as err:      # a wrong kind of value the descriptors let through
        raise ValueError(f'parameters {sorted(changes)}: {err}') from None


def declare_core_parameters(node: Node, preset: PlannerParams) -> PlannerParams:
    """
    Declare every PlannerParams field (preset values as defaults) and build the params.

    Nested dataclasses become dotted names (``ego.markup``). Fields without an entry in
    SECTION_RANGES (added to the core later) are declared too, without a range. Errors name
    the ROS parameter and the allowed range.
    """
    def declare_field(prefix: str, section: str, f: dataclasses.Field, default: Any) -> Any:
        name = f.name
        low, high, text = SECTION_RANGES.get(section, {}).get(
            name, (None, None, f'{prefix}{name} (see legible_nav.core.params)'))
        if name == 'budget' and default is None:
            default = -1.0
        if isinstance(default, tuple):
            default = [float(v) for v in default]
        if isinstance(default, int) and not isinstance(default, bool) and \
                str(f.type).startswith('float'):
            default = float(default)      # a float field with an int default: keep it double
        return declare(node, f'{prefix}{name}', default, text, low=low, high=high)

    def build(prefix: str, cls: type, values: dict[str, Any]) -> Any:
        if cls is AgentCost and values.get('budget') is not None and values['budget'] < 0:
            values['budget'] = None
        try:
            return cls(**values)
        except ValueError as err:
            # The dataclass names its field; name the ROS parameter instead.
            text = str(err)
            for key in values:
                text = text.replace(f'parameter {key} ', f'parameter {prefix}{key} ')
            raise ValueError(text) from None

    top: dict[str, Any] = {}
    for f in dataclasses.fields(preset):
        value = getattr(preset, f.name)
        if dataclasses.is_dataclass(value):
            prefix = f'{f.name}.'
            sub = {g.name: declare_field(prefix, f.name, g, getattr(value, g.name))
                   for g in dataclasses.fields(value)}
            top[f.name] = build(prefix, type(value), sub)
        else:
            top[f.name] = declare_field('', '', f, value)
    return build('', PlannerParams, top)


@dataclass
class Track:
    """The latest valid messages of one tracked agent (a human or a peripheral agent)."""

    xy_yaw: tuple[float, float, float] | None = None
    pose_stamp: int | None = None          # header stamp, ns
    pose_received: int | None = None       # node clock, ns
    twist: TwistStamped | None = None
    twist_stamp: int | None = None
    goal: np.ndarray | None = None
    yaw_used: float | None = None          # last unwrapped yaw handed to the planner

    def state(self, world_frame: str) -> np.ndarray:
        """[x, y, yaw, v] with the yaw unwrapped against the last one used."""
        x, y, yaw = self.xy_yaw
        yaw = conv.unwrap_yaw(yaw, self.yaw_used)
        v = 0.0 if self.twist is None else conv.forward_speed(self.twist, yaw, world_frame)
        return np.array([x, y, yaw, v])


class PlannerNode(Node):
    """The planner node; raises ValueError at construction on a bad parameter."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.throttle = Throttle()
        self._declare_parameters()
        self._counts: collections.Counter[str] = collections.Counter()
        self._qp_status: collections.Counter[str] = collections.Counter()
        self._planning_ms: collections.deque[float] = collections.deque(maxlen=100_000)
        self._last_result: PlanResult | None = None
        self._last_mode = WAITING
        self._last_reason = 'no odometry yet'
        self._last_stamp: int | None = None
        self._rejected = 0
        self._modelled: list[str] = []       # humans in the last plan's IBR
        self._peripheral: list[str] = []     # agents it predicted at constant velocity
        self._overruns = 0
        self._deadline_hits = 0
        # Latest inputs.
        self._odom_xy_yaw_v: np.ndarray | None = None
        self._odom_stamp: int | None = None
        self._odom_received: int | None = None
        self._robot_yaw_used: float | None = None
        self._goal: np.ndarray | None = None
        self._tracks = {name: Track() for name in self.human_ids + self.peripheral_ids}
        # Lockstep: the state stamp last answered and its command (re-sent on a repeat).
        self._answered_stamp: int | None = None
        self._answered_msg: TwistStamped | None = None

        cmd_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type = TwistStamped if self.cmd_vel_stamped else Twist
        self.cmd_pub = self.create_publisher(cmd_type, 'cmd_vel', cmd_qos)
        self.plan_pub = self.create_publisher(Path, 'plan', 10)
        self.marker_pub = self.create_publisher(MarkerArray, 'markers', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pred_pubs = {name: self.create_publisher(Path, f'{name}/predicted_path', 10)
                          for name in self.human_ids + self.peripheral_ids}

        self.create_subscription(Odometry, 'odom', self._on_odom, 10)
        self._subscribe_goal('goal_pose', self._on_goal)
        for name in self.human_ids + self.peripheral_ids:
            self.create_subscription(PoseStamped, f'{name}/pose',
                                     lambda m, n=name: self._on_pose(n, m),
                                     qos_profile_sensor_data)
            self.create_subscription(TwistStamped, f'{name}/twist',
                                     lambda m, n=name: self._on_twist(n, m),
                                     qos_profile_sensor_data)
            self._subscribe_goal(f'{name}/goal_pose', lambda m, n=name: self._on_human_goal(n, m))

        if not self.lockstep:
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics)
        # Registered last: declaring the parameters above must not run it.
        self.add_on_set_parameters_callback(self._on_set_parameters)
        timing = 'lockstep' if self.lockstep else f'{self.rate_hz:g} Hz'
        cmd_kind = 'TwistStamped' if self.cmd_vel_stamped else 'Twist'
        self.get_logger().info(f'method {self.method}, humans {self.human_ids}, {timing}, '
                               f'cmd_vel {cmd_kind}, frame {self.frame_id}')

    # ------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        self.method = declare(self, 'method', 'ours', 'robot method preset',
                              choices=ROBOT_METHODS, read_only=True)
        preset = method_preset(self.method) if self.method in ('ours', 'oc', 'vibr') \
            else method_preset('ours')
        self.core_params = declare_core_parameters(self, preset)
        self.goal_tolerance = declare(
            self, 'goal_tolerance', 0.2, 'stop when the robot is this close to its goal (m); '
            '0 = never stop', low=0.0, high=100.0)
        self.odom_timeout = declare(
            self, 'odom_timeout', 0.5, 'odometry older than this (s) stops the robot',
            low=0.0, high=3600.0)
        self.human_timeout = declare(
            self, 'human_timeout', 1.0, 'a human track older than this (s) is predicted at '
            'constant velocity as a peripheral agent', low=0.0, high=3600.0)
        self.human_drop_timeout = declare(
            self, 'human_drop_timeout', 3.0, 'a human track older than this (s) is dropped',
            low=0.0, high=3600.0)
        if self.human_drop_timeout < self.human_timeout:
            raise ValueError(f'parameter human_drop_timeout = {self.human_drop_timeout} must '
                             f'be >= human_timeout = {self.human_timeout}')
        self.human_ids = list(declare(
            self, 'humans', ['human'], 'ids of the humans the robot interacts with: topics '
            '<id>/pose, <id>/twist, <id>/goal_pose') or [])
        self.peripheral_ids = list(declare(
            self, 'peripheral', Parameter.Type.STRING_ARRAY, 'ids of agents predicted at '
            'constant velocity, never modelled as responding') or [])
        for name in self.human_ids + self.peripheral_ids:
            if not name or name.startswith('/') or ' ' in name:
                raise ValueError(f'parameter humans / peripheral: bad id {name!r} (a relative '
                                 f'topic prefix such as "human")')
        if len(set(self.human_ids + self.peripheral_ids)) != len(self.human_ids +
                                                                 self.peripheral_ids):
            raise ValueError('parameters humans and peripheral: ids must be unique')
        self.rate_hz = declare(self, 'rate_hz', 10.0, 'planning rate (Hz)', low=0.1,
                               high=100.0)
        check_range('rate_hz', self.rate_hz, 0.0, 100.0, low_open=True)
        self.cmd_vel_stamped = declare(
            self, 'cmd_vel_stamped', False, 'publish cmd_vel as TwistStamped (as Nav2 '
            'enable_stamped_cmd_vel) instead of Twist', read_only=True)
        self.frame_id = declare(self, 'frame_id', 'odom', 'world frame of poses and goals; '
                                'messages in other frames are rejected', read_only=True)
        self.robot_frame = declare(self, 'robot_frame', 'base_link',
                                   'frame_id of a stamped cmd_vel', read_only=True)
        self.lockstep = declare(
            self, 'lockstep', False, 'plan once per new state set (odometry and every track '
            'with the same stamp) and answer with its stamp, for the lockstep simulator',
            read_only=True)
        self.walls_file = declare(
            self, 'walls_file', '', "a scenario YAML whose 'walls' the planner avoids "
            "('' = none)", read_only=True)
        if self.lockstep and not self.cmd_vel_stamped:
            raise ValueError('parameter lockstep = true needs cmd_vel_stamped = true: the '
                             'simulator matches each command to its state by the stamp')
        self.walls: tuple = ()
        if self.walls_file:
            from legible_nav.sim.scenarios import load_scenario_file
            try:
                self.walls = load_scenario_file(self.walls_file).walls
            except ValueError as err:
                raise ValueError(f'parameter walls_file = {self.walls_file!r}: {err}') from None
        if self.lockstep and self.core_params.max_planning_ms > 0:
            self.get_logger().warning(
                'lockstep with max_planning_ms > 0: the deadline depends on the CPU, so runs '
                'are not exactly reproducible (set max_planning_ms: 0.0)')
        if self.method in ('ours', 'oc', 'vibr'):
            from legible_nav.core.planner import Planner
            self.policy = Planner(self.core_params, name='robot')
        else:
            self.get_logger().info(f'method {self.method}: the IBR parameters do not apply')
            self.policy = make_robot_policy(self.method)
        self.agent_radius = 0.5 * self.core_params.ego.collision_radius

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """
        Validate a run-time parameter change and apply it, or refuse it with the reason.

        rclpy has checked read-only flags, types and the descriptor ranges already; this
        checks the rest through the core dataclasses (open ends, cross-field rules) and
        applies all changes or none. A new core parameter set starts a new Planner (its warm
        start is dropped); rate_hz and the read-only parameters need a restart.
        """
        core: dict[str, Any] = {}
        node_values = {name: getattr(self, name) for name in RUNTIME_NODE_PARAMETERS}
        try:
            for param in params:
                if param.name == 'use_sim_time':
                    continue          # rclpy's own parameter: rclpy applies it
                if param.name in RUNTIME_NODE_PARAMETERS:
                    node_values[param.name] = float(param.value)
                elif param.name in ('rate_hz', 'humans', 'peripheral'):
                    raise ValueError(f'parameter {param.name} cannot change while the node '
                                     f'runs; restart the node with the new value')
                else:
                    core[param.name] = param.value
            drop, stale = node_values['human_drop_timeout'], node_values['human_timeout']
            if drop < stale:
                raise ValueError(f'parameter human_drop_timeout = {drop} must be >= '
                                 f'human_timeout = {stale}')
            new_core = updated_core_parameters(self.core_params, core) if core else None
        except ValueError as err:
            self.get_logger().warning(f'parameter change refused: {err}')
            return SetParametersResult(successful=False, reason=str(err))
        for name, value in node_values.items():
            setattr(self, name, value)
        if new_core is not None:
            self.core_params = new_core
            self.agent_radius = 0.5 * new_core.ego.collision_radius
            if self.method in ('ours', 'oc', 'vibr'):
                from legible_nav.core.planner import Planner
                self.policy = Planner(new_core, name='robot')
        changed = ', '.join(f'{p.name} = {p.value!r}' for p in params)
        self.get_logger().info(f'parameters set: {changed}')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _reject(self, key: str, err: Exception) -> None:
        """Count and (throttled) warn about an input that is not used."""
        self._rejected += 1
        if self.throttle.ready(key):
            self.get_logger().warning(f'{key}: {err} (ignored; {self._rejected} inputs '
                                      f'rejected so far)')

    def _subscribe_goal(self, topic: str, callback) -> None:
        """
        Subscribe a goal topic for latched (transient local) and plain (RViz) publishers.

        A transient-local subscription gets the goal a publisher sent before this node
        started; a volatile one is needed too, because a transient-local subscription does
        not match a volatile publisher such as RViz's '2D Goal Pose'.
        """
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        quiet = SubscriptionEventCallbacks(incompatible_qos=lambda _event: None)
        self.create_subscription(PoseStamped, topic, callback, latched, event_callbacks=quiet)
        self.create_subscription(PoseStamped, topic, callback, 10)

    def _on_odom(self, msg: Odometry) -> None:
        try:
            state = conv.odometry_to_state(msg, self.frame_id)
        except conv.InvalidMessage as err:
            self._reject('odom', err)
            return
        self._odom_xy_yaw_v = state
        self._odom_stamp = conv.stamp_to_ns(msg.header.stamp)
        self._odom_received = self._now_ns()
        self._on_input()

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            goal = conv.goal_from_pose(msg, self.frame_id)
        except conv.InvalidMessage as err:
            self._reject('goal_pose', err)
            return
        if self._goal is None or not np.array_equal(goal, self._goal):
            self.get_logger().info(f'goal [{goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}]')
        self._goal = goal
        self._on_input()

    def _on_pose(self, name: str, msg: PoseStamped) -> None:
        try:
            conv.check_frame(msg.header.frame_id, self.frame_id, f'{name}/pose')
            xy_yaw = conv.pose_to_xy_yaw(msg.pose, 'pose')
        except conv.InvalidMessage as err:
            self._reject(f'{name}/pose', err)
            return
        track = self._tracks[name]
        track.xy_yaw = xy_yaw
        track.pose_stamp = conv.stamp_to_ns(msg.header.stamp)
        track.pose_received = self._now_ns()
        self._on_input()

    def _on_twist(self, name: str, msg: TwistStamped) -> None:
        lin, ang = msg.twist.linear, msg.twist.angular
        values = [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]
        if not all(math.isfinite(v) for v in values):
            self._reject(f'{name}/twist', conv.InvalidMessage(f'twist is not finite: {values}'))
            return
        if math.hypot(lin.x, lin.y) > conv.MAX_ABS_SPEED:
            self._reject(f'{name}/twist', conv.InvalidMessage(
                f'speed {math.hypot(lin.x, lin.y):g} m/s is absurd'))
            return
        track = self._tracks[name]
        track.twist = msg
        track.twist_stamp = conv.stamp_to_ns(msg.header.stamp)
        self._on_input()

    def _on_human_goal(self, name: str, msg: PoseStamped) -> None:
        try:
            self._tracks[name].goal = conv.goal_from_pose(msg, self.frame_id)
        except conv.InvalidMessage as err:
            self._reject(f'{name}/goal_pose', err)

    @quiet_after_shutdown
    def _on_input(self) -> None:
        """Lockstep: plan as soon as a complete state set with a new stamp is in."""
        if not self.lockstep or self._odom_stamp is None:
            return
        stamp = self._odom_stamp
        for track in self._tracks.values():
            if track.pose_stamp != stamp or track.twist_stamp != stamp:
                return
        if stamp == self._answered_stamp:
            # The simulator repeated the state (a lost message): repeat the same answer
            # without planning again, so the planner's warm starts stay as in process.
            self.cmd_pub.publish(self._answered_msg)
            return
        if self._goal is None:
            self._set_mode(WAITING, 'lockstep: waiting for goal_pose')
            if self.throttle.ready('lockstep goal'):
                self.get_logger().warning('lockstep: a state arrived but no goal_pose yet; '
                                          'not answering until the goal arrives')
            return
        msg = self._plan_and_publish(stamp)
        self._answered_stamp, self._answered_msg = stamp, msg

    # ------------------------------------------------------------ planning
    @quiet_after_shutdown
    def _on_timer(self) -> None:
        now = self._now_ns()
        if self._odom_xy_yaw_v is None:
            return self._hold(WAITING, 'no odometry yet')
        age = (now - self._odom_received) / 1e9
        if age > self.odom_timeout:
            return self._hold(WAITING, f'odometry is {age:.2f} s old (odom_timeout '
                                       f'{self.odom_timeout:g} s)')
        if self._goal is None:
            return self._hold(WAITING, 'no goal yet (goal_pose)')
        dist = float(np.hypot(*(self._odom_xy_yaw_v[:2] - self._goal[:2])))
        if self.goal_tolerance > 0 and dist <= self.goal_tolerance:
            return self._hold(STOPPED, f'goal reached ({dist:.2f} m <= goal_tolerance '
                                       f'{self.goal_tolerance:g} m)')
        self._plan_and_publish(self._odom_stamp)

    def _hold(self, mode: str, reason: str) -> None:
        """Zero velocity, with the reason in the log (throttled) and the diagnostics."""
        self._set_mode(mode, reason)
        self._counts[mode] += 1
        stamp = self.get_clock().now().to_msg()
        self.cmd_pub.publish(conv.command_message(0.0, 0.0, self.cmd_vel_stamped, stamp,
                                                  self.robot_frame))
        if self.throttle.ready(f'hold {reason.split(" ")[0]}'):
            self.get_logger().warning(f'zero velocity: {reason}')
        self._publish_markers(conv.ns_to_stamp(self._odom_stamp or 0))

    def _set_mode(self, mode: str, reason: str) -> None:
        if mode != self._last_mode:
            self.get_logger().info(f'mode {self._last_mode} -> {mode}: {reason}')
        self._last_mode, self._last_reason = mode, reason

    def _observation(self, now: int) -> tuple[Observation, list[str], dict[str, np.ndarray]]:
        """Build the core's Observation from the latest inputs; say which humans it models."""
        robot = self._odom_xy_yaw_v.copy()
        robot[2] = conv.unwrap_yaw(robot[2], self._robot_yaw_used)
        self._robot_yaw_used = float(robot[2])
        humans, goals, names = [], [], []
        peripheral: dict[str, np.ndarray] = {}
        for name in self.human_ids + self.peripheral_ids:
            track = self._tracks[name]
            if track.xy_yaw is None:
                continue
            try:
                state = track.state(self.frame_id)
            except conv.InvalidMessage as err:
                self._reject(f'{name}/twist', err)
                continue
            age = 0.0 if self.lockstep else (now - track.pose_received) / 1e9
            if name in self.human_ids and age <= self.human_timeout:
                track.yaw_used = float(state[2])
                humans.append(state)
                goals.append(track.goal if track.goal is not None else inferred_goal(state))
                names.append(name)
            elif name in self.peripheral_ids or age <= self.human_drop_timeout:
                # Stale (or peripheral): where it would be now at constant velocity.
                track.yaw_used = float(state[2])
                moved = state.copy()
                moved[0] += state[3] * math.cos(state[2]) * age
                moved[1] += state[3] * math.sin(state[2]) * age
                peripheral[name] = moved
        self._modelled, self._peripheral = list(names), list(peripheral)
        obs = Observation(
            robot_state=robot, robot_goal=self._goal.copy(),
            human_states=np.array(humans).reshape(-1, 4),
            human_goals=np.array(goals).reshape(len(humans), 3) if humans else None,
            peripheral_states=np.array(list(peripheral.values())).reshape(-1, 4),
            walls=self.walls)
        return obs, names, peripheral

    def _plan_and_publish(self, stamp_ns: int) -> Twist | TwistStamped:
        """Plan from the latest inputs and publish the command, the plans and the markers."""
        now = self._now_ns()
        obs, names, peripheral = self._observation(now)
        start = time.perf_counter()
        try:
            result = self.policy.plan(obs)
        except Exception as err:   # never crash on a planning error: brake and say why
            if self.throttle.ready('plan error'):
                self.get_logger().error(f'planning failed ({type(err).__name__}: {err}); '
                                        f'braking within the limits')
            result = None
        elapsed_ms = 1e3 * (time.perf_counter() - start)
        stamp = conv.ns_to_stamp(stamp_ns)
        if result is None:
            u = braking_control(obs.robot_state, self.core_params)
            v, omega = float(obs.robot_state[3] + u[1] * self.core_params.dt), 0.0
            mode, reason = FALLBACK_BRAKE, 'planning raised an error'
        else:
            v, omega = result.unicycle_command()
            diag = result.diagnostics
            mode, reason = diag.mode, diag.message or 'ok'
            self._last_result = result
            for s in diag.qp_stats:
                self._qp_status[s.status] += 1
            if diag.message.startswith('deadline'):
                self._deadline_hits += 1
        budget_ms = self.core_params.max_planning_ms if self.core_params.max_planning_ms > 0 \
            else 1e3 / self.rate_hz
        if elapsed_ms > budget_ms:
            self._overruns += 1
        self._planning_ms.append(elapsed_ms)
        self._counts[mode] += 1
        self._last_stamp = stamp_ns
        self._set_mode(mode, reason)
        if mode != PLANNING and self.throttle.ready(f'mode {mode}'):
            self.get_logger().warning(f'{mode}: {reason}')
        msg = conv.command_message(v, omega, self.cmd_vel_stamped, stamp, self.robot_frame)
        self.cmd_pub.publish(msg)
        if result is not None:
            dt = result.dt
            self.plan_pub.publish(conv.states_to_path(result.robot_states, stamp,
                                                      self.frame_id, dt))
            for name, states in zip(names, result.human_states):
                self.pred_pubs[name].publish(conv.states_to_path(states, stamp,
                                                                 self.frame_id, dt))
            horizon = len(result.robot_states) - 1
            for name, state in peripheral.items():
                t = np.arange(horizon + 1) * dt
                cv = np.tile(state, (horizon + 1, 1))
                cv[:, 0] += state[3] * math.cos(state[2]) * t
                cv[:, 1] += state[3] * math.sin(state[2]) * t
                self.pred_pubs[name].publish(conv.states_to_path(cv, stamp, self.frame_id, dt))
        self._publish_markers(stamp, obs, names, peripheral)
        return msg

    # ------------------------------------------------------------ outputs
    def _publish_markers(self, stamp, obs: Observation | None = None,
                         names: list[str] | None = None,
                         peripheral: dict[str, np.ndarray] | None = None) -> None:
        header = Header(stamp=stamp, frame_id=self.frame_id)
        robot = obs.robot_state if obs is not None else self._odom_xy_yaw_v
        humans = dict(zip(names or [], obs.human_states)) if obs is not None else {}
        goals = {n: self._tracks[n].goal for n in humans if self._tracks[n].goal is not None}
        status = f'{self._last_mode}: {self._last_reason}'
        self.marker_pub.publish(conv.scene_markers(header, robot, self._goal, humans, goals,
                                                   peripheral or {}, self.agent_radius,
                                                   status))

    def diagnostic_values(self) -> dict[str, Any]:
        """Return everything /diagnostics reports."""
        times = np.array(self._planning_ms) if self._planning_ms else None
        values: dict[str, Any] = {
            'mode': self._last_mode, 'reason': self._last_reason, 'method': self.method,
            'plans': int(len(self._planning_ms)),
            'planning_ms_last': float(times[-1]) if times is not None else None,
            'planning_ms_mean': float(times.mean()) if times is not None else None,
            'planning_ms_max': float(times.max()) if times is not None else None,
            'planning_ms_median': float(np.median(times)) if times is not None else None,
            'planning_ms_p95': float(np.percentile(times, 95)) if times is not None else None,
            'deadline_overruns': self._overruns, 'deadline_hits': self._deadline_hits,
            'fallback_steps': sum(n for m, n in self._counts.items()
                                  if m.startswith('fallback')),
            'last_stamp_ns': self._last_stamp, 'rejected_inputs': self._rejected,
            'humans_modelled': ','.join(self._modelled),
            'agents_constant_velocity': ','.join(self._peripheral),
        }
        for mode, n in sorted(self._counts.items()):
            values[f'steps_{mode}'] = n
        for status, n in sorted(self._qp_status.items()):
            values[f'qp_status_{status.replace(" ", "_")}'] = n
        res = self._last_result
        if res is not None:
            d = res.diagnostics
            values['ibr_rounds'] = d.ibr_rounds
            values['max_slack'] = float(d.max_slack)
            values['qp_failures_last'] = d.qp_failures
            for agent, v in d.inconvenience.items():
                values[f'inconvenience_{agent}'] = float(v)
        return values

    @quiet_after_shutdown
    def _publish_diagnostics(self) -> None:
        values = self.diagnostic_values()
        mode = self._last_mode
        level = DiagnosticStatus.OK if mode == PLANNING else DiagnosticStatus.WARN
        self.diag_pub.publish(conv.diagnostic_array(
            self.get_clock().now().to_msg(),
            f'{self.get_fully_qualified_name()}: legible_nav planner',
            level[0], f'{mode}: {self._last_reason}', values, hardware_id='robot'))


def main(args: list[str] | None = None) -> int:
    """Console entry point ``planner``."""
    from legible_nav.nodes.common import run_node
    return run_node(PlannerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
