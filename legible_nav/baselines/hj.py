"""
HJ baseline: the robot's nominal plan, overridden by a Hamilton-Jacobi reachability filter.

The robot follows its nominal (ideal) plan: ``Planner(method_preset('ours'))`` on the
observation without any human, so it has the same goal cost as every other method (and keeps
the walls). A safety filter overrides the first control when the value function says that a
collision with a constant-velocity agent is imminent (docs/algorithm.md §7).

The value function V of the relative state ``x = [x_rel, y_rel, theta_rel, v_h, v_r]`` (the
other agent in the robot's frame), its grid, cache and lookup are ``hj_table``'s.

Filter. Of all interacting humans and peripheral agents the filter acts against the most
critical one: the lowest V. When ``V <= threshold`` it solves with OSQP

    min (omega - omega_d)^2 + 2 (a - a_d)^2 + 100 eps^2
    s.t. grad V(x) . f(x, u) >= -eps, eps >= 0, |omega| <= 1, a in the box and speed limits,

and applies that control; otherwise the nominal control passes unchanged.

Threshold: 0.5 m (the robot reacts while it can still keep 1.5 m clearance over the next
2.5 s). With a finite horizon V has not converged, so max_u grad V . f can be negative: the
filter slows the fall of V rather than stopping it, and the threshold is the margin that keeps
the clearance. On the default grid 0.5 keeps the 1 m collision radius with margin in the
hardest head-on case without reacting from afar; on the small test grid the same run comes
just inside it, so experiments use the default grid (the minimum distances per threshold and
grid: docs/deviations.md #20).

Ties: when the encounter is exactly symmetric (head-on on the robot's axis), dV/domega of the
central difference vanishes and the filter could only brake while the other keeps coming; then
(|dV/domega| < ``tie_tolerance`` = 1e-3) the one-sided derivative of V along a right turn is
used instead, so the robot passes keeping right, as a pedestrian would.

PlanResult: the nominal plan with its first control replaced by the applied one, rolled out
with the exact dynamics; the humans' predictions are constant velocity. A triggered filter
adds a ``QPStat`` of kind ``hj_filter`` and a note in ``diagnostics.message``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time

from legible_nav.baselines.hj_table import (ACCURACIES, HJGridSpec, load_value_table,
                                            ValueTable)
from legible_nav.core import dynamics
from legible_nav.core.conditioning import (check_finite, leave_out_far_agents, MAX_AGENT_RANGE,
                                           validate_observation)
from legible_nav.core.datatypes import Observation, PlanResult, QPStat, SOLVED_STATUSES
from legible_nav.core.params import check_range, method_preset, PlannerParams
from legible_nav.core.planner import Planner
from legible_nav.core.prediction import constant_velocity_states
import numpy as np
import osqp
import scipy.sparse as sp


@dataclass(frozen=True)
class HJParams:
    """The HJ baseline: value table, trigger threshold, filter QP weights, nominal plan."""

    grid: HJGridSpec = field(default_factory=HJGridSpec)
    threshold: float = 0.5           # filter when V <= threshold (m)
    accel_weight: float = 2.0        # (omega - omega_d)^2 + accel_weight (a - a_d)^2
    slack_weight: float = 100.0      # + slack_weight eps^2
    tie_tolerance: float = 1e-3      # |dV/domega| below which a symmetric tie is broken
    include_peripheral: bool = True  # filter against peripheral agents too
    dt: float = 0.1                  # control period (for the speed limits on a)
    cache_dir: str | None = None     # None: hj_table.cache_dir()
    build_if_missing: bool = True    # build the table on first use when not cached

    def __post_init__(self) -> None:
        if self.grid.accuracy == 'low':
            raise ValueError('parameter grid.accuracy = "low" is refused for the filter: it '
                             'marks some unavoidable head-on collisions safe; use one of '
                             f'{ACCURACIES[1:]}')
        check_range('threshold', self.threshold, -self.grid.collision_radius, self.grid.extent)
        check_range('accel_weight', self.accel_weight, 0.0, 1e6, low_open=True)
        check_range('slack_weight', self.slack_weight, 0.0, 1e9, low_open=True)
        check_range('tie_tolerance', self.tie_tolerance, 0.0, 1.0)
        check_range('dt', self.dt, 0.0, 1.0, low_open=True)


# ----------------------------------------------------------------------------- the filter

def relative_states(robot: np.ndarray, others: np.ndarray) -> np.ndarray:
    """
    Robot-frame relative states (M, 5) [x_rel, y_rel, theta_rel, v_h, v_r].

    An agent with negative speed moves backwards: it is written as speed |v| with its heading
    turned by pi (same velocity), so v_h >= 0 as on the grid.
    """
    robot = np.asarray(robot, float).reshape(4)
    others = np.asarray(others, float).reshape(-1, 4)
    th = robot[2]
    c, s = math.cos(th), math.sin(th)
    d = others[:, :2] - robot[:2]
    speed = others[:, 3]
    heading = np.where(speed < 0, others[:, 2] + math.pi, others[:, 2])
    out = np.empty((len(others), 5))
    out[:, 0] = c * d[:, 0] + s * d[:, 1]
    out[:, 1] = -s * d[:, 0] + c * d[:, 1]
    out[:, 2] = dynamics.wrap_angle(heading - th)
    out[:, 3] = np.abs(speed)
    out[:, 4] = robot[3]
    return out


def relative_drift_and_jacobian(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f(x, u) = f0(x) + G(x) u of the relative state (5,): returns (f0 (5,), G (5, 2))."""
    x, y, th, v_h, v_r = (float(c) for c in rel)
    f0 = np.array([v_h * math.cos(th) - v_r, v_h * math.sin(th), 0.0, 0.0, 0.0])
    g = np.array([[y, 0.0], [-x, 0.0], [-1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    return f0, g


@dataclass
class FilterResult:
    """What the filter did for one control."""

    control: np.ndarray              # [omega, a] applied
    triggered: bool                  # V <= threshold
    value: float                     # V of the most critical agent
    agent: int                       # index of that agent (humans first, then peripheral)
    constraint: float = math.nan     # grad V . f(x, u) at the applied control
    slack: float = 0.0               # eps
    status: str = 'not triggered'
    solve_ms: float = 0.0
    iterations: int = 0
    tie_broken: bool = False         # the right-turn derivative replaced dV/domega
    drift: float = math.nan          # grad V . f0(x): the constraint is drift + gain . u
    gain: np.ndarray = field(default_factory=lambda: np.full(2, math.nan))


def control_box(robot_speed: float, params: HJParams) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on [omega, a]: the control box and the speed limits over one step."""
    g = params.grid
    a_lo = max(-g.accel_max, (0.0 - robot_speed) / params.dt)
    a_hi = min(g.accel_max, (g.robot_speed_max - robot_speed) / params.dt)
    a_hi = max(a_hi, a_lo)      # a measured speed far outside the limits: brake fully
    return np.array([-g.omega_max, a_lo]), np.array([g.omega_max, a_hi])


def filter_control(table: ValueTable, rel: np.ndarray, nominal: np.ndarray,
                   params: HJParams, robot_speed: float) -> FilterResult:
    """
    Filter the nominal control against the agents' relative states rel (M, 5).

    Not triggered (no agent with V <= threshold): the nominal control, unchanged.
    """
    nominal = np.asarray(nominal, float).reshape(2)
    rel = np.asarray(rel, float).reshape(-1, 5)
    if len(rel) == 0:
        return FilterResult(nominal.copy(), False, math.inf, -1)
    values, grads = table.value_and_gradient(rel)
    i = int(np.argmin(values))
    value = float(values[i])
    if value > params.threshold:
        return FilterResult(nominal.copy(), False, value, i)
    lo, hi = control_box(robot_speed, params)
    u_d = np.clip(nominal, lo, hi)
    f0, g_mat = relative_drift_and_jacobian(rel[i])
    drift = float(grads[i] @ f0)
    gain = grads[i] @ g_mat                      # d(grad V . f)/du
    tie = False
    if abs(gain[0]) < params.tie_tolerance:
        # Symmetric encounter: turn right if that raises V (one-sided derivative).
        right = table.right_turn_derivative(rel[i])
        if right > 0:
            gain[0] = -right
            tie = True
    start = time.perf_counter()
    w_a = params.accel_weight
    p_mat = sp.csc_matrix(np.diag([2.0, 2.0 * w_a, 2.0 * params.slack_weight]))
    q = np.array([-2.0 * u_d[0], -2.0 * w_a * u_d[1], 0.0])
    a_mat = sp.csc_matrix(np.array([[gain[0], gain[1], 1.0],
                                    [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    lower = np.array([-drift, lo[0], lo[1], 0.0])
    upper = np.array([np.inf, hi[0], hi[1], np.inf])
    solver = osqp.OSQP()
    solver.setup(p_mat, q, a_mat, lower, upper, verbose=False, eps_abs=1e-9, eps_rel=1e-9,
                 max_iter=20000, polishing=False)
    res = solver.solve(raise_error=False)
    solve_ms = 1e3 * (time.perf_counter() - start)
    status = str(res.info.status)
    z = res.x
    solved = status in SOLVED_STATUSES
    if z is None or not np.all(np.isfinite(z)) or not solved:
        # The QP with slack is always feasible; this is a numerical failure. Brake: the
        # safest single action without a value gradient.
        control = np.array([0.0, lo[1]])
        return FilterResult(control, True, value, i, status=status, solve_ms=solve_ms,
                            tie_broken=tie, drift=drift, gain=gain)
    control = np.clip(z[:2], lo, hi)
    slack = max(float(z[2]), 0.0)
    return FilterResult(control, True, value, i, constraint=drift + float(gain @ control),
                        slack=slack, status=status, solve_ms=solve_ms,
                        iterations=int(res.info.iter), tie_broken=tie, drift=drift,
                        gain=gain)


class HJPolicy:
    """RobotPolicy: nominal ideal plan, overridden by the HJ reachability filter."""

    def __init__(self, params: HJParams | None = None, table: ValueTable | None = None,
                 nominal: PlannerParams | None = None) -> None:
        self.params = params if params is not None else HJParams()
        if table is not None and table.spec != self.params.grid:
            raise ValueError(f'value table built for {table.spec}, params ask for '
                             f'{self.params.grid}')
        self._table = table
        self.nominal = Planner(nominal if nominal is not None else method_preset('ours'),
                               name='robot')
        self.last_filter: FilterResult | None = None

    @property
    def table(self) -> ValueTable:
        """Return the value table, loaded (or built) on first use."""
        if self._table is None:
            p = self.params
            self._table = load_value_table(p.grid, p.cache_dir, build=p.build_if_missing)
        return self._table

    def reset(self) -> None:
        """Forget the nominal planner's warm starts."""
        self.nominal.reset()
        self.last_filter = None

    def plan(self, obs: Observation) -> PlanResult:
        """Nominal plan without humans, its first control filtered against every agent."""
        start = time.perf_counter()
        check_finite(obs)
        near = leave_out_far_agents(obs, MAX_AGENT_RANGE).observation   # far: no threat
        validate_observation(near)
        table = self.table
        alone = Observation(robot_state=obs.robot_state, robot_goal=obs.robot_goal,
                            human_states=np.zeros((0, 4)), walls=obs.walls)
        nominal = self.nominal.plan(alone)
        agents = near.human_states
        if self.params.include_peripheral and len(near.peripheral_states):
            agents = np.vstack([agents, near.peripheral_states])
        rel = relative_states(obs.robot_state, agents)
        result = filter_control(table, rel, nominal.control, self.params,
                                robot_speed=float(obs.robot_state[3]))
        self.last_filter = result
        diag = nominal.diagnostics
        controls = nominal.robot_controls.copy()
        if result.triggered:
            controls[0] = result.control
            states = dynamics.rollout(obs.robot_state, controls, nominal.dt)
            diag.qp_stats.append(QPStat('robot', 'hj_filter', result.status, result.iterations,
                                        result.solve_ms))
            diag.osqp_ms += result.solve_ms
            note = (f'hj filter: V={result.value:.3f} m <= {self.params.threshold:g} '
                    f'(agent {result.agent}), slack {result.slack:.2g}'
                    + (', symmetric tie broken to the right' if result.tie_broken else ''))
            diag.message = f'{diag.message}; {note}' if diag.message else note
        else:
            states = nominal.robot_states
        horizon = len(controls)
        out = PlanResult(control=result.control.copy(), robot_states=states,
                         robot_controls=controls,
                         human_states=constant_velocity_states(obs.human_states, horizon,
                                                               nominal.dt),
                         diagnostics=diag, dt=nominal.dt)
        diag.planning_ms = 1e3 * (time.perf_counter() - start)
        return out
