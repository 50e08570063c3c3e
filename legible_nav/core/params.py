"""
Every tunable of the planner as validated dataclasses, with the presets of the paper.

``PlannerParams`` is one agent's planner: its own cost (``ego``), the cost it assumes for the
agents it interacts with (``other``), the IBR schedule and the OSQP settings. The robot's
method presets (``ours``, ``oc``, ``vibr``) and the simulated humans' presets (``ibr``,
``oc``, ``less_cooperative``, ``unaware``) are both ``PlannerParams``: a simulated human is the
same planner seen from the human's side.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace
import math
from typing import Any


METHODS = ('ours', 'oc', 'vibr')
HUMAN_PLANNER_MODELS = ('ibr', 'oc', 'less_cooperative', 'unaware')


def _check(name: str, value: float, low: float, high: float, *,
           low_open: bool = False, high_open: bool = False) -> None:
    """Raise ValueError naming the parameter and its allowed range when value is outside."""
    ok = math.isfinite(value) if not math.isinf(high) else not math.isnan(value)
    ok = ok and (value > low if low_open else value >= low)
    ok = ok and (value < high if high_open else value <= high)
    if not ok:
        lo = '(' if low_open else '['
        hi = ')' if high_open else ']'
        raise ValueError(f'parameter {name} = {value!r} is outside the allowed range '
                         f'{lo}{low}, {high}{hi}')


@dataclass(frozen=True)
class Limits:
    """Control and speed limits, common to every agent and method (algorithm.md §1)."""

    omega_max: float = 1.0
    accel_max: float = 1.5
    v_min: float = 0.0
    v_max: float = 1.5

    def __post_init__(self) -> None:
        _check('omega_max', self.omega_max, 0.0, 10.0, low_open=True)
        _check('accel_max', self.accel_max, 0.0, 20.0, low_open=True)
        _check('v_min', self.v_min, -5.0, 5.0)
        _check('v_max', self.v_max, self.v_min, 10.0, low_open=True)


@dataclass(frozen=True)
class AgentCost:
    """One agent's trajectory optimisation problem (paper Problems 2 and 3)."""

    control_weights: tuple[float, float] = (1.0, 1.0)   # R = diag(w_omega, w_a)
    markup: float = 1.05                 # mu: running control cost weighted mu^(t+1)
    goal_weights: tuple[float, float] = (10.0, 10.0)    # Q_N on the final position
    trust_weight: float = 5.0            # beta: proximal cost around the previous iterate
    slack_weight: float = 150.0          # gamma_0 on collision slack squared
    slack_discount: float = 0.98         # gamma: slack at step t weighted gamma^t
    budget: float | None = 0.2           # rho; None switches the inconvenience budget off
    collision_radius: float = 1.0        # r: sum of both agents' radii
    inconvenience_weights: tuple[float, float, float] = (1.0, 1.0, 0.1)
    ideal_iterations: int = 3            # SCP iterations of the ideal problem
    follower_iterations: int = 1         # SCP iterations per follower solve (per IBR round)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'control_weights', tuple(float(w) for w in self.control_weights))
        object.__setattr__(self, 'goal_weights', tuple(float(w) for w in self.goal_weights))
        object.__setattr__(self, 'inconvenience_weights',
                           tuple(float(w) for w in self.inconvenience_weights))
        if len(self.control_weights) != 2 or len(self.goal_weights) != 2:
            raise ValueError('control_weights and goal_weights take two values each')
        if len(self.inconvenience_weights) != 3:
            raise ValueError('inconvenience_weights takes three values [w1, w2, w3]')
        for i, w in enumerate(self.control_weights):
            _check(f'control_weights[{i}]', w, 0.0, 1e6)
        for i, w in enumerate(self.goal_weights):
            _check(f'goal_weights[{i}]', w, 0.0, 1e6)
        for i, w in enumerate(self.inconvenience_weights):
            _check(f'inconvenience_weights[{i}]', w, 0.0, 1e6)
        _check('markup', self.markup, 0.5, 2.0)
        _check('trust_weight', self.trust_weight, 0.0, 1e6)
        _check('slack_weight', self.slack_weight, 0.0, 1e7)
        _check('slack_discount', self.slack_discount, 0.0, 1.0, low_open=True)
        if self.budget is not None:
            _check('budget', self.budget, 0.0, 100.0)
        _check('collision_radius', self.collision_radius, 0.0, 10.0)
        _check('ideal_iterations', self.ideal_iterations, 1, 50)
        _check('follower_iterations', self.follower_iterations, 1, 50)


