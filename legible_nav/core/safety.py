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


# Someone walking away against the robot's heading, within this angle (rad) of it, has just
# passed it head-on: turned round, they would follow it, not walk into its way, and taking
# them so made the guard brake after every head-on pass (deviation #103).
PASSED_HEAD_ON = math.pi / 4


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
                     omegas: np.ndarray | None = None, steps: int | None = None) -> np.ndarray:
    """
    Return (steps, 2) controls that stop as fast as the limits allow, then stay at rest.

    The speed never reverses. Turn rates are ``omegas`` (steps,) clipped to the limits, or
    0; steps is the horizon unless given.
    """
    lim, dt = params.limits, params.dt
    n_steps = params.horizon if steps is None else steps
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


def people_now(problem: IBRProblem, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the modelled humans', then the peripheral agents' positions and velocities now."""
    humans, peripheral = problem.other_states, problem.peripheral
    xy = np.concatenate([humans[:, :2], peripheral[:, 0]])
    heading = humans[:, 2]
    velocity = np.concatenate([
        humans[:, 3:4] * np.column_stack([np.cos(heading), np.sin(heading)]),
        (peripheral[:, 1] - peripheral[:, 0]) / dt])
    return xy, velocity


def people_walking_away(problem: IBRProblem, params: PlannerParams, within: float,
                        now: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """
    Return the indices of the people walking away from the robot closer than ``within`` (m).

    Over the modelled humans, then the peripheral agents; ``now`` is ``people_now``'s answer
    when the caller has it (else it is computed). None (an empty array) if within is 0.
    """
    if within <= 0.0 or not (len(problem.other_states) or len(problem.peripheral)):
        return np.zeros(0, int)
    xy, velocity = people_now(problem, params.dt) if now is None else now
    offset = xy - problem.x0[:2]
    near = np.einsum('kd,kd->k', offset, offset) < within * within
    away = np.einsum('kd,kd->k', offset, velocity) > 0.0
    return np.flatnonzero(near & away)


def people_who_may_stop(problem: IBRProblem, params: PlannerParams,
                        now: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """
    Return the indices of the people who may stop where they are (``may_stop_within``).

    Those walking away from the robot within that distance (``people_walking_away``).
    Walking away, a person is behind the robot's crossing of their way; stopping or
    turning there, they are where the robot passes.
    """
    return people_walking_away(problem, params, params.safety.may_stop_within, now)


def people_who_may_turn_back(problem: IBRProblem, params: PlannerParams,
                             now: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """
    Return the indices of the people who may turn back (``may_turn_within``).

    Those walking away from the robot within that distance: turned round, they walk at it.
    Not those walking against the robot's heading (within PASSED_HEAD_ON of it), who have
    just passed it head-on: turned round, they would walk its way behind it.
    """
    if params.safety.may_turn_within <= 0.0:
        return np.zeros(0, int)
    now = people_now(problem, params.dt) if now is None else now
    away = people_walking_away(problem, params, params.safety.may_turn_within, now)
    _, velocity = now
    heading = problem.x0[2]
    along = velocity[away] @ np.array([math.cos(heading), math.sin(heading)])
    speed = np.linalg.norm(velocity[away], axis=1)
    return away[along >= -math.cos(PASSED_HEAD_ON) * speed]


@dataclass
class SafetyReport:
    """What the safety layer did in one step."""

    # 'clear' | 'replanned' | 'kept' (the re-solve failed) | 'late' (the deadline stopped it
    # before it had an answer): with 'kept' and 'late' the IBR plan goes on to the guard
    action: str
    clearance_before: float    # m, to the constant-velocity predictions, within check_time
    clearance_after: float

    def message(self) -> str:
        """One line for PlanDiagnostics.message."""
        text = (f'safety {self.action}: clearance to constant-velocity humans '
                f'{self.clearance_before:.2f} -> {self.clearance_after:.2f} m')
        if self.action == 'late':
            text += ' (the re-solve ran out of time: the IBR plan goes to the command guard)'
        return text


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
              log: SolveLog | None = None,
              stop_at: float | None = None) -> tuple[Trajectory, SafetyReport]:
        """
        Return the plan to execute and what was done.

        problem: IBR's input (the robot's state and goal, the measured humans, the
        peripheral agents' predictions, the obstacles, the walls); plan: the robot's IBR
        plan; human_plans: IBR's plans of the humans, (N+1, 4) each. stop_at: when the
        re-solve's QPs after its first must stop (perf_counter; None: never); it answers
        with its last finished iterate.
        """
        p, s = self.params, self.params.safety
        predictions = constant_velocity_positions(problem.other_states, p.horizon, p.dt)
        # what the plan must clear: the humans as they move now, the peripheral agents, and
        # the obstacles (beyond their extra radius over a person's)
        # and those who may stop where they are, standing there
        now = people_now(problem, p.dt)
        may_stop = people_who_may_stop(problem, p, now)
        standing = np.repeat(now[0][may_stop, None, :], p.horizon + 1, axis=1)
        bodies = np.concatenate([predictions, problem.peripheral, standing,
                                 problem.obstacle_positions(p.horizon)])
        extra = np.concatenate([np.zeros(len(predictions) + len(problem.peripheral)
                                         + len(standing)),
                                problem.obstacles[:, 2] - p.ego.collision_radius / 2])
        before = clearance(plan.states[:, :2], bodies, self.steps, extra)
        if before >= s.trigger_radius:
            return plan, SafetyReport('clear', before, before)
        fixed = [h[:, :2] for h in human_plans] + list(bodies)
        fixed = nearer_far_agents(np.stack(fixed, 0), plan.states[:, :2])
        radii = np.concatenate([np.full(len(human_plans) + len(extra) - len(problem.obstacles),
                                        s.radius),
                                s.radius / 2 + problem.obstacles[:, 2]])
        self.optimizer.stop_at = stop_at
        try:
            safe = self.optimizer.solve_follower(problem.x0, problem.goal, problem.ego_walls,
                                                 fixed, plan, None, log, radii=radii)
        finally:
            self.optimizer.stop_at = None
        chosen, action = plan, 'late' if self.optimizer.cut_by_deadline else 'kept'
        if safe.ok and np.all(np.isfinite(safe.controls)) and np.all(np.isfinite(safe.states)):
            chosen, action = safe, 'replanned'
        after = clearance(chosen.states[:, :2], bodies, self.steps, extra)
        return chosen, SafetyReport(action, before, after)


# Distances (m) closer than the current one by less than this count as kept: the exact step
# of a robot turning on the spot moves its centre by round-off.
KEPT_DISTANCE = 1e-6
# Evading (turning at speed, then braking) is taken over braking when it keeps at least
# this much more (m), for EVADE_STEPS steps before braking.
EVADE_GAIN = 0.05
EVADE_STEPS = 10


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

    # 'clear' | 'kept' (the rest of the last step's trajectory) | 'brake' | 'stopped'
    # (braking cannot keep the distance)
    action: str
    body: str = ''       # the body that decided it
    distance: float = math.inf    # m, centre to centre, now

    def message(self) -> str:
        """One line for PlanDiagnostics.message."""
        if self.action == 'kept':
            return (f'guard kept the last plan: the new one would bring the robot too close '
                    f'to {self.body} ({self.distance:.2f} m now)')
        if self.action == 'evade':
            return (f'guard evade: {self.body} ({self.distance:.2f} m now) would walk into the '
                    f'robot braking: turning away at speed, then braking')
        if self.action == 'brake':
            return (f'guard brake: continuing would bring the robot too close to {self.body} '
                    f'({self.distance:.2f} m now)')
        return (f'guard stopped: {self.body} is {self.distance:.2f} m away and closer than '
                f'braking can keep it (passive safety: braking to rest)')


class CommandGuard:
    """
    The last check on the robot's plan before its first control is applied.

    Everyone is taken walking on at their present velocity (a person standing, an obstacle:
    staying where they are) for ``safety.look_ahead`` s, and a command as lasting
    ``safety.command_hold`` s (the base keeps it until a late next one). A plan passes when
    the robot keeps ``safety.stop_radius`` (beyond each obstacle's extra radius) from every
    one of them, and never comes closer than it is now to one already inside that
    distance, along one of two ways on: its first command, then braking as hard as the
    limits allow along its turn rates and standing (the robot can always stop there), or
    the whole plan, then braking (committed to it: across a person's way rather than
    stopping in it). Otherwise the rest of the last step's trajectory is kept if it still
    passes; otherwise the robot brakes at the limit now, turning as the plan does or as
    keeps the most distance; when even that cannot keep the distance (a person walking at
    it), it turns away at speed and then brakes if that keeps more, or brakes to rest, and
    the report says which. See docs/reliability.md for the guarantee and its assumptions.
    """

    def __init__(self, params: PlannerParams) -> None:
        self.params = params
        s, lim = params.safety, params.limits
        # the states checked: look_ahead, and at least a plan and braking to rest after it
        braking = int(math.ceil(max(abs(lim.v_min), lim.v_max) / (lim.accel_max * params.dt)))
        self.steps = max(int(math.ceil(s.look_ahead / params.dt - 1e-9)),
                         params.horizon + braking)
        # the controls of the last step's trajectory (frame-free): the rest of it is a way on
        self._previous: np.ndarray | None = None
        # steps a command is taken to last: the base keeps it until the next one comes
        self.hold = max(1, min(params.horizon,
                               int(math.ceil(s.command_hold / params.dt - 1e-9))))

    def reset(self) -> None:
        """Forget the last step's trajectory."""
        self._previous = None

    def _held(self, x0: np.ndarray, control: np.ndarray) -> np.ndarray:
        """
        Return the states (k+1, 4) of a command held until the next one may come.

        ``control`` for a step, then its speed and turn rate for the rest of
        ``safety.command_hold``.
        """
        p = self.params
        controls = np.zeros((self.hold, 2))
        controls[:, 0] = control[0]
        controls[0, 1] = control[1]
        return dynamics.rollout(x0, controls, p.dt)

    def _braking_path(self, states: np.ndarray, omegas: np.ndarray) -> np.ndarray:
        """Positions (steps+1, 2): along ``states`` (k+1, 4), then braking to rest."""
        p = self.params
        rest = self.steps + 1 - len(states)
        turn = np.zeros(rest)
        turn[:min(rest, len(omegas))] = omegas[:rest]
        after = braking_controls(states[-1], p, turn, rest)
        tail = dynamics.rollout(states[-1], after, p.dt)[1:]
        return np.vstack([states[:, :2], tail[:, :2]])

    def _margin(self, path: np.ndarray, bodies: Bodies, now: np.ndarray) -> np.ndarray:
        """
        Per body: how far the path stays outside what it must keep (< 0: it does not).

        Against each body walking on at its present velocity, state by state.
        """
        keep = np.minimum(self.params.safety.stop_radius + bodies.extra, now)
        times = self.params.dt * np.arange(1, len(path))
        walking = bodies.xy[None] + times[:, None, None] * bodies.velocity[None]
        gap = path[1:, None, :] - walking
        margin = np.hypot(gap[..., 0], gap[..., 1]).min(axis=0)
        return margin - keep + KEPT_DISTANCE

    def check(self, x0: np.ndarray, plan: Trajectory, bodies: Bodies
              ) -> tuple[Trajectory, GuardReport]:
        """Return the plan to execute (the plan, the last one's rest, or braking) and why."""
        if not len(bodies.xy):
            return plan, GuardReport('clear')
        p = self.params
        lim = p.limits
        offset = x0[:2] - bodies.xy
        now = np.hypot(offset[:, 0], offset[:, 1])
        omegas = np.clip(plan.controls[:, 0], -lim.omega_max, lim.omega_max)
        first_path = self._braking_path(self._held(x0, plan.controls[0]), omegas[1:])
        first = self._margin(first_path, bodies, now)
        whole = self._margin(self._braking_path(dynamics.rollout(x0, plan.controls, p.dt),
                                                np.zeros(0)), bodies, now)
        if max(first.min(), whole.min()) >= 0.0:
            return self._taken(plan, GuardReport('clear'))
        worst = int(np.argmin(np.maximum(first, whole)))
        if self._previous is not None:
            # the rest of the last step's trajectory, if it still keeps the distance: a
            # robot committed to crossing a person's way goes on across rather than stop in it
            rest = self._within_limits(x0, np.vstack([self._previous[1:], [[0.0, -np.inf]]]))
            states = dynamics.rollout(x0, rest, p.dt)
            if self._margin(self._braking_path(states, np.zeros(0)), bodies, now).min() >= 0.0:
                return self._taken(Trajectory(states, rest), GuardReport(
                    'kept', bodies.names[worst], float(now[worst])))
        decel = float(braking_control(x0, p)[1])       # the first step of braking to rest
        best = None
        for omega in (float(omegas[0]), 0.0, lim.omega_max, -lim.omega_max):
            path = self._braking_path(self._held(x0, np.array([omega, decel])),
                                      np.full(p.horizon, omega))
            score = float(self._margin(path, bodies, now).min())
            if best is None or score > best[0] + KEPT_DISTANCE:
                best = (score, omega)
        score, omega = best
        controls = braking_controls(x0, p, np.full(p.horizon, omega))
        action = 'brake' if score >= 0.0 else 'stopped'
        if score < 0.0:
            # braking cannot keep the distance (someone walks into where the robot stops):
            # turning hard at its speed or faster for a while, then braking, may
            evade = self._evasion(x0, bodies, now)
            if evade[0] > score + EVADE_GAIN:
                score, controls = evade
                action = 'evade'
        braking = Trajectory(dynamics.rollout(x0, controls, p.dt), controls)
        return self._taken(braking, GuardReport(action, bodies.names[worst], float(now[worst])))

    def _within_limits(self, x0: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """Return controls clipped to the limits and so that the speed stays within them."""
        lim, dt = self.params.limits, self.params.dt
        out = np.array(controls, float)
        out[:, 0] = np.clip(out[:, 0], -lim.omega_max, lim.omega_max)
        dynamics.accelerations_within_speed_limits(float(np.clip(x0[3], lim.v_min, lim.v_max)),
                                                   out[:, 1], lim.v_min, lim.v_max,
                                                   lim.accel_max, dt)
        return out

    def _evasion(self, x0: np.ndarray, bodies: Bodies, now: np.ndarray
                 ) -> tuple[float, np.ndarray]:
        """Return the best (margin, controls) of turning at the limit at speed, then braking."""
        p, lim = self.params, self.params.limits
        best = (-math.inf, np.zeros((p.horizon, 2)))
        steps = min(p.horizon, EVADE_STEPS)
        for omega in (lim.omega_max, -lim.omega_max, 0.0):
            for accel in (0.0, lim.accel_max):
                controls = np.zeros((p.horizon, 2))
                controls[:, 0] = omega
                controls[:steps, 1] = accel
                controls[:steps] = self._within_limits(x0, controls[:steps])
                states = dynamics.rollout(x0, controls[:steps], p.dt)
                controls[steps:] = braking_controls(states[-1], p, np.full(
                    p.horizon - steps, omega), p.horizon - steps)
                path = self._braking_path(dynamics.rollout(x0, controls, p.dt), np.zeros(0))
                score = float(self._margin(path, bodies, now).min())
                if score > best[0] + KEPT_DISTANCE:
                    best = (score, controls)
        return best

    def _taken(self, chosen: Trajectory, report: GuardReport) -> tuple[Trajectory, GuardReport]:
        """Remember what is executed (the next step may keep its rest), and return it."""
        self._previous = np.array(chosen.controls, float)
        return chosen, report
