"""
Every tunable of the planner as validated dataclasses, with the presets of the paper.

``PlannerParams`` is one agent's planner: its own cost (``ego``), the cost it assumes for the
agents it interacts with (``other``), the IBR schedule and the OSQP settings. The robot's
method presets (``ours``, ``oc``, ``vibr``) and the simulated humans' presets (``ibr``,
``oc``, ``less_cooperative``, ``unaware``) are both ``PlannerParams``: a simulated human is the
same planner seen from the human's side.

Each field's range, open ends and meaning are its ``Spec`` (``spec(...)`` in the field's
metadata): the one parameter schema. ``check_fields`` validates from it, and the planner node
derives its ROS parameter descriptors and run-time checks from it (``nodes/ros_params.py``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace
import math
from typing import Any

from legible_nav.core.deadline import ROBOT_MAX_PLANNING_MS


# 'ours_safe': ours with the safety behaviour on, the planner node's default (robot_facing)
METHODS = ('ours', 'oc', 'vibr', 'ours_safe')
HUMAN_PLANNER_MODELS = ('ibr', 'oc', 'less_cooperative', 'unaware')

#: Key of a field's ``Spec`` in its dataclass ``metadata``.
SPEC = 'legible_nav.spec'


def range_text(low: float, high: float, *, low_open: bool = False, high_open: bool = False,
               number_format: str = '') -> str:
    """Write a range as '[low, high]', '(low, high]'... (format '' prints the values as str)."""
    lo = '(' if low_open else '['
    hi = ')' if high_open else ']'
    return f'{lo}{low:{number_format}}, {high:{number_format}}{hi}'


def check_range(name: str, value: float, low: float, high: float, *,
                low_open: bool = False, high_open: bool = False,
                number_format: str = '') -> None:
    """
    Raise ValueError naming the parameter and its allowed range when value is outside.

    ``number_format`` formats the bounds in the message ('' as str; the ROS nodes pass 'g',
    as their parameter descriptors print them).
    """
    ok = math.isfinite(value) if not math.isinf(high) else not math.isnan(value)
    ok = ok and (value > low if low_open else value >= low)
    ok = ok and (value < high if high_open else value <= high)
    if not ok:
        allowed = range_text(low, high, low_open=low_open, high_open=high_open,
                             number_format=number_format)
        raise ValueError(f'parameter {name} = {value!r} is outside the allowed range {allowed}')


@dataclass(frozen=True)
class Spec:
    """
    What one tunable means and which values it takes: the one home of both.

    Each dataclass below keeps its fields' specs in their ``metadata`` (``spec(...)``); its
    ``__post_init__`` checks every range (``check_fields``), and the planner node derives its
    ROS parameter descriptors from the same specs. ``low``/``high`` None: no numeric range (a
    flag). A tuple-valued field checks each element against the range. ``optional``: None is
    allowed too and switches the term off; where only a number can be given (ROS parameters,
    dotted overrides), a negative number stands for None. ``low_field``/``high_field``: a bound
    that is another field's value (v_max > v_min), checked in its place instead of the static
    bound, which stays the widest range the field can take (what ROS advertises).
    """

    doc: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    optional: bool = False
    low_field: str | None = None
    high_field: str | None = None

    @property
    def has_range(self) -> bool:
        """Tell whether the spec restricts the value to a numeric range."""
        return self.low is not None and self.high is not None

    def range_text(self, number_format: str = '') -> str:
        """Write the allowed range, e.g. '(0.0, 10.0]'."""
        return range_text(self.low, self.high, low_open=self.low_open,
                          high_open=self.high_open, number_format=number_format)

    def check(self, name: str, value: Any) -> None:
        """Raise ValueError naming the parameter when value (each element of a tuple) is out."""
        if not self.has_range or (value is None and self.optional):
            return
        if isinstance(value, tuple):
            for i, element in enumerate(value):
                self.check(f'{name}[{i}]', element)
            return
        check_range(name, value, self.low, self.high, low_open=self.low_open,
                    high_open=self.high_open)


def spec(low: float | None = None, high: float | None = None, *, doc: str,
         low_open: bool = False, high_open: bool = False, optional: bool = False,
         low_field: str | None = None, high_field: str | None = None) -> dict[str, Spec]:
    """Return a field's ``metadata`` holding its Spec (range, open ends, meaning)."""
    return {SPEC: Spec(doc, low, high, low_open, high_open, optional, low_field, high_field)}


