"""
The safety behaviour beyond the paper, and braking within the limits (docs/reliability.md A4).

On with ``PlannerParams.safety.enabled`` (the planner node's default, the ``ours_safe``
preset), off in the paper's presets. A person who does not make room leaves a robot that
plans against a cooperative model, with a soft collision constraint, too little room, or
none: it drives through.

- ``SafetyLayer``: after IBR, the robot's plan is checked against a constant-velocity
  prediction of every interacting human (and the peripheral agents and obstacles); when it
  comes closer than ``safety.trigger_radius`` within ``safety.check_time``, the robot's
  follower problem is solved again against both the modelled plans and the predictions,
  without the budget, with an exact penalty on the collision slack and rows beside a person
  the plan runs through (``AgentCost.tangent_overlaps``).
- ``CommandGuard``: the last check of the plan before its first control goes out; it brakes
  at the limit rather than let the robot come within ``safety.stop_radius`` of a person.

Braking to rest (``braking_controls``, ``braking_control``) is the one home of the stop the
planner's fallback, the guard and the planner node use.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Sequence

from legible_nav.core import dynamics
from legible_nav.core.conditioning import nearer_far_agents
from legible_nav.core.ibr import IBRProblem
from legible_nav.core.params import PlannerParams
from legible_nav.core.prediction import constant_velocity_positions
from legible_nav.core.scp import AgentOptimizer, SolveLog, Trajectory
import numpy as np


def clearance(positions: np.ndarray, predictions: np.ndarray, steps: int,
              extra: np.ndarray | None = None) -> float:
    """
    Return the smallest distance between a plan and predictions over states 1..steps.

    positions (N+1, 2), predictions (H, N+1, 2); extra (H,) is taken off each one's
    distance (an obstacle's radius beyond a person's); inf without predictions.
    """
    if not len(predictions):
        return math.inf
    d = positions[None, 1:steps + 1] - predictions[:, 1:steps + 1]
    dist = np.hypot(d[..., 0], d[..., 1])
    if extra is not None:
        dist = dist - extra[:, None]
    return float(np.min(dist))


def braking_controls(x0: np.ndarray, params: PlannerParams,
                     omegas: np.ndarray | None = None) -> np.ndarray:
    """
    Return (N, 2) controls that stop as fast as the limits allow, then stay at rest.

    The speed never reverses. Turn rates are ``omegas`` (N,) clipped to the limits, or 0.
    """
    lim, dt, n_steps = params.limits, params.dt, params.horizon
    controls = np.zeros((n_steps, 2))
    if omegas is not None:
        controls[:, 0] = np.clip(omegas, -lim.omega_max, lim.omega_max)
    v = float(x0[3])
    for t in range(n_steps):
        controls[t, 1] = min(max(-v / dt, -lim.accel_max), lim.accel_max)
        v += controls[t, 1] * dt
    return controls


def braking_control(state: np.ndarray, params: PlannerParams) -> np.ndarray:
    """Return the first control of ``braking_controls``: straight, decelerating to rest."""
    return braking_controls(state, params)[0]


def braking_along(plan: Trajectory, x0: np.ndarray, params: PlannerParams) -> Trajectory:
    """Keep the plan's turn rates with the hardest deceleration to rest the limits allow."""
    controls = braking_controls(x0, params, plan.controls[:, 0])
    return Trajectory(dynamics.rollout(x0, controls, params.dt), controls)


@dataclass
class SafetyReport:
    """What the safety layer did in one step."""

    action: str                # 'clear' | 'replanned' | 'brake' | 'kept' (re-solve failed)
    clearance_before: float    # m, to the constant-velocity predictions, within check_time
    clearance_after: float

    def message(self) -> str:
        """One line for PlanDiagnostics.message."""
        return (f'safety {self.action}: clearance to constant-velocity humans '
                f'{self.clearance_before:.2f} -> {self.clearance_after:.2f} m')


