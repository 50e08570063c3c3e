"""
The planner node's ROS parameters, derived from the one schema of legible_nav.core.params.

Every core tunable is a ROS parameter of its own: ``PlannerParams`` fields by name (``dt``),
nested ones dotted (``ego.markup``, ``limits.v_max``); the node's own parameters are the
fields of ``PlannerNodeParams`` below. Each one's description and allowed range come from its
field's ``Spec``, so ``ros2 param describe``, the start-up checks and the checks of
``ros2 param set`` cannot disagree. ROS ranges are closed: an open end, e.g. dt > 0, is
advertised as the closed range with "(0, 1]" in ``additional_constraints`` and refused by
the dataclass. A field that may be None (``budget``) takes a negative number for None on
ROS, so its range starts at ``ROS_NONE``.

The node's defaults are those of the shipped config/planner.yaml (one schema): the core's
tunables of the method preset as a robot runs them (``node_core_defaults``: the safety
behaviour on, an 80 ms planning deadline) and the ``PlannerNodeParams`` defaults below
(cmd_vel as TwistStamped). A node started without the file runs as with it.

A node parameter marked ``READ_ONLY`` cannot change (rclpy refuses), one marked ``RESTART``
is refused by the node with the reason; the operator's limits (``OPERATOR_LIMITS``, and node
parameters marked ``LIMIT``) are refused the same way unless the node was started with
``allow_runtime_limit_changes: true``; every other parameter may change while the node
runs. A change is validated by building the dataclasses again (ranges and cross-field rules
such as v_max > v_min), all or nothing.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass, field
import re
from typing import Any

from legible_nav.core.params import (check_fields, field_spec, node_core_defaults,
                                     none_for_negative, PlannerParams, spec)
from legible_nav.core.route import ROUTE_LOOKAHEAD
from legible_nav.nodes.node_tools import declare
from legible_nav.sim.policies import ROBOT_METHODS
from rclpy.node import Node
from rclpy.parameter import Parameter


#: On ROS, a field that may be None takes a negative number for None; its range starts here.
ROS_NONE = -1.0
#: Metadata key: how a node parameter may change (``READ_ONLY`` or ``RESTART``; default any).
CHANGE = 'legible_nav.change'
READ_ONLY = 'read only'          # rclpy refuses a change
RESTART = 'restart'              # the node refuses a change: it takes effect on a restart
LIMIT = 'limit'                  # one of the operator's limits: see OPERATOR_LIMITS
#: The core's sections that are the operator's limits: the robot's speeds, yaw rate and
#: acceleration, and the safety behaviour. With them the node parameters marked LIMIT
#: (careful_speed) change at run time only when allow_runtime_limit_changes says so: whoever
#: reaches the parameter services must not raise the speed limit.
OPERATOR_LIMITS = ('limits', 'safety')
#: A relative or absolute ROS namespace: name tokens (no leading digit, no '__') between '/'.
ROS_NAMESPACE = re.compile(r'/?(?!\d)(?!\w*__)\w+(/(?!\d)(?!\w*__)\w+)*', re.ASCII)


def _node_field(default: Any, low: float | None = None, high: float | None = None, *,
                doc: str, change: str | None = None) -> Any:
    """Return a PlannerNodeParams field: its default, Spec and how it may change."""
    return field(default=default, metadata={**spec(low, high, doc=doc), CHANGE: change})


def _read_only(default: Any, doc: str) -> Any:
    """Return a PlannerNodeParams field that rclpy refuses to change while the node runs."""
    return _node_field(default, doc=doc, change=READ_ONLY)


@dataclass(frozen=True)
class PlannerNodeParams:
    """The planner node's own parameters (besides ``method`` and the core's tunables)."""

    goal_tolerance: float = _node_field(
        0.2, 0.0, 100.0, doc='stop when the robot is this close to its goal (m); 0 = never '
        'stop')
    odom_timeout: float = _node_field(
        0.5, 0.0, 3600.0, doc='odometry older than this (s) stops the robot')
    human_timeout: float = _node_field(
        1.0, 0.0, 3600.0, doc='a human track older than this (s) is predicted at constant '
        'velocity as a peripheral agent')
    human_drop_timeout: float = _node_field(
        3.0, 0.0, 3600.0, doc='a track (human or peripheral) older than this (s) is held as an '
        'obstacle where it was last seen, for hold_time')
    hold_time: float = _node_field(
        10.0, 0.0, 3600.0, doc='how long (s) a track older than human_drop_timeout is held as '
        'an obstacle before it is forgotten, and how long after that the robot proceeds '
        'carefully (careful_speed); 0 = forgotten at once')
    hold_growth: float = _node_field(
        0.2, 0.0, 10.0, doc="a held obstacle's radius grows by this (m/s) from a person's "
        'radius at human_timeout: how far the person may have walked since')
    careful_speed: float = _node_field(
        0.5, 0.0, 10.0, doc='the highest speed (m/s) commanded while a track forgotten within '
        'hold_time makes the robot proceed carefully', change=LIMIT)
    allow_runtime_limit_changes: bool = _read_only(
        False, "let the robot's limits (limits.*: speeds, yaw rate, acceleration), the "
        'safety settings (safety.*) and careful_speed change while the node runs (over its '
        'parameter services); false: they are fixed at start-up and a change is refused')
    humans: tuple[str, ...] = _node_field(
        ('human',), doc='ids of the humans the robot interacts with: topics <id>/pose, '
        '<id>/twist, <id>/goal_pose', change=RESTART)
    peripheral: tuple[str, ...] = _node_field(
        (), doc='ids of agents predicted at constant velocity, never modelled as responding '
        '(held and forgotten as humans are once older than human_drop_timeout)',
        change=RESTART)
    people_namespace: str = _node_field(
        'people', doc='people appearing at run time: every <namespace>/<id>/pose '
        '(PoseStamped) in the ROS graph is tracked with its <id>/twist (TwistStamped) and '
        '<id>/goal_pose, checked once a second, and its subscriptions are dropped once its '
        "pose has no publisher and is older than human_drop_timeout; '' = none. In real "
        'time the robot is held until discovery has settled: a graph check after odometry '
        'arrived finds no one new after another, or 5 such checks were made',
        change=RESTART)
    max_modelled_humans: int = _node_field(
        4, 0, 100, doc='at most this many people are modelled (IBR), those that interact '
        "most with the robot's plan (closest approach and its time, with hysteresis); the "
        'others are predicted at constant velocity')
    max_peripheral_humans: int = _node_field(
        20, 0, 1000, doc='at most this many more people are predicted at constant velocity, '
        'those that interact most; the rest take no part in the step (warned)')
    rate_hz: float = _node_field(10.0, 0.1, 100.0, doc='planning rate (Hz)', change=RESTART)
    cmd_vel_stamped: bool = _read_only(True, 'publish cmd_vel as TwistStamped (as Nav2 '
                                       'enable_stamped_cmd_vel, and as lockstep needs); '
                                       'false: a plain Twist, as teleop tools publish')
    frame_id: str = _read_only('odom', 'world frame of poses and goals; messages in other '
                               'frames are rejected')
    robot_frame: str = _read_only('base_link', "the robot's own frame: frame_id of a stamped "
                                  'cmd_vel and of a scan taken in the robot frame')
    lockstep: bool = _read_only(False, 'plan once per new state set (odometry and every track '
                                'with the same stamp) and answer with its stamp, for the '
                                'lockstep simulator')
    walls_file: str = _read_only('', "a scenario YAML whose 'walls' and 'obstacles' the "
                                 "planner avoids ('' = none)")
    scan_frame: str = _read_only('', 'the frame of a scan taken in a scanner frame (its pose on '
                                 "the robot is scan_pose); '' = scans only in robot_frame; "
                                 'scans in any other frame are rejected')
    scan_pose: tuple[float, ...] = _node_field(
        (0.0, 0.0, 0.0), -100.0, 100.0, doc='the pose [x, y, yaw] (m, m, rad) of scan_frame on '
        'the robot (in robot_frame)')
    scan_timeout: float = _node_field(
        0.5, 0.0, 3600.0, doc='a scan that arrived longer ago than this (s) is not used')
    human_filter_radius: float = _node_field(
        0.6, 0.0, 10.0, doc='scan points and costmap cells this close (m) to a tracked '
        "person's position are the person, left to its model, not a static obstacle; 0 = none")
    occupied_threshold: int = _node_field(
        100, 1, 100, doc='costmap cells with at least this value are obstacles (100: Nav2 '
        "lethal cells and a map's occupied ones; unknown, -1, is free)", change=RESTART)
    route_lookahead: float = _node_field(
        ROUTE_LOOKAHEAD, 0.0, 100.0, doc='with a route on plan, the goal of each step is the '
        "route point this far (m) ahead of the robot's projection on it")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.human_drop_timeout < self.human_timeout:
            raise ValueError(f'parameter human_drop_timeout = {self.human_drop_timeout} must '
                             f'be >= human_timeout = {self.human_timeout}')
        ids = self.humans + self.peripheral
        for name in ids:
            if not name or name.startswith('/') or ' ' in name:
                raise ValueError(f'parameter humans / peripheral: bad id {name!r} (a relative '
                                 f'topic prefix such as "human")')
        if len(set(ids)) != len(ids):
            raise ValueError('parameters humans and peripheral: ids must be unique')
        if self.people_namespace and not ROS_NAMESPACE.fullmatch(self.people_namespace):
            raise ValueError(f'parameter people_namespace = {self.people_namespace!r} is not '
                             f'a ROS namespace (tokens of letters, digits and _, not starting '
                             f"with a digit, '/'-separated, e.g. 'people' or '/crowd/people')")
        if len(self.scan_pose) != 3:
            raise ValueError(f'parameter scan_pose = {list(self.scan_pose)} must be [x, y, yaw]')
        if self.lockstep and not self.cmd_vel_stamped:
            raise ValueError('parameter lockstep = true needs cmd_vel_stamped = true: the '
                             'simulator matches each command to its state by the stamp')


def _ros_default(f: dataclasses.Field, value: Any) -> Any:
    """Return a field's value as a ROS parameter default (typed as the field is)."""
    if value is None and field_spec(f).optional:
        return ROS_NONE
    if isinstance(value, tuple):
        if not value:         # [] has no type of its own: declared by type, as [] (declare)
            return Parameter.Type.STRING_ARRAY if 'str' in str(f.type) else \
                Parameter.Type.DOUBLE_ARRAY
        return [v if isinstance(v, str) else float(v) for v in value]
    if isinstance(value, int) and not isinstance(value, bool) and \
            str(f.type).startswith('float'):
        return float(value)       # a float field with an int default: keep it double
    return value


