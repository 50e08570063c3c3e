"""
The safety layer beyond the paper, and braking within the limits.

``SafetyLayer`` (``PlannerParams.safety``, off by default): a human who does not cooperate
(the ``unaware`` model never avoids) can leave the robot too little room when the robot plans
with the paper's inconvenience budget against a model of a cooperative human. After IBR, the
robot's plan is checked against a constant-velocity prediction of every interacting human;
when it comes closer than ``safety.trigger_radius`` within ``safety.check_time``, the robot's
follower problem is solved again against both the modelled plans and the predictions
(collision radius ``safety.radius``), without the budget and with a stiffer slack weight.
If even that plan stays closer than ``safety.brake_radius``, braking along the re-solved path
is taken instead when it keeps more clearance. See docs/reliability.md.

Braking to rest (``braking_controls``, ``braking_control``) is the one home of the stop the
planner's fallback, the safety layer and the planner node use.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

from legible_nav.core import dynamics
from legible_nav.core.conditioning import nearer_far_agents
from legible_nav.core.params import PlannerParams
from legible_nav.core.prediction import constant_velocity_positions
from legible_nav.core.scp import AgentOptimizer, SolveLog, Trajectory
import numpy as np


def clearance(positions: np.ndarray, predictions: np.ndarray, steps: int) -> float:
    """
    Return the smallest distance between a plan and predictions over states 1..steps.

    positions (N+1, 2), predictions (H, N+1, 2); inf without predictions.
    """
    if not len(predictions):
        return math.inf
    d = positions[None, 1:steps + 1] - predictions[:, 1:steps + 1]
    return float(np.min(np.hypot(d[..., 0], d[..., 1])))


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
        cost = replace(params.ego, budget=None, slack_weight=s.slack_weight,
                       collision_radius=s.radius, follower_iterations=s.iterations)
        self.optimizer = AgentOptimizer(f'{name}_safety', cost, params.limits,
                                        params.horizon, params.dt, params.solver,
                                        params.wall_slack_weight)
        # states 1..steps are checked (a hair below a whole step rounds down)
        steps = int(math.ceil(s.check_time / params.dt - 1e-9))
        self.steps = max(1, min(params.horizon, steps))

    def reset(self) -> None:
        """Forget warm starts."""
        self.optimizer.reset()

    def apply(self, x0: np.ndarray, goal: np.ndarray, plan: Trajectory,
              human_states: np.ndarray, human_plans: list[np.ndarray],
              peripheral: np.ndarray, walls: np.ndarray,
              log: SolveLog | None = None) -> tuple[Trajectory, SafetyReport]:
        """
        Return the plan to execute and what was done.

        x0 (4,), goal (3,): the robot's state and goal; plan: its IBR plan; human_states
        (H, 4): measured humans; human_plans: IBR's plans of them, (N+1, 4) each; peripheral
        (P, N+1, 2) predicted positions; walls (W, 3) half-plane rows for the robot.
        """
        p, s = self.params, self.params.safety
        predictions = constant_velocity_positions(human_states, p.horizon, p.dt)
        before = clearance(plan.states[:, :2], predictions, self.steps)
        if before >= s.trigger_radius:
            return plan, SafetyReport('clear', before, before)
        fixed = [h[:, :2] for h in human_plans] + list(predictions) + list(peripheral)
        fixed = nearer_far_agents(np.stack(fixed, 0), plan.states[:, :2])
        safe = self.optimizer.solve_follower(x0, goal, walls, fixed, plan, None, log)
        chosen, action = plan, 'kept'
        if safe.ok and np.all(np.isfinite(safe.controls)) and np.all(np.isfinite(safe.states)):
            chosen, action = safe, 'replanned'
        after = clearance(chosen.states[:, :2], predictions, self.steps)
        if after < s.brake_radius:
            braking = braking_along(chosen, x0, p)
            braked = clearance(braking.states[:, :2], predictions, self.steps)
            if braked > after:
                chosen, action, after = braking, 'brake', braked
        return chosen, SafetyReport(action, before, after)