def field_spec(f: dataclasses.Field) -> Spec:
    """Return the Spec of a dataclass field; TypeError when the field has none."""
    try:
        return f.metadata[SPEC]
    except KeyError:
        raise TypeError(f'field {f.name} has no spec (legible_nav.core.params.spec)') from None


def check_fields(instance: Any) -> None:
    """Check every field of a dataclass instance that has a Spec with a range, in order."""
    for f in dataclasses.fields(instance):
        if SPEC in f.metadata:
            s = f.metadata[SPEC]
            if s.low_field or s.high_field:
                s = replace(s, low=getattr(instance, s.low_field) if s.low_field else s.low,
                            high=getattr(instance, s.high_field) if s.high_field else s.high)
            s.check(f.name, getattr(instance, f.name))


def none_for_negative(cls: type, values: dict[str, Any]) -> dict[str, Any]:
    """Return values with None for a negative number given to an optional field of cls."""
    optional = {f.name for f in dataclasses.fields(cls)
                if SPEC in f.metadata and f.metadata[SPEC].optional}
    return {k: (None if k in optional and v is not None and v < 0 else v)
            for k, v in values.items()}


@dataclass(frozen=True)
class Limits:
    """Control and speed limits, common to every agent and method (docs/algorithm.md §1)."""

    omega_max: float = field(default=1.0, metadata=spec(
        0.0, 10.0, low_open=True, doc='yaw-rate limit (rad/s)'))
    accel_max: float = field(default=1.5, metadata=spec(
        0.0, 20.0, low_open=True, doc='acceleration limit (m/s^2)'))
    v_min: float = field(default=0.0, metadata=spec(-5.0, 5.0, doc='lowest speed (m/s)'))
    v_max: float = field(default=1.5, metadata=spec(
        -5.0, 10.0, low_open=True, low_field='v_min', doc='highest speed (m/s), > v_min'))

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class AgentCost:
    """One agent's trajectory optimisation problem (paper Problems 2 and 3)."""

    control_weights: tuple[float, float] = field(default=(1.0, 1.0), metadata=spec(
        0.0, 1e6, doc='R = diag(w_omega, w_a) of the running control cost'))
    markup: float = field(default=1.05, metadata=spec(
        0.5, 2.0, doc='markup mu: running control cost weighted mu^(t+1)'))
    goal_weights: tuple[float, float] = field(default=(10.0, 10.0), metadata=spec(
        0.0, 1e6, doc='Q_N on the final position [wx, wy]'))
    trust_weight: float = field(default=5.0, metadata=spec(
        0.0, 1e6, doc='beta, proximal cost around the previous iterate'))
    slack_weight: float = field(default=150.0, metadata=spec(
        0.0, 1e7, doc='gamma_0 on collision slack squared'))
    slack_discount: float = field(default=0.98, metadata=spec(
        0.0, 1.0, low_open=True, doc='gamma: slack at step t weighted gamma^t'))
    slack_penalty: float = field(default=0.0, metadata=spec(
        0.0, 1e7, doc='exact penalty per metre of collision slack, on top of gamma_0 '
        '(0 = the paper: the squared slack only)'))
    tangent_overlaps: bool = field(default=False, metadata=spec(
        doc="a step linearised inside another agent's disc gets the tangent row beside "
        'the disc (the side the plan leans to; right when it does not lean)'))
    budget: float | None = field(default=0.2, metadata=spec(
        0.0, 100.0, optional=True, doc='inconvenience budget rho; negative = off'))
    collision_radius: float = field(default=1.0, metadata=spec(
        0.0, 10.0, doc='collision radius r = sum of both radii (m)'))
    inconvenience_weights: tuple[float, float, float] = field(
        default=(1.0, 1.0, 0.1), metadata=spec(0.0, 1e6, doc='convenience weights [w1, w2, w3]'))
    ideal_iterations: int = field(default=3, metadata=spec(
        1, 50, doc='SCP iterations of the ideal problem'))
    follower_iterations: int = field(default=1, metadata=spec(
        1, 50, doc='SCP iterations per follower solve (per IBR round)'))

    def __post_init__(self) -> None:
        object.__setattr__(self, 'control_weights', tuple(float(w) for w in self.control_weights))
        object.__setattr__(self, 'goal_weights', tuple(float(w) for w in self.goal_weights))
        object.__setattr__(self, 'inconvenience_weights',
                           tuple(float(w) for w in self.inconvenience_weights))
        if len(self.control_weights) != 2 or len(self.goal_weights) != 2:
            raise ValueError('control_weights and goal_weights take two values each')
        if len(self.inconvenience_weights) != 3:
            raise ValueError('inconvenience_weights takes three values [w1, w2, w3]')
        check_fields(self)