def _field_value(f: dataclasses.Field, value: Any) -> Any:
    """Return a ROS parameter value as the field wants it (arrays as tuples)."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return tuple(v if isinstance(v, str) else float(v) for v in value)
    return value


def _naming_parameters(err: ValueError, cls: type, prefix: str) -> ValueError:
    """
    Return the dataclass's error with the fields it names as ROS names (section dotted).

    Any field of cls, not only those given: a cross-field check (v_max > v_min) refuses a
    change of v_min naming v_max, which must read limits.v_max too.
    """
    if not prefix:
        return err
    names = sorted((re.escape(f.name) for f in dataclasses.fields(cls)), key=len, reverse=True)
    # 'parameter v_max = ...' and an element's 'parameter goal_weights[0] = ...'
    pattern = re.compile(rf"\bparameter ({'|'.join(names)})(?=[ \[])")
    return ValueError(pattern.sub(rf'parameter {prefix}\1', str(err)))


def build(cls: type, values: dict[str, Any], prefix: str = '') -> Any:
    """Build a params dataclass from ROS values; errors name the ROS parameter."""
    try:
        return cls(**none_for_negative(cls, values))
    except ValueError as err:
        raise _naming_parameters(err, cls, prefix) from None


def declare_fields(node: Node, params: Any, prefix: str = '', *,
                   read_only: bool = False) -> Any:
    """
    Declare every field of a params dataclass (its values as defaults) and build it anew.

    Nested dataclasses become dotted names (``ego.markup``), each section built (and so
    checked) right after its parameters are declared. A field's description and range are
    its Spec's; read only with ``read_only`` or when the field says so.
    """
    values: dict[str, Any] = {}
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            values[f.name] = declare_fields(node, value, f'{prefix}{f.name}.',
                                            read_only=read_only)
            continue
        field_info = field_spec(f)
        low = ROS_NONE if field_info.optional else field_info.low
        value = declare(node, f'{prefix}{f.name}', _ros_default(f, value), field_info.doc,
                        low=low, high=field_info.high, low_open=field_info.low_open,
                        high_open=field_info.high_open,
                        read_only=read_only or f.metadata.get(CHANGE) == READ_ONLY)
        values[f.name] = _field_value(f, value)
    return build(type(params), values, prefix)


def declare_planner_parameters(node: Node) -> tuple[str, PlannerParams, PlannerNodeParams]:
    """Declare ``method``, every core tunable and the node's own parameters; return them."""
    method = declare(node, 'method', 'ours', 'robot method preset', choices=ROBOT_METHODS,
                     read_only=True)
    core = declare_fields(node, node_core_defaults(method))
    return method, core, declare_fields(node, PlannerNodeParams())