class SafetyLayer:
    """Checks the robot's IBR plan against constant-velocity humans; re-solves if too close."""

    def __init__(self, params: PlannerParams, name: str = 'robot') -> None:
        self.params = params
        s = params.safety
        # The re-solve: no budget, a stiffer slack with an exact penalty (passing through
        # never pays), and rows beside a person the plan runs through (tangent_overlaps):
        # linearised at a plan straight through a person, the paper's rows hold no way round.
        cost = replace(params.ego, budget=None, slack_weight=s.slack_weight,
                       collision_radius=s.radius, follower_iterations=s.iterations,
                       slack_penalty=s.slack_penalty, tangent_overlaps=True)
        self.optimizer = AgentOptimizer(f'{name}_safety', cost, params.limits,
                                        params.horizon, params.dt, params.solver,
                                        params.wall_slack_weight)
        # states 1..steps are checked (a hair below a whole step rounds down)
        steps = int(math.ceil(s.check_time / params.dt - 1e-9))
        self.steps = max(1, min(params.horizon, steps))

    def reset(self) -> None:
        """Forget warm starts."""
        self.optimizer.reset()

    def apply(self, problem: IBRProblem, plan: Trajectory, human_plans: list[np.ndarray],
              log: SolveLog | None = None) -> tuple[Trajectory, SafetyReport]:
        """
        Return the plan to execute and what was done.

        problem: IBR's input (the robot's state and goal, the measured humans, the
        peripheral agents' predictions, the obstacles, the walls); plan: the robot's IBR
        plan; human_plans: IBR's plans of the humans, (N+1, 4) each.
        """
        p, s = self.params, self.params.safety
        predictions = constant_velocity_positions(problem.other_states, p.horizon, p.dt)
        # what the plan must clear: the humans as they move now, the peripheral agents, and
        # the obstacles (beyond their extra radius over a person's)
        bodies = np.concatenate([predictions, problem.peripheral,
                                 problem.obstacle_positions(p.horizon)])
        extra = np.concatenate([np.zeros(len(predictions) + len(problem.peripheral)),
                                problem.obstacles[:, 2] - p.ego.collision_radius / 2])
        before = clearance(plan.states[:, :2], bodies, self.steps, extra)
        if before >= s.trigger_radius:
            return plan, SafetyReport('clear', before, before)
        fixed = [h[:, :2] for h in human_plans] + list(bodies)
        fixed = nearer_far_agents(np.stack(fixed, 0), plan.states[:, :2])
        radii = np.concatenate([np.full(len(human_plans) + len(extra) - len(problem.obstacles),
                                        s.radius),
                                s.radius / 2 + problem.obstacles[:, 2]])
        safe = self.optimizer.solve_follower(problem.x0, problem.goal, problem.ego_walls, fixed,
                                             plan, None, log, radii=radii)
        chosen, action = plan, 'kept'
        if safe.ok and np.all(np.isfinite(safe.controls)) and np.all(np.isfinite(safe.states)):
            chosen, action = safe, 'replanned'
        after = clearance(chosen.states[:, :2], bodies, self.steps, extra)
        return chosen, SafetyReport(action, before, after)


# Distances (m) closer than the current one by less than this count as kept: the exact step
# of a robot turning on the spot moves its centre by round-off.
KEPT_DISTANCE = 1e-6