@dataclass(frozen=True)
class SolverSettings:
    """OSQP settings and how many SQP corrections the budget may take."""

    # 5e-6: every recorded closed-loop QP answer within 2 mm (p99 0.3 mm) of the exact QP
    # answer (docs/performance.md); looser costs accuracy, tighter costs iterations
    eps_abs: float = field(default=5e-6, metadata=spec(
        0.0, 1.0, low_open=True, doc='OSQP absolute tolerance'))
    eps_rel: float = field(default=5e-6, metadata=spec(0.0, 1.0, doc='OSQP relative tolerance'))
    max_iter: int = field(default=4000, metadata=spec(10, 10**6, doc='OSQP iteration limit'))
    check_termination: int = field(default=5, metadata=spec(
        1, 1000, doc='OSQP termination check interval'))
    polishing: bool = field(default=False, metadata=spec(doc='OSQP solution polishing'))
    budget_iterations: int = field(default=6, metadata=spec(
        1, 100, doc='most SQP corrections of the budget per solve'))
    # among static obstacles, the ideal problems' SCP iterations and the IBR rounds before
    # the last only place the next linearisation (deviation #53, docs/performance.md)
    early_tolerance: float = field(default=1e-3, metadata=spec(
        0.0, 1.0, low_open=True,
        doc="OSQP tolerance, among static obstacles, of the ideal problems' SCP iterations "
            'and the IBR rounds before the last'))

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class SafetyParams:
    """
    The safety behaviour beyond the paper (``safety.py``, docs/reliability.md).

    Off in the paper's presets, on for a robot (the node's defaults, config/planner.yaml).
    After IBR, the robot's plan is checked against a constant-velocity prediction of every
    interacting human (a human who does not cooperate); when it comes closer than
    ``trigger_radius`` within ``check_time``, the robot's follower problem is solved again
    against both the modelled plans and those predictions with collision radius ``radius``,
    without the inconvenience budget, with an exact penalty on the collision slack. Then
    the command guard keeps ``stop_radius`` from everyone where they are now.
    """

    enabled: bool = field(default=False, metadata=spec(
        doc='the safety behaviour: re-plan against constant-velocity predictions, guard the '
        'command'))
    trigger_radius: float = field(default=0.95, metadata=spec(
        0.0, 10.0, low_open=True, doc="the robot's plan is solved again when it comes this "
        'close (m, centre to centre) to a constant-velocity prediction of a person within '
        'check_time'))
    radius: float = field(default=1.05, metadata=spec(
        0.0, 10.0, low_open=True, doc='collision radius of the re-solve: clearance wanted '
        'from the predictions (m)'))
    check_time: float = field(default=1.0, metadata=spec(
        0.0, 60.0, low_open=True, doc='how far ahead the predictions are trusted (s)'))
    slack_weight: float = field(default=1000.0, metadata=spec(
        0.0, 1e7, low_open=True, doc="gamma_0 of the re-solve (vIBR's value)"))
    iterations: int = field(default=2, metadata=spec(1, 20, doc='SCP iterations of the re-solve'))
    slack_penalty: float = field(default=1e4, metadata=spec(
        0.0, 1e7, doc='exact penalty per metre of collision slack in the re-solve, so that '
        'passing through a person never costs less than going round'))
    obstacle_stop_distance: float = field(default=0.45, metadata=spec(
        0.0, 10.0, doc='the command guard: the robot brakes rather than bring its centre '
        'closer than this to a static obstacle surface (m; below the clearance of the plan, '
        'collision_radius / 2, so that a plan along a wall does not trip it)'))
    stop_radius: float = field(default=0.8, metadata=spec(
        0.0, 10.0, high_field='radius', doc='the command guard: the robot brakes rather '
        'than come closer than this to a person where the person is (m, centre to centre), '
        'and never closes in on one already closer; <= radius'))
    look_ahead: float = field(default=3.5, metadata=spec(
        0.0, 60.0, low_open=True, doc='the command guard: how far ahead people are taken '
        'walking on at their present velocity (s); at least the horizon and braking to rest '
        'after it are checked'))
    command_hold: float = field(default=0.3, metadata=spec(
        0.0, 5.0, doc='the command guard: how long a command is taken to last before the '
        'next one (s; at least a step): a late planning step leaves the base on the last'))
    may_stop_within: float = field(default=0.0, metadata=spec(
        0.0, 20.0, doc='people walking away from the robot closer than this (m) may stop or '
        'turn round where they are: the re-solve and the command guard keep clear of them '
        'standing there too (0: off)'))
    may_turn_within: float = field(default=0.0, metadata=spec(
        0.0, 20.0, doc='people walking away from the robot closer than this (m) may turn '
        'back: the command guard also takes them walking back at their speed (0: off)'))

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f'parameter enabled = {self.enabled!r} must be true or false')
        check_fields(self)