def updated(current: Any, changes: dict[str, Any]) -> Any:
    """
    Return current with the ROS parameters in changes (``dt``, ``ego.markup``...) applied.

    Raises ValueError naming the parameter when a name is not a field (a section's field,
    dotted) or the dataclasses refuse a value (their own range and cross-field checks).
    """
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = collections.defaultdict(dict)
    for name, value in changes.items():
        section, _, name_in_section = name.rpartition('.')
        holder = getattr(current, section, None) if section else current
        fields = {f.name: f for f in dataclasses.fields(holder)} \
            if holder is not None and dataclasses.is_dataclass(holder) else {}
        if name_in_section not in fields or \
                (not section and dataclasses.is_dataclass(getattr(current, name_in_section))):
            raise ValueError(f'parameter {name} is not a planner tunable')
        value = _field_value(fields[name_in_section], value)
        (nested[section] if section else top)[name_in_section] = value
    try:
        for section, values in nested.items():
            holder = getattr(current, section)
            try:
                top[section] = dataclasses.replace(holder, **none_for_negative(type(holder),
                                                                               values))
            except ValueError as err:
                raise _naming_parameters(err, type(holder), f'{section}.') from None
        return dataclasses.replace(current, **none_for_negative(type(current), top))
    except TypeError as err:      # a wrong kind of value the descriptors let through
        raise ValueError(f'parameters {sorted(changes)}: {err}') from None


