"""
SFM baseline: Helbing & Molnar (1995) social forces, turned into DEU controls.

Force on the robot (agent a), per unit mass (m/s^2):

    F = (v_des e_goal - v_a) / tau                                   goal attraction
        + sum_b w(e_goal, -f_ab) f_ab                                every other agent
        + sum_walls (U0 / R) exp(-(d - radius) / R) n                walls (optional)

with v_a = v [cos(theta), sin(theta)] the robot's velocity and e_goal the unit vector to its
goal. The repulsion from agent b is f_ab = -grad_r V(b(r)), V(b) = A exp(-b / B), r = p_a - p_b,
where b is the semi-minor axis of the ellipse through p_a with foci p_b and p_b + s e_b: the
other agent's position and the point it reaches after one step along its *heading* e_b,
s = v_b dt_step (Helbing & Molnar eq. 4):

    2 b = sqrt((|r| + |r - s e_b|)^2 - s^2).

The ellipse stretches ahead of a walking agent, so people in front of it are pushed earlier.
Field of view (eq. 7): w = 1 when the other agent is within the half-angle psi of the desired
direction, e_goal . (-f_ab) >= |f_ab| cos(psi), else c. In Helbing & Molnar the angle is the
half-angle (their 2 phi = 200 deg, i.e. phi = 100 deg, with c = 0.5) and the direction is the
desired direction of motion e; we read the reference's psi = pi/6 the same way: a 60 deg cone
around the direction to the goal, c = 0.3 outside it. Interacting humans and peripheral agents
repel alike. Walls use Helbing & Molnar's exponential wall potential (U0 = 10 m^2/s^2,
R = 0.2 m) on the distance to the wall line less the robot's radius (0.5 m).
**Addition:** the same exponential repulsion from the nearest surfaces of the observation's
static obstacles (points, discs, polygons: ``baselines.surfaces``), those within
``surface_reach``: n the unit normal out of the surface, d the distance to it.

**Addition:** groups (Moussaid et al. 2010, the attraction term of their group force). An
agent walking in a group of N (itself and ``group``, indices of its mates among the
observation's humans) is pulled toward the group's centre of mass c with
``group_strength`` * (c - p) / |c - p| once it is farther than (N - 1) / 2 m from it
(their threshold); their gaze term and the extra in-group repulsion are left out (the
agents' own repulsion keeps mates apart).

**Addition:** a passing side, for simulated crowds (``passing_turn``, 0 = off, the robot
baseline's default; ``sim.humans`` gives SFM people 0.3 rad). The repulsion of every agent
within the field of view is turned that far counter-clockwise: an agent ahead pushes as if
it stood a little to the left, so the ego agent steps to its right, and two people meeting
head-on both keep right (the side ORCA's blocked people turn to, deviation #54). Without it
the sideways parts of a symmetric crowd's repulsions cancel: 20 people crossing a circle
stop in a ring about 3 m round its centre, facing each other, and none arrives; with it
they wheel round the centre to the right and get through (deviation #104).

Constants: tau = 2 s, A = 2 m^2/s^2, B = 2 m, psi = pi/6, c = 0.3 (the reference's), step time
dt_step = 2 s (Helbing & Molnar's Delta t), desired speed v_des = v_max = 1.5 m/s.
**Deviation:** the reference drives at 2 m/s without limits; here the common limits hold.

To DEU controls: a = F . heading, omega = F . normal / max(v, speed_epsilon). A unicycle turns
its velocity with lateral acceleration v omega, so omega = F_lat / v realises the lateral force;
speed_epsilon = 0.1 m/s keeps that finite at rest, where any lateral force above
0.1 m/s^2 then turns the robot in place at full rate (the wanted behaviour: face the force).
Each component is then clipped to its limit (|omega| <= 1 rad/s, |a| <= 1.5 m/s^2, and the
speed after one step within [0, 1.5] m/s) -- clipped, not scaled.

**Addition:** an arrival cap. The speed after one step is kept below sqrt(2 b d), d the
distance to the goal, b = ``arrival_deceleration`` = 1 m/s^2 (below the 1.5 m/s^2 limit, so
the cap can always be met): the robot brakes onto its goal instead of overshooting it (with
tau = 2 s the goal force alone brakes far too late, and a unicycle that overshoots cannot turn
back while the force points straight behind it). The cap binds only within
v_max^2 / (2 b) = 1.125 m of the goal; the 5 s head-on episodes never get that close.

The plan is a rollout of N = 25 steps (dt = 0.1 s) holding the control (its acceleration cut
where the speed would leave [0, v_max]); the humans' predictions are constant velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Protocol

from legible_nav.baselines.surfaces import obstacle_surfaces
from legible_nav.core import dynamics
from legible_nav.core.conditioning import (check_finite, leave_out_far_agents, MAX_AGENT_RANGE,
                                           validate_observation)
from legible_nav.core.datatypes import Observation, PlanDiagnostics, PlanResult, Wall
from legible_nav.core.params import check_range, Limits
from legible_nav.core.prediction import constant_velocity_states
import numpy as np


@dataclass(frozen=True)
class SFMParams:
    """Social force model constants and the controller around it."""

    relaxation_time: float = 2.0     # tau (s)
    desired_speed: float = 1.5       # v_des (m/s); the common v_max
    strength: float = 2.0            # A (m^2/s^2)
    interaction_range: float = 2.0   # B (m)
    step_time: float = 2.0           # Delta t: the other's step s = v_b Delta t (s)
    fov_half_angle: float = math.pi / 6   # psi (rad), half-angle of the field of view
    outside_weight: float = 0.3      # c: weight of agents outside the field of view
    wall_strength: float = 10.0      # U0 (m^2/s^2); 0 ignores walls
    wall_range: float = 0.2          # R (m)
    radius: float = 0.5              # the robot's radius, kept off walls (m)
    surface_reach: float = 2.0       # obstacle surfaces repel within this distance (m)
    group_strength: float = 1.0      # Moussaid's beta_1: pull to the group's centre (m/s^2)
    arrival_deceleration: float = 1.0   # b: speed capped by sqrt(2 b d) near the goal; 0 off
    speed_epsilon: float = 0.1       # omega = F_lat / max(v, speed_epsilon) (m/s)
    passing_turn: float = 0.0        # others in view repel turned this far left (rad); 0 off
    limits: Limits = field(default_factory=Limits)
    dt: float = 0.1                  # control period (s)
    horizon: int = 25                # steps of the returned rollout

    def __post_init__(self) -> None:
        check_range('relaxation_time', self.relaxation_time, 0.0, 100.0, low_open=True)
        check_range('desired_speed', self.desired_speed, 0.0, 10.0, low_open=True)
        check_range('strength', self.strength, 0.0, 1e4)
        check_range('interaction_range', self.interaction_range, 0.0, 100.0, low_open=True)
        check_range('step_time', self.step_time, 0.0, 100.0)
        check_range('fov_half_angle', self.fov_half_angle, 0.0, math.pi)
        check_range('outside_weight', self.outside_weight, 0.0, 1.0)
        check_range('wall_strength', self.wall_strength, 0.0, 1e4)
        check_range('wall_range', self.wall_range, 0.0, 100.0, low_open=True)
        check_range('radius', self.radius, 0.0, 10.0)
        check_range('surface_reach', self.surface_reach, 0.0, 100.0)
        check_range('group_strength', self.group_strength, 0.0, 100.0)
        check_range('arrival_deceleration', self.arrival_deceleration, 0.0,
                    self.limits.accel_max)
        check_range('speed_epsilon', self.speed_epsilon, 0.0, 10.0, low_open=True)
        check_range('passing_turn', self.passing_turn, 0.0, math.pi / 2)
        check_range('dt', self.dt, 0.0, 1.0, low_open=True)
        check_range('horizon', self.horizon, 1, 400)


def goal_force(state: np.ndarray, goal: np.ndarray, params: SFMParams) -> np.ndarray:
    """(v_des e - v) / tau, e the unit vector to the goal."""
    to_goal = np.asarray(goal[:2], float) - state[:2]
    dist = float(np.hypot(*to_goal))
    velocity = state[3] * np.array([math.cos(state[2]), math.sin(state[2])])
    if dist < 1e-9:
        return -velocity / params.relaxation_time
    return (params.desired_speed * to_goal / dist - velocity) / params.relaxation_time


def ellipse_semi_minor(r: np.ndarray, step: float, heading: np.ndarray) -> float:
    """Return Helbing & Molnar's b (eq. 4): 2b = sqrt((|r| + |r - s e|)^2 - s^2)."""
    d1 = float(np.hypot(*r))
    d2 = float(np.hypot(*(r - step * heading)))
    return 0.5 * math.sqrt(max((d1 + d2) ** 2 - step * step, 0.0))