@dataclass(frozen=True)
class Bodies:
    """What the command guard keeps the robot away from: people and obstacles, as they are."""

    xy: np.ndarray          # (K, 2) positions now
    extra: np.ndarray       # (K,) radius beyond a person's (0 for a person)
    names: tuple[str, ...]  # for the diagnostics
    velocity: np.ndarray    # (K, 2) world velocities now (0 for an obstacle)

    @staticmethod
    def of(names: Sequence[str], xy: np.ndarray, extra: np.ndarray | None = None,
           velocity: np.ndarray | None = None) -> 'Bodies':
        """Return the bodies named ``names`` at xy (K, 2); extra radii and velocities 0 if None."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        extra = np.zeros(len(xy)) if extra is None else np.asarray(extra, float).reshape(-1)
        velocity = np.zeros_like(xy) if velocity is None else \
            np.asarray(velocity, float).reshape(-1, 2)
        return Bodies(xy, extra, tuple(names), velocity)


@dataclass
class GuardReport:
    """What the command guard did in one step."""

    action: str          # 'clear' | 'brake' | 'stopped' (braking cannot keep the distance)
    body: str = ''       # the body that decided it
    distance: float = math.inf    # m, centre to centre, now

    def message(self) -> str:
        """One line for PlanDiagnostics.message."""
        if self.action == 'brake':
            return (f'guard brake: continuing would bring the robot too close to {self.body} '
                    f'({self.distance:.2f} m now)')
        return (f'guard stopped: {self.body} is {self.distance:.2f} m away and closer than '
                f'braking can keep it (passive safety: braking to rest)')


class CommandGuard:
    """
    The last check on the robot's plan before its first control is applied.

    A plan passes when, after its first step and then braking as hard as the limits allow
    along its turn rates, the robot stays at least ``safety.stop_radius`` (beyond each
    obstacle's extra radius) from every person and obstacle, where they are now or walking
    on at their present velocity, and never comes closer than it is now to one already
    inside that distance. Otherwise the robot
    brakes at the limit now, turning as the plan does or as keeps the most distance; when
    even that cannot keep the distance (a person closing in), it is braking to rest and the
    report says so. See docs/reliability.md for the guarantee and its assumptions.
    """

    def __init__(self, params: PlannerParams) -> None:
        self.params = params

    def _braking_path(self, x0: np.ndarray, first: np.ndarray, omegas: np.ndarray
                      ) -> np.ndarray:
        """Positions (N+1, 2): control ``first`` for one step, then braking to rest."""
        p = self.params
        x1 = np.array(dynamics.step_scalar(x0, first, p.dt))
        after = braking_controls(x1, p, np.append(omegas, 0.0))
        states = dynamics.rollout(x1, after[:-1], p.dt)
        return np.vstack([x0[None, :2], states[:, :2]])

    def _margin(self, path: np.ndarray, bodies: Bodies, now: np.ndarray) -> np.ndarray:
        """
        Per body: how far the path stays outside what it must keep (< 0: it does not).

        Against a person standing where they are now, or walking on as they do now,
        whichever the path keeps clear of: a person passing the robot leaves the place they
        stand at now, and one who stands still is both.
        """
        keep = np.minimum(self.params.safety.stop_radius + bodies.extra, now)
        times = self.params.dt * np.arange(1, len(path))
        walking = bodies.xy[None] + times[:, None, None] * bodies.velocity[None]
        margins = []
        for where in (bodies.xy[None], walking):
            gap = path[1:, None, :] - where
            margins.append(np.hypot(gap[..., 0], gap[..., 1]).min(axis=0))
        return np.maximum(*margins) - keep + KEPT_DISTANCE

    def check(self, x0: np.ndarray, plan: Trajectory, bodies: Bodies
              ) -> tuple[Trajectory, GuardReport]:
        """Return the plan to execute (the plan, or braking) and what was done."""
        if not len(bodies.xy):
            return plan, GuardReport('clear')
        p = self.params
        lim = p.limits
        offset = x0[:2] - bodies.xy
        now = np.hypot(offset[:, 0], offset[:, 1])
        omegas = np.clip(plan.controls[:, 0], -lim.omega_max, lim.omega_max)
        margin = self._margin(self._braking_path(x0, plan.controls[0], omegas[1:]), bodies,
                              now)
        if margin.min() >= 0.0:
            return plan, GuardReport('clear')
        worst = int(np.argmin(margin))
        decel = float(braking_control(x0, p)[1])       # the first step of braking to rest
        best = None
        for omega in (float(omegas[0]), 0.0, lim.omega_max, -lim.omega_max):
            turn = np.full(p.horizon, omega)
            first = np.array([omega, decel])
            score = float(self._margin(self._braking_path(x0, first, turn[1:]), bodies,
                                       now).min())
            if best is None or score > best[0] + KEPT_DISTANCE:
                best = (score, omega)
        score, omega = best
        braking = braking_along(Trajectory(plan.states, np.column_stack(
            [np.full(p.horizon, omega), np.zeros(p.horizon)])), x0, p)
        action = 'brake' if score >= 0.0 else 'stopped'
        return braking, GuardReport(action, bodies.names[worst], float(now[worst]))