def split_changes(node_params: PlannerNodeParams,
                  params: list[Parameter]) -> tuple[dict[str, Any], dict[str, Any]]:
    """
    Split a run-time change into (core tunables, node parameters) by name.

    Raises ValueError for a node parameter that needs a restart, and for one of the
    operator's limits unless ``allow_runtime_limit_changes``. rclpy's own ``use_sim_time``
    is left out (rclpy applies it).
    """
    node_fields = {f.name: f for f in dataclasses.fields(node_params)}
    core: dict[str, Any] = {}
    node: dict[str, Any] = {}
    for param in params:
        if param.name == 'use_sim_time':
            continue
        f = node_fields.get(param.name)
        change = f.metadata.get(CHANGE) if f is not None else None
        if not node_params.allow_runtime_limit_changes and (
                change == LIMIT or param.name.partition('.')[0] in OPERATOR_LIMITS):
            raise ValueError(f"parameter {param.name} is one of the robot's limits and safety "
                             f'settings, fixed at start-up: restart the node with the new '
                             f'value (or start it with allow_runtime_limit_changes: true to '
                             f'let them change at run time)')
        if f is None:
            core[param.name] = param.value
        elif change not in (None, LIMIT):
            raise ValueError(f'parameter {param.name} cannot change while the node runs; '
                             f'restart the node with the new value')
        else:
            node[param.name] = param.value
    return core, node
