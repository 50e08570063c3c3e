"""The exact ZOH unicycle step and its Jacobians."""

from legible_nav.core import dynamics
import numpy as np
import pytest
from scipy.integrate import solve_ivp


DT = 0.1


def integrate(x, u, dt=DT):
    def f(_t, z):
        return [z[3] * np.cos(z[2]), z[3] * np.sin(z[2]), u[0], u[1]]
    return solve_ivp(f, (0, dt), x, rtol=1e-13, atol=1e-13).y[:, -1]


@pytest.mark.parametrize('omega', [-1.0, -0.3, -0.05, -1e-3, 0.0, 1e-7, 0.049999, 0.050001,
                                   0.7, 1.0])
@pytest.mark.parametrize('accel', [-1.5, 0.0, 0.9])
def test_step_matches_ode_integration(omega, accel):
    x = np.array([0.4, -1.2, 2.5, 1.1])
    u = np.array([omega, accel])
    exact = integrate(x, u)
    assert np.max(np.abs(dynamics.step(x, u, DT) - exact)) <= 1e-9
    assert np.max(np.abs(np.array(dynamics.step_scalar(x, u, DT)) - exact)) <= 1e-9


def test_step_is_continuous_across_the_small_omega_switch():
    x = np.array([0.0, 0.0, 0.3, 1.4])
    sw = dynamics.SMALL_OMEGA
    below = dynamics.linearize(x, np.array([sw * (1 - 1e-9), 0.5]), DT)
    above = dynamics.linearize(x, np.array([sw * (1 + 1e-9), 0.5]), DT)
    for lo, hi in zip(below, above):
        assert np.max(np.abs(lo - hi)) < 1e-9


def test_position_depends_on_omega_at_zero_omega():
    _, _, b = dynamics.linearize(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(2), DT)
    assert abs(b[1, 0]) > 1e-3      # turning left moves the robot left: d(py)/d(omega) > 0


@pytest.mark.parametrize('seed', range(5))
def test_jacobians_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    xs = np.column_stack([rng.uniform(-5, 5, 25), rng.uniform(-5, 5, 25),
                          rng.uniform(-7, 7, 25), rng.uniform(-0.5, 2.0, 25)])
    us = np.column_stack([rng.choice([0.0, 1e-4, 0.03, 0.4, -1.0], 25),
                          rng.uniform(-1.5, 1.5, 25)])
    _, a_mat, b_mat = dynamics.linearize(xs, us, DT)
    eps = 1e-6
    for i in range(4):
        d = np.zeros(4)
        d[i] = eps
        fd = (dynamics.step(xs + d, us, DT) - dynamics.step(xs - d, us, DT)) / (2 * eps)
        assert np.max(np.abs(a_mat[:, :, i] - fd)) < 1e-6
    for k in range(2):
        d = np.zeros(2)
        d[k] = eps
        fd = (dynamics.step(xs, us + d, DT) - dynamics.step(xs, us - d, DT)) / (2 * eps)
        # a central difference straddling the series switch is still accurate to ~1e-7
        assert np.max(np.abs(b_mat[:, :, k] - fd)) < 1e-6


def test_rollout_agrees_with_vectorised_step():
    rng = np.random.default_rng(3)
    controls = np.column_stack([rng.uniform(-1, 1, 25), rng.uniform(-1.5, 1.5, 25)])
    states = dynamics.rollout(np.array([1.0, 2.0, 0.5, 0.3]), controls, DT)
    again = dynamics.step(states[:-1], controls, DT)
    assert np.max(np.abs(states[1:] - again)) < 1e-12


def test_wrap_angle_range():
    a = dynamics.wrap_angle(np.array([-7.0, -np.pi, 0.0, np.pi, 9.0]))
    assert np.all(a >= -np.pi) and np.all(a < np.pi)
    assert np.allclose(np.cos(a), np.cos([-7.0, -np.pi, 0.0, np.pi, 9.0]))


@pytest.mark.parametrize('omega_scale', [0.5, 4.0])     # series range only; with large |omega dt|
def test_mixed_linearisation_equals_the_mixed_parts(omega_scale):
    rng = np.random.default_rng(3)
    n = 40
    th, v = rng.uniform(-4, 4, n), rng.uniform(-0.5, 1.5, n)
    om, a = rng.uniform(-omega_scale, omega_scale, n), rng.uniform(-1.5, 1.5, n)
    mix = rng.normal(size=(9, 4)) + 1j * rng.normal(size=(9, 4))
    op = dynamics.LinearizationOperator(mix, 0.1)
    expected = (mix @ dynamics.linearize_parts(th, v, om, a, 0.1)).T
    got = dynamics.linearize_mixed(th, v, om, a, op)
    assert got.shape == (n, 9)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13 * np.abs(expected).max())
