"""Dynamically-extended unicycle: exact zero-order-hold step and its exact Jacobians.

State x = [px, py, theta, v], control u = [omega, a], continuous model
xdot = [v cos(theta), v sin(theta), omega, a]. With u held over dt the step has a closed form;
below |omega| < SMALL_OMEGA the closed form loses digits to cancellation, so its Taylor series
in omega (SERIES_TERMS terms) takes over. The series keeps d(p)/d(omega) nonzero (unlike a
straight-line limit) and matches the closed form to ~1e-14 at the switch.
"""

from __future__ import annotations

import math

import numpy as np

SMALL_OMEGA = 0.05
SERIES_TERMS = 6


def _series(v, a, om, th, dt):
    """Taylor series in omega of the displacement and of its derivatives.

    dp = sum_k omega^k / k! * I_k * [cos, sin](theta + k pi/2), with
    I_k = integral_0^dt (v + a s) s^k ds. Returns (px, py) pairs for the displacement and
    its derivatives with respect to omega, v and a.
    """
    z = np.zeros(np.shape(th))
    px, py, wx, wy, vx, vy, ax, ay = z, z, z, z, z, z, z, z
    fact = 1.0
    om_k = np.ones(np.shape(th))         # omega^k
    om_km1 = np.zeros(np.shape(th))      # omega^(k-1), 0 for k = 0
    for k in range(SERIES_TERMS):
        if k:
            fact *= k
        c, s = np.cos(th + k * math.pi / 2), np.sin(th + k * math.pi / 2)
        mv, ma = dt**(k + 1) / (k + 1), dt**(k + 2) / (k + 2)
        moment = v * mv + a * ma
        f0 = om_k / fact
        px, py = px + f0 * moment * c, py + f0 * moment * s
        vx, vy = vx + f0 * mv * c, vy + f0 * mv * s
        ax, ay = ax + f0 * ma * c, ay + f0 * ma * s
        if k:
            f1 = om_km1 / (fact / k) * moment
            wx, wy = wx + f1 * c, wy + f1 * s
        om_km1 = om_k
        om_k = om_k * om
    return (px, py), (wx, wy), (vx, vy), (ax, ay)


def step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Exact ZOH step; x (..., 4), u (..., 2) -> (..., 4)."""
    return linearize(x, u, dt)[0]


def linearize(x: np.ndarray, u: np.ndarray, dt: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (f(x, u), A = df/dx, B = df/du) vectorised over leading axes."""
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    x = np.broadcast_to(x, lead + (4,)).reshape(-1, 4)
    u = np.broadcast_to(u, lead + (2,)).reshape(-1, 2)
    th, v = x[:, 2], x[:, 3]
    om, a = u[:, 0], u[:, 1]
    s0, c0 = np.sin(th), np.cos(th)
    th1 = th + om * dt
    v1 = v + a * dt
    s1, c1 = np.sin(th1), np.cos(th1)

    small = np.abs(om) < SMALL_OMEGA
    w = np.where(small, 1.0, om)     # safe divisor; small entries are overwritten below
    w2, w3 = w * w, w * w * w
    # Closed form.
    npx = w * v1 * s1 + a * c1 - a * c0 - v * w * s0
    npy = -w * v1 * c1 + a * (s1 - s0) + v * w * c0
    dpx, dpy = npx / w2, npy / w2
    dpx_dv, dpy_dv = (s1 - s0) / w, (c0 - c1) / w
    dpx_da = dt * s1 / w + (c1 - c0) / w2
    dpy_da = -dt * c1 / w + (s1 - s0) / w2
    dnpx = v1 * s1 + w * v1 * c1 * dt - a * s1 * dt - v * s0
    dnpy = -v1 * c1 + w * v1 * s1 * dt + a * c1 * dt + v * c0
    dpx_dw = dnpx / w2 - 2 * npx / w3
    dpy_dw = dnpy / w2 - 2 * npy / w3
    if np.any(small):
        idx = np.flatnonzero(small)
        series = _series(v[idx], a[idx], om[idx], th[idx], dt)
        for (ex, ey), (sx, sy) in zip(((dpx, dpy), (dpx_dw, dpy_dw), (dpx_dv, dpy_dv),
                                       (dpx_da, dpy_da)), series):
            ex[idx] = sx
            ey[idx] = sy

    shape = th.shape
    nxt = np.empty(shape + (4,))
    nxt[..., 0] = x[..., 0] + dpx
    nxt[..., 1] = x[..., 1] + dpy
    nxt[..., 2] = th1
    nxt[..., 3] = v1
    A = np.zeros(shape + (4, 4))
    A[..., 0, 0] = 1.0
    A[..., 1, 1] = 1.0
    A[..., 2, 2] = 1.0
    A[..., 3, 3] = 1.0
    A[..., 0, 2] = -dpy          # rotating theta rotates the displacement
    A[..., 1, 2] = dpx
    A[..., 0, 3] = dpx_dv
    A[..., 1, 3] = dpy_dv
    B = np.zeros(shape + (4, 2))
    B[..., 0, 0] = dpx_dw
    B[..., 1, 0] = dpy_dw
    B[..., 2, 0] = dt
    B[..., 0, 1] = dpx_da
    B[..., 1, 1] = dpy_da
    B[..., 3, 1] = dt
    return nxt.reshape(lead + (4,)), A.reshape(lead + (4, 4)), B.reshape(lead + (4, 2))


def step_scalar(x: np.ndarray | list[float], u: np.ndarray | list[float],
                dt: float) -> list[float]:
    """One exact step with scalar math (fast for the sequential rollouts)."""
    px, py, th, v = float(x[0]), float(x[1]), float(x[2]), float(x[3])
    om, a = float(u[0]), float(u[1])
    th1, v1 = th + om * dt, v + a * dt
    s0, c0, s1, c1 = math.sin(th), math.cos(th), math.sin(th1), math.cos(th1)
    if abs(om) < SMALL_OMEGA:
        (sx, sy), _, _, _ = _series(np.array([v]), np.array([a]), np.array([om]),
                                    np.array([th]), dt)
        dpx, dpy = float(sx[0]), float(sy[0])
    else:
        w2 = om * om
        dpx = (om * v1 * s1 + a * c1 - a * c0 - v * om * s0) / w2
        dpy = (-om * v1 * c1 + a * (s1 - s0) + v * om * c0) / w2
    return [px + dpx, py + dpy, th1, v1]


def rollout(x0: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
    """States x_0..x_N from x0 under controls (N, 2) with the exact step."""
    n = len(controls)
    out = np.empty((n + 1, 4))
    x = [float(c) for c in x0]
    out[0] = x
    for t in range(n):
        x = step_scalar(x, controls[t], dt)
        out[t + 1] = x
    return out


def clip_control(u: np.ndarray, omega_max: float, accel_max: float) -> np.ndarray:
    """Clip [omega, a] to the box limits."""
    return np.array([min(max(float(u[0]), -omega_max), omega_max),
                     min(max(float(u[1]), -accel_max), accel_max)])


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi
