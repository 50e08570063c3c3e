"""
The planner node's last check of a command before it is published, without ROS.

Whatever the policy returned (the IBR planner, a baseline, or nothing when planning raised),
the published command has ``v_min <= v <= v_max`` and ``|omega| <= omega_max`` of the core's
limits; a command that is not finite becomes braking within the limits, the command the node
also sends when planning raises; during a careful period the speed is capped at
``careful_speed``. ``LimitedCommand`` says what was changed, for the log and /diagnostics.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from legible_nav.core.params import Limits, PlannerParams
from legible_nav.core.safety import braking_control
import numpy as np


@dataclass(frozen=True)
class LimitedCommand:
    """The command to publish, and what was changed to make it so."""

    v: float                  # m/s
    omega: float              # rad/s
    limited: str = ''         # why the policy's command was outside the limits ('' = it was not)
    capped: bool = False      # the careful period lowered the speed

    @property
    def changed(self) -> bool:
        """Tell whether the command differs from the policy's."""
        return bool(self.limited) or self.capped


def _within(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def braking_command(robot_state: np.ndarray, params: PlannerParams) -> tuple[float, float]:
    """Return (v, omega): straight on, decelerating to rest as hard as the limits allow."""
    u = braking_control(robot_state, params)
    return float(robot_state[3] + u[1] * params.dt), 0.0


def _rest_speed(limits: Limits) -> float:
    """Return the speed within the limits nearest to rest."""
    return _within(0.0, limits.v_min, limits.v_max)


def command_within_limits(v: float, omega: float, robot_state: np.ndarray,
                          params: PlannerParams,
                          careful_speed: float | None = None) -> LimitedCommand:
    """
    Return the command (v, omega) brought within the limits, and careful_speed if given.

    A command that is not finite is replaced by braking from robot_state's speed (itself
    brought within the limits). The careful cap bounds |v| but never goes below v_min:
    the limits are the robot's, the cap only a preference.
    """
    lim = params.limits
    reasons = []
    if not (math.isfinite(v) and math.isfinite(omega)):
        reasons.append(f'not finite (v {v}, omega {omega}): braking')
        v, omega = braking_command(robot_state, params)
        if not math.isfinite(v):       # no speed to brake from: rest
            v = _rest_speed(lim)
    within_v = _within(v, lim.v_min, lim.v_max)
    if within_v != v:
        reasons.append(f'v {v:.6g} m/s outside [{lim.v_min:g}, {lim.v_max:g}]')
    within_omega = _within(omega, -lim.omega_max, lim.omega_max)
    if within_omega != omega:
        reasons.append(f'omega {omega:.6g} rad/s outside +-{lim.omega_max:g}')
    capped_v = within_v
    if careful_speed is not None:
        capped_v = _within(_within(within_v, -careful_speed, careful_speed), lim.v_min, lim.v_max)
    return LimitedCommand(capped_v, within_omega, '; '.join(reasons), capped_v != within_v)