def _potential_slope(b: float, params: SFMParams) -> float:
    """-dV/db of V(b) = A exp(-b / B)."""
    return params.strength / params.interaction_range * math.exp(-b / params.interaction_range)


def repulsion(robot_xy: np.ndarray, other: np.ndarray, params: SFMParams) -> np.ndarray:
    """f_ab = -grad_r A exp(-b / B) from an agent [x, y, theta, v] (before the FOV weight)."""
    r = np.asarray(robot_xy, float) - other[:2]
    speed, heading_angle = float(other[3]), float(other[2])
    if speed < 0:       # walking backwards: the same velocity as |v| the other way round
        speed, heading_angle = -speed, heading_angle + math.pi
    e = np.array([math.cos(heading_angle), math.sin(heading_angle)])
    step = speed * params.step_time
    r2 = r - step * e
    d1 = float(np.hypot(*r))
    d2 = float(np.hypot(*r2))
    if d1 < 1e-9 or d2 < 1e-9:
        # At a focus the gradient of b is undefined: push straight away from the agent
        # (or from its heading if both stand on the same point).
        away = r if d1 >= 1e-9 else -e
        away = away / max(float(np.hypot(*away)), 1e-12)
        b = ellipse_semi_minor(r, step, e)
        return _potential_slope(b, params) * away
    total = d1 + d2
    b = 0.5 * math.sqrt(max(total * total - step * step, 0.0))
    unit_sum = r / d1 + r2 / d2
    # grad b = (d1 + d2) / (4 b) (r/d1 + r2/d2); b -> 0 only on the segment between the foci,
    # where unit_sum -> 0 too; a floor on b keeps the force finite (controls are clipped).
    grad_b = total / (4.0 * max(b, 1e-6)) * unit_sum
    return _potential_slope(b, params) * grad_b


