"""
The inconvenience of a trajectory: the convenience c(tau), its Hessian, the budget.

c(tau) = w1 sum ||p_{t+1} - p_t||^2 + w2 sum_{t<=N-2} (v_{t+1} - v_t)^2 + w3 ||x_N - g||^2
with g = [gx, gy, heading, 0] (``goal_vector``). An agent's budget is (1 + rho) times c of its
ideal plan (``inconvenience_budget``); its inconvenience after IBR is the relative excess of
c over that ideal (``relative_inconvenience``).
"""

from __future__ import annotations

import numpy as np


def goal_vector(goal: np.ndarray) -> np.ndarray:
    """Return the state c compares x_N with: [gx, gy, heading, 0] from [gx, gy, heading]."""
    return np.array([goal[0], goal[1], goal[2], 0.0])


def convenience(states: np.ndarray, goal4: np.ndarray,
                weights: tuple[float, float, float]) -> float:
    """
    Return c(tau) of docs/algorithm.md §3 for states x_0..x_N.

    c = w1 sum ||p_{t+1} - p_t||^2 + w2 sum_{t<=N-2} (v_{t+1} - v_t)^2 + w3 ||x_N - g||^2,
    g = [gx, gy, heading, 0].
    """
    step = states[1:] - states[:-1]
    err = states[-1] - goal4
    mask = _convenience_weights(len(step), weights)
    return float(np.vdot(step * step, mask) + weights[2] * (err @ err))


_CONVENIENCE_WEIGHTS: dict[tuple[int, tuple[float, float, float]], np.ndarray] = {}


def _convenience_weights(n_steps: int, weights: tuple[float, float, float]) -> np.ndarray:
    """(N, 4) weights of the squared steps in c: w1 on positions, w2 on v except the last."""
    key = (n_steps, tuple(weights))
    mask = _CONVENIENCE_WEIGHTS.get(key)
    if mask is None:
        mask = np.zeros((n_steps, 4))
        mask[:, :2] = weights[0]
        mask[:-1, 3] = weights[1]
        if len(_CONVENIENCE_WEIGHTS) < 256:
            _CONVENIENCE_WEIGHTS[key] = mask
    return mask


def convenience_and_gradient(states: np.ndarray, goal4: np.ndarray,
                             weights: tuple[float, float, float]
                             ) -> tuple[float, np.ndarray]:
    """c(tau) and dc/dx_t for t = 0..N (row 0 is unused: x_0 is fixed)."""
    w1, w2, w3 = weights
    step = states[1:] - states[:-1]                  # x_{t+1} - x_t, t = 0..N-1
    sq = step * step
    err = states[-1] - goal4
    value = float(w1 * sq[:, :2].sum() + w2 * sq[:-1, 3].sum() + w3 * (err @ err))
    grad = np.zeros_like(states)
    g_pos = (2 * w1) * step[:, :2]
    grad[1:, :2] = g_pos
    grad[:-1, :2] -= g_pos
    g_v = (2 * w2) * step[:-1, 3]                    # v_{t+1} - v_t, t = 0..N-2
    grad[1:-1, 3] = g_v
    grad[:-2, 3] -= g_v
    grad[-1] += (2 * w3) * err
    return value, grad


def budget_hessian(n_steps: int, weights: tuple[float, float, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the Hessian of c over x_1..x_N: its diagonal and off-diagonal entries.

    The diagonal as (N, 4), the off-diagonal entries in the order of the 'budget_off'
    pattern block (px_t-px_{t+1}, py_t-py_{t+1}, v_t-v_{t+1}).
    """
    w1, w2, w3 = weights
    diag = np.zeros((n_steps, 4))
    t = np.arange(1, n_steps + 1)
    diag[:, 0] = diag[:, 1] = 2 * w1 * (1 + (t <= n_steps - 1))
    diag[:, 3] = 2 * w2 * ((t <= n_steps - 1).astype(float) + (t <= n_steps - 2))
    diag[-1] += 2 * w3 * np.array([1.0, 1.0, 1.0, 1.0])
    off = np.concatenate([np.full(n_steps - 1, -2 * w1), np.full(n_steps - 1, -2 * w1),
                          np.full(n_steps - 2, -2 * w2)])
    return diag, off


def hessian_times(states: np.ndarray, diag: np.ndarray, off: np.ndarray) -> np.ndarray:
    """(Hessian of c) @ x over x_1..x_N, returned as (N+1, 4) with row 0 zero."""
    n_steps = len(states) - 1
    x = states[1:]
    out = np.zeros_like(states)
    hx = diag * x
    k = n_steps - 1
    for comp, o in ((0, off[:k]), (1, off[k:2 * k])):
        hx[:-1, comp] += o * x[1:, comp]
        hx[1:, comp] += o * x[:-1, comp]
    ov = off[2 * k:]
    hx[:-2, 3] += ov * x[1:-1, 3]
    hx[1:-1, 3] += ov * x[:-2, 3]
    out[1:] = hx
    return out


def inconvenience_budget(rho: float | None, ideal_states: np.ndarray, goal: np.ndarray,
                         weights: tuple[float, float, float]) -> float | None:
    """(1 + rho) c(ideal), or None when the budget is off (rho None)."""
    if rho is None:
        return None
    return (1.0 + rho) * convenience(ideal_states, goal_vector(goal), weights)


def relative_inconvenience(states: np.ndarray, ideal_states: np.ndarray, goal: np.ndarray,
                           weights: tuple[float, float, float]) -> float:
    """(c(plan) - c(ideal)) / c(ideal): what the interaction costs an agent (0: nothing)."""
    g4 = goal_vector(goal)
    c_ideal = convenience(ideal_states, g4, weights)
    return (convenience(states, g4, weights) - c_ideal) / max(c_ideal, 1e-9)