@dataclass(frozen=True)
class SolverSettings:
    """OSQP settings and how many SQP corrections the budget may take."""

    # 5e-6: every recorded closed-loop QP answer within 2 mm (p99 0.3 mm) of the exact QP
    # answer (docs/performance.md); looser costs accuracy, tighter costs iterations
    eps_abs: float = 5e-6
    eps_rel: float = 5e-6
    max_iter: int = 4000
    check_termination: int = 5
    polishing: bool = False
    budget_iterations: int = 6           # most SQP corrections of the budget per solve

    def __post_init__(self) -> None:
        _check('eps_abs', self.eps_abs, 0.0, 1.0, low_open=True)
        _check('eps_rel', self.eps_rel, 0.0, 1.0)
        _check('max_iter', self.max_iter, 10, 10**6)
        _check('check_termination', self.check_termination, 1, 1000)
        _check('budget_iterations', self.budget_iterations, 1, 100)


@dataclass(frozen=True)
class SafetyParams:
    """
    The safety layer beyond the paper (``safety.py``, docs/reliability.md); off by default.

    After IBR, the robot's plan is checked against a constant-velocity prediction of every
    interacting human (a human who does not cooperate); when it comes closer than
    ``trigger_radius`` within ``check_time``, the robot's follower problem is solved again
    against both the modelled plans and those predictions with collision radius ``radius``,
    without the inconvenience budget.
    """

    enabled: bool = False
    trigger_radius: float = 0.95         # m: a plan this close to a prediction is re-solved
    radius: float = 1.05                 # m: collision radius of the re-solve
    check_time: float = 1.0              # s: how far ahead the predictions are trusted
    slack_weight: float = 1000.0         # gamma_0 of the re-solve (vIBR's value)
    iterations: int = 2                  # SCP iterations of the re-solve
    brake_radius: float = 0.5            # m: still closer than this: brake if that helps

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f'parameter enabled = {self.enabled!r} must be true or false')
        _check('trigger_radius', self.trigger_radius, 0.0, 10.0, low_open=True)
        _check('radius', self.radius, 0.0, 10.0, low_open=True)
        _check('check_time', self.check_time, 0.0, 60.0, low_open=True)
        _check('slack_weight', self.slack_weight, 0.0, 1e7, low_open=True)
        _check('iterations', self.iterations, 1, 20)
        _check('brake_radius', self.brake_radius, 0.0, self.trigger_radius)


@dataclass(frozen=True)
class PlannerParams:
    """One agent's IBR planner."""

    dt: float = 0.1
    horizon: int = 25
    ibr_rounds: int = 3                  # K
    ibr_tolerance: float = 0.0           # stop early when no plan moves more (m); 0 = never
    respond: bool = True                 # False (OC): the others keep their ideal plans
    ego: AgentCost = field(default_factory=AgentCost)
    other: AgentCost = field(default_factory=AgentCost)
    limits: Limits = field(default_factory=Limits)
    solver: SolverSettings = field(default_factory=SolverSettings)
    wall_slack_weight: float = 1e4       # heavy, so walls hold unless infeasible
    max_planning_ms: float = 0.0         # deadline for one step; 0 = none
    safety: SafetyParams = field(default_factory=SafetyParams)

    def __post_init__(self) -> None:
        _check('dt', self.dt, 0.0, 1.0, low_open=True)
        _check('horizon', self.horizon, 2, 400)
        _check('ibr_rounds', self.ibr_rounds, 1, 50)
        _check('ibr_tolerance', self.ibr_tolerance, 0.0, 10.0)
        _check('wall_slack_weight', self.wall_slack_weight, 0.0, 1e9, low_open=True)
        _check('max_planning_ms', self.max_planning_ms, 0.0, 1e6)


def method_preset(name: str) -> PlannerParams:
    """Return the robot planner of algorithm.md §5: 'ours', 'oc' or 'vibr'."""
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


def human_preset(name: str) -> PlannerParams:
    """Return a simulated human's planner (algorithm.md §6), from the human's side."""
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
            sub = {k: (None if k == 'budget' and v is not None and v < 0 else v)
                   for k, v in sub.items()}
        top[head] = replace(child, **sub)
    return replace(params, **top)


def to_dict(params: Any) -> dict[str, Any]:
    """Plain nested dict of a params dataclass (for config.json and logs)."""
    return dataclasses.asdict(params)
