"""
How the planner predicts agents it does not plan for: constant velocity, and assumed goals.

The one home of the constant-velocity prediction (peripheral agents, the safety layer's
uncooperative human, the baselines' predictions, a tracked person whose track went stale)
and of the goal assumed for a person whose goal is unknown.
"""

from __future__ import annotations

import math

import numpy as np


# A human without a known goal is assumed to keep walking where it heads: its goal is put
# this far ahead along its heading (well beyond the 2.5 s horizon at walking speed).
INFERRED_GOAL_DISTANCE = 10.0


def constant_velocity_positions(states: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """(H, N+1, 2) positions p + v [cos, sin] t dt of agents (H, 4) that keep their velocity."""
    states = np.asarray(states, float).reshape(-1, 4)
    if not len(states):
        return np.zeros((0, horizon + 1, 2))
    t = np.arange(horizon + 1) * dt
    vel = states[:, 3:4] * np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], -1)
    return states[:, None, :2] + vel[:, None, :] * t[None, :, None]


def constant_velocity_states(states: np.ndarray, horizon: int, dt: float) -> list[np.ndarray]:
    """(N+1, 4) states of each agent (H, 4) that keeps its heading and speed."""
    states = np.asarray(states, float).reshape(-1, 4)
    positions = constant_velocity_positions(states, horizon, dt)
    out = []
    for state, xy in zip(states, positions):
        pred = np.tile(state, (horizon + 1, 1))
        pred[:, :2] = xy
        out.append(pred)
    return out


def constant_velocity_state(state: np.ndarray, elapsed: float) -> np.ndarray:
    """Return the state (4,) an agent reaches after ``elapsed`` s at constant velocity."""
    out = np.array(state, float)
    out[0] += out[3] * math.cos(out[2]) * elapsed
    out[1] += out[3] * math.sin(out[2]) * elapsed
    return out


def inferred_goal(state: np.ndarray) -> np.ndarray:
    """Return the goal assumed for an agent whose goal is unknown: straight ahead."""
    th = float(state[2])
    return np.array([state[0] + INFERRED_GOAL_DISTANCE * math.cos(th),
                     state[1] + INFERRED_GOAL_DISTANCE * math.sin(th), th])