@dataclass(frozen=True)
class PlannerParams:
    """One agent's IBR planner."""

    dt: float = field(default=0.1, metadata=spec(
        0.0, 1.0, low_open=True, doc='planner time step (s)'))
    horizon: int = field(default=25, metadata=spec(2, 400, doc='planning horizon N (steps)'))
    ibr_rounds: int = field(default=3, metadata=spec(1, 50, doc='IBR rounds K'))
    ibr_tolerance: float = field(default=0.0, metadata=spec(
        0.0, 10.0, doc='stop IBR early when no plan moves more (m); 0 = never'))
    respond: bool = field(default=True, metadata=spec(
        doc='modelled humans respond to the robot (false = OC: they keep their ideal plans)'))
    warm_ideals: bool = field(default=False, metadata=spec(
        doc="start the modelled agents' ideal problems at their last ideal plans and end "
        'the ideal SCP once an iteration moves no plan more than 1 cm (false: from straight '
        'lines, every iteration, as the paper)'))
    ego: AgentCost = field(default_factory=AgentCost, metadata=spec(
        doc="the agent's own problem"))
    other: AgentCost = field(default_factory=AgentCost, metadata=spec(
        doc='the problem it assumes for each agent it interacts with'))
    limits: Limits = field(default_factory=Limits, metadata=spec(
        doc='control and speed limits, common to every agent'))
    solver: SolverSettings = field(default_factory=SolverSettings, metadata=spec(
        doc='OSQP settings'))
    wall_slack_weight: float = field(default=1e4, metadata=spec(
        0.0, 1e9, low_open=True, doc='weight of the wall-constraint slack (heavy, so walls '
        'hold unless infeasible)'))
    obstacle_rows: int = field(default=3, metadata=spec(
        0, 20, doc='half-plane rows per step for static obstacles (points, polygons): the '
        'nearest surface and the nearest ones it does not cover'))
    obstacle_reach: float = field(default=1.0, metadata=spec(
        0.0, 20.0, low_open=True, doc='static obstacle surfaces farther than this beyond '
        'the clearance from a step of the plan (m) make no row'))
    max_planning_ms: float = field(default=0.0, metadata=spec(
        0.0, 1e6, doc='deadline per planning step (ms): no IBR round starts that would end '
        'after it; 0 = none'))
    safety: SafetyParams = field(default_factory=SafetyParams, metadata=spec(
        doc='the safety layer beyond the paper'))

    def __post_init__(self) -> None:
        check_fields(self)


def robot_facing(params: PlannerParams) -> PlannerParams:
    """
    Return params as the planner node runs them by default.

    The safety behaviour on, IBR ended once a round moves no plan more than
    ROBOT_IBR_TOLERANCE (unless params set a tolerance of their own), and the modelled
    agents' ideal problems started at their last ideal plans (``warm_ideals``).
    """
    tolerance = params.ibr_tolerance or ROBOT_IBR_TOLERANCE
    may_stop = params.safety.may_stop_within or ROBOT_MAY_STOP_WITHIN
    may_turn = params.safety.may_turn_within or ROBOT_MAY_TURN_WITHIN
    return replace(params, safety=replace(params.safety, enabled=True,
                                          may_stop_within=may_stop,
                                          may_turn_within=may_turn),
                   ibr_tolerance=tolerance, warm_ideals=True)


# The planner node ends IBR at its fixed point: once a round moves no agent's plan more than
# this (m), the plans already answer each other to that (deviation #90, docs/performance.md).
ROBOT_IBR_TOLERANCE = 0.02
# The planner node's safety behaviour takes people walking away within this (m) as possibly
# stopping where they are (deviation #102, docs/reliability.md B8).
ROBOT_MAY_STOP_WITHIN = 2.5
# and those walking away within this (m) as possibly turning back, in the command guard
# (deviation #103, docs/reliability.md B8).
ROBOT_MAY_TURN_WITHIN = 1.5