def fov_weight(desired: np.ndarray, force: np.ndarray, params: SFMParams) -> float:
    """1 if the force's source (-force) is within psi of the desired direction, else c."""
    norm = float(np.hypot(*force))
    if norm < 1e-12:
        return 1.0
    return 1.0 if float(desired @ -force) >= norm * math.cos(params.fov_half_angle) \
        else params.outside_weight


def turned_left(vector: np.ndarray, angle: float) -> np.ndarray:
    """Return the 2-D vector rotated counter-clockwise by angle (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * vector[0] - s * vector[1], s * vector[0] + c * vector[1]])


def surface_force(normal: np.ndarray, distance: float, params: SFMParams) -> np.ndarray:
    """Helbing & Molnar's wall repulsion along normal, at distance less the radius."""
    gap = distance - params.radius
    return params.wall_strength / params.wall_range * math.exp(-gap / params.wall_range) * \
        np.asarray(normal, float)


def wall_force(robot_xy: np.ndarray, wall: Wall, params: SFMParams) -> np.ndarray:
    """Helbing & Molnar's wall repulsion on the distance to the wall line less the radius."""
    n, offset = wall.halfplane()
    return surface_force(n, float(n @ robot_xy) - offset, params)


def group_force(obs: Observation, group: tuple[int, ...], params: SFMParams) -> np.ndarray:
    """Moussaid's attraction to the group's centre (group: the mates' rows of human_states)."""
    if not group or params.group_strength <= 0:
        return np.zeros(2)
    position = obs.robot_state[:2]
    members = np.vstack([position, obs.human_states[list(group), :2]])
    to_centre = members.mean(axis=0) - position
    dist = float(np.hypot(*to_centre))
    if dist <= 0.5 * (len(members) - 1):
        return np.zeros(2)
    return params.group_strength * to_centre / dist


def social_force(obs: Observation, params: SFMParams, group: tuple[int, ...] = ()
                 ) -> np.ndarray:
    """Return the total 2-D force (m/s^2) on the robot; group: its mates (group_force)."""
    state = obs.robot_state
    force = goal_force(state, obs.robot_goal, params)
    to_goal = obs.robot_goal[:2] - state[:2]
    dist = float(np.hypot(*to_goal))
    desired = to_goal / dist if dist > 1e-9 else \
        np.array([math.cos(state[2]), math.sin(state[2])])
    for other in np.vstack([obs.human_states, obs.peripheral_states]):
        f = repulsion(state[:2], other, params)
        weight = fov_weight(desired, f, params)
        if params.passing_turn > 0 and weight == 1.0:
            # in view: as if it stood a little to the left, so the agent keeps right (the
            # tie-break a symmetric crowd lacks); behind or beside, left as it is
            f = turned_left(f, params.passing_turn)
        force = force + weight * f
    if params.wall_strength > 0:
        for wall in obs.walls:
            force = force + wall_force(state[:2], wall, params)
        for n, d in zip(*obstacle_surfaces(obs, state[:2], params.surface_reach)):
            force = force + surface_force(n, float(d), params)
    return force + group_force(obs, group, params)


