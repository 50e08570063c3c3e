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


def convenience_hessian(n_steps: int, weights: tuple[float, float, float]) -> np.ndarray:
    """
    Return the Hessian of c over x_0..x_N: (4 (N+1), 4 (N+1)), x_t in rows 4t..4t+3.

    c is quadratic, so the Hessian H is constant and c = x'Hx/2 - 2 w3 g . x_N + w3 |g|^2.
    Each squared difference w (s_b - s_a)^2 adds 2 w to the diagonal at a and b and -2 w at
    (a, b) and (b, a); x_0 enters the first differences.
    """
    w1, w2, w3 = weights
    size = 4 * (n_steps + 1)
    hess = np.zeros((size, size))
    diagonal = np.zeros((n_steps + 1, 4))
    # w1 |p_{t+1} - p_t|^2 for t = 0..N-1, w2 (v_{t+1} - v_t)^2 for t = 0..N-2
    for comp, weight, pairs in ((0, w1, n_steps), (1, w1, n_steps), (3, w2, n_steps - 1)):
        diagonal[:pairs, comp] += 2 * weight
        diagonal[1:pairs + 1, comp] += 2 * weight
        first = 4 * np.arange(pairs) + comp
        hess[first, first + 4] -= 2 * weight
        hess[first + 4, first] -= 2 * weight
    diagonal[-1] += 2 * w3                   # w3 |x_N - g|^2
    hess[np.diag_indices(size)] = diagonal.ravel()
    return hess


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