def method_preset(name: str) -> PlannerParams:
    """
    Return the robot planner of docs/algorithm.md §5: 'ours', 'oc' or 'vibr'.

    These are the paper's, safety behaviour off; 'ours_safe' is 'ours' with it on
    (``robot_facing``), as the planner node runs it.
    """
    if name == 'ours_safe':
        return robot_facing(method_preset('ours'))
    if name == 'ours':
        ego = AgentCost()
        return PlannerParams(ego=ego, other=ego)
    if name == 'oc':
        ego = AgentCost(markup=1.0, budget=None, slack_weight=1000.0, trust_weight=0.0,
                        follower_iterations=5)
        return PlannerParams(ibr_rounds=1, respond=False, ego=ego, other=ego)
    if name == 'vibr':
        ego = AgentCost(markup=1.0, budget=None, slack_weight=1000.0, trust_weight=0.0)
        return PlannerParams(ibr_rounds=3, ego=ego, other=ego)
    raise ValueError(f'unknown method {name!r}; choose one of {METHODS}')


def node_core_defaults(method: str) -> PlannerParams:
    """
    Return the core tunables a planner node with this method declares as its defaults.

    The method's preset as a robot runs it: the safety behaviour on (``robot_facing``;
    safety.enabled: false turns it off) and a planning deadline of ROBOT_MAX_PLANNING_MS
    (max_planning_ms: 0.0 turns it off, as lockstep runs do). A method without a core
    preset (sfm, hj) declares ours'.
    """
    preset = robot_facing(method_preset(method if method in METHODS else 'ours'))
    return replace(preset, max_planning_ms=ROBOT_MAX_PLANNING_MS)


def human_preset(name: str) -> PlannerParams:
    """Return a simulated human's planner (docs/algorithm.md §6), from the human's side."""
    if name == 'ibr':
        ego = AgentCost(control_weights=(1.0, 0.3))
        return PlannerParams(ego=ego, other=replace(ego, control_weights=(1.0, 0.0)))
    if name == 'oc':
        ego = AgentCost(control_weights=(1.0, 0.3), markup=1.0, slack_weight=1000.0,
                        trust_weight=0.0, budget=None, follower_iterations=5)
        return PlannerParams(ibr_rounds=1, respond=False, ego=ego,
                             other=replace(ego, control_weights=(1.0, 0.0)))
    if name in ('less_cooperative', 'unaware'):
        ego = AgentCost(control_weights=(7.0, 0.3), markup=0.9,
                        slack_weight=50.0 if name == 'less_cooperative' else 0.0,
                        budget=0.1, collision_radius=0.75)
        return PlannerParams(ego=ego, other=replace(ego, control_weights=(1.0, 0.0)))
    raise ValueError(f'unknown human planner model {name!r}; choose one of '
                     f'{HUMAN_PLANNER_MODELS}')


def with_overrides(params: PlannerParams, overrides: dict[str, Any]) -> PlannerParams:
    """
    Return params with dotted-key overrides, e.g. {'ego.markup': 1.1, 'ibr_rounds': 2}.

    Unknown keys raise ValueError naming the key; values are validated by the dataclasses.
    """
    nested: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, value in overrides.items():
        head, _, rest = key.partition('.')
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[key] = value
    names = {f.name for f in dataclasses.fields(params)}
    for key in overrides:
        if key.partition('.')[0] not in names:
            raise ValueError(f'unknown planner parameter {key!r}')
    for head, sub in nested.items():
        child = getattr(params, head)
        if not dataclasses.is_dataclass(child):
            raise ValueError(f'planner parameter {head!r} has no sub-parameters')
        child_names = {f.name for f in dataclasses.fields(child)}
        for k in sub:
            if k not in child_names:
                dotted = f'{head}.{k}'
                raise ValueError(f'unknown planner parameter {dotted!r}')
        if head in ('ego', 'other'):
            sub = none_for_negative(type(child), sub)
        top[head] = replace(child, **sub)
    return replace(params, **top)


def to_dict(params: Any) -> dict[str, Any]:
    """Plain nested dict of a params dataclass (for config.json and logs)."""
    return dataclasses.asdict(params)