class Follower(Protocol):
    """What the conversion of a force to controls reads (SFMParams, ORCAParams)."""

    arrival_deceleration: float
    speed_epsilon: float
    limits: Limits
    dt: float


class Holder(Protocol):
    """What holding a control over the horizon reads (SFMParams, ORCAParams)."""

    limits: Limits
    dt: float
    horizon: int


def arrival_speed_cap(state: np.ndarray, goal: np.ndarray, params: Follower) -> float:
    """sqrt(2 b d): the highest speed from which braking at b stops at the goal."""
    if params.arrival_deceleration <= 0:
        return math.inf
    dist = float(np.hypot(goal[0] - state[0], goal[1] - state[1]))
    return math.sqrt(2.0 * params.arrival_deceleration * dist)


def force_to_control(state: np.ndarray, force: np.ndarray, params: Follower,
                     speed_cap: float = math.inf) -> np.ndarray:
    """
    [omega, a] from a 2-D force: along-heading part -> a, lateral part / v -> omega.

    Each component is clipped to its limit; a also so the next speed stays in [v_min, v_max]
    and below speed_cap.
    """
    th, v = float(state[2]), float(state[3])
    heading = np.array([math.cos(th), math.sin(th)])
    normal = np.array([-math.sin(th), math.cos(th)])
    lim = params.limits
    accel = float(force @ heading)
    omega = float(force @ normal) / max(v, params.speed_epsilon)
    omega = min(max(omega, -lim.omega_max), lim.omega_max)
    a_lo = max(-lim.accel_max, (lim.v_min - v) / params.dt)
    a_hi = min(lim.accel_max, (min(lim.v_max, speed_cap) - v) / params.dt)
    a_hi = max(a_hi, a_lo)          # speed measured outside the limits: brake fully
    accel = min(max(accel, a_lo), a_hi)
    return np.array([omega, accel])


def held_plan(obs: Observation, control: np.ndarray, params: Holder,
              label: str, start: float) -> PlanResult:
    """
    Return a reactive policy's answer: control, a rollout holding it, people at constant speed.

    label names the method in the diagnostics; start: perf_counter at the step's start.
    """
    controls = held_controls(obs.robot_state, control, params)
    diag = PlanDiagnostics(mode='planning', message=label)
    out = PlanResult(control=control,
                     robot_states=dynamics.rollout(obs.robot_state, controls, params.dt),
                     robot_controls=controls,
                     human_states=constant_velocity_states(obs.human_states, params.horizon,
                                                           params.dt),
                     diagnostics=diag, dt=params.dt)
    diag.planning_ms = 1e3 * (time.perf_counter() - start)
    return out


def held_controls(state: np.ndarray, control: np.ndarray, params: Holder) -> np.ndarray:
    """Hold the control over the horizon, its acceleration cut at the speed limits."""
    lim = params.limits
    out = np.tile(np.asarray(control, float), (params.horizon, 1))
    dynamics.accelerations_within_speed_limits(float(state[3]), out[:, 1], lim.v_min,
                                               lim.v_max, lim.accel_max, params.dt)
    out[0] = control
    return out


def sfm_control(obs: Observation, params: SFMParams, group: tuple[int, ...] = ()
                ) -> np.ndarray:
    """[omega, a] of the social force on the ego agent (group: social_force), clipped."""
    return force_to_control(obs.robot_state, social_force(obs, params, group), params,
                            arrival_speed_cap(obs.robot_state, obs.robot_goal, params))


class SocialForcePolicy:
    """RobotPolicy: Helbing & Molnar social forces, converted to clipped DEU controls."""

    def __init__(self, params: SFMParams | None = None) -> None:
        self.params = params if params is not None else SFMParams()

    def reset(self) -> None:
        """Nothing to forget: the model is memoryless."""

    def plan(self, obs: Observation) -> PlanResult:
        """Return the control of the current force, and a rollout holding it."""
        start = time.perf_counter()
        check_finite(obs)
        near = leave_out_far_agents(obs, MAX_AGENT_RANGE).observation   # far: no force
        validate_observation(near)
        return held_plan(obs, sfm_control(near, self.params), self.params, 'sfm', start)
