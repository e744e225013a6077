import numpy as np
import pytest

from gyre_sim import dynamics, flow
from gyre_sim.flows import double_gyre


def reference_step(x, y, t, ux, uy, A, eps, omega, dt, substeps=4000):
    """Very fine RK4 of the same held-command step, without clamping (interior points)."""
    h = dt / substeps

    def rhs(px, py, tt):
        vx, vy = flow.velocity(px, py, tt, A, eps, omega)
        return vx + ux, vy + uy

    for i in range(substeps):
        tt = t + i * h
        k1 = rhs(x, y, tt)
        k2 = rhs(x + h / 2 * k1[0], y + h / 2 * k1[1], tt + h / 2)
        k3 = rhs(x + h / 2 * k2[0], y + h / 2 * k2[1], tt + h / 2)
        k4 = rhs(x + h * k3[0], y + h * k3[1], tt + h)
        x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        y = y + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return x, y


def interior_batch(n, A_hi, seed):
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0.3, 1.7, n), rng.uniform(0.3, 0.7, n)
    t = rng.uniform(0, 79.9, n)
    u = rng.uniform(-0.2, 0.2, (n, 2))
    A = rng.uniform(0.0, A_hi, n)
    eps = rng.uniform(0, 0.5, n)
    omega = rng.uniform(0.5, 2 * np.pi / 3, n)
    return x, y, t, u, A, eps, omega


def test_rk4_step_equals_textbook_rk4_of_the_same_step():
    # One substep of the fine reference is the textbook RK4 written from flow.velocity.
    x, y, t, u, A, eps, omega = interior_batch(256, 0.5, seed=0)
    nx, ny = double_gyre.advance(x, y, t, u[:, 0], u[:, 1], A, eps, omega)
    rx, ry = reference_step(x, y, t, u[:, 0], u[:, 1], A, eps, omega, dynamics.DT, substeps=1)
    assert np.max(np.abs(nx - rx)) < 1e-13 and np.max(np.abs(ny - ry)) < 1e-13


def test_rk4_converges_to_fine_reference_at_fourth_order():
    # Against the converged solution of the same held-command step, classic RK4's local error
    # is O(dt^5): about 3e-7 m at dt = 0.1 in the paper preset, below 1e-9 from dt = 0.025.
    x, y, t, u, _, eps, omega = interior_batch(64, 0.1, seed=1)
    A = np.full(64, 0.1)
    errs = {}
    for dt in (0.1, 0.05, 0.025):
        nx, ny = double_gyre.advance(x, y, t, u[:, 0], u[:, 1], A, eps, omega, dt=dt)
        rx, ry = reference_step(x, y, t, u[:, 0], u[:, 1], A, eps, omega, dt)
        errs[dt] = np.max(np.hypot(nx - rx, ny - ry))
    assert errs[0.1] < 1e-6
    assert errs[0.025] < 1e-9
    assert errs[0.1] / errs[0.05] > 20 and errs[0.05] / errs[0.025] > 20


def test_fine_reference_is_converged():
    x, y, t, u, A, eps, omega = interior_batch(16, 0.5, seed=2)
    a = reference_step(x, y, t, u[:, 0], u[:, 1], A, eps, omega, 0.1, substeps=2000)
    b = reference_step(x, y, t, u[:, 0], u[:, 1], A, eps, omega, 0.1, substeps=4000)
    assert np.max(np.abs(np.subtract(a, b))) < 1e-12


def test_euler_step():
    x, y, t, u, A, eps, omega = interior_batch(16, 0.5, seed=2)
    nx, ny = double_gyre.advance(x, y, t, u[:, 0], u[:, 1], A, eps, omega, integrator='euler')
    vx, vy = flow.velocity(x, y, t, A, eps, omega)
    np.testing.assert_allclose(nx, np.clip(x + 0.1 * (vx + u[:, 0]), 0, 2), rtol=1e-15)
    np.testing.assert_allclose(ny, np.clip(y + 0.1 * (vy + u[:, 1]), 0, 1), rtol=1e-15)
    with pytest.raises(ValueError, match='integrator'):
        double_gyre.advance(x, y, t, u[:, 0], u[:, 1], A, eps, omega, integrator='rk45')


def test_at_rest_without_flow_and_command():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 2, 100), rng.uniform(0, 1, 100)
    z = np.zeros(100)
    for integrator in dynamics.INTEGRATORS:
        px, py = x, y
        for k in range(50):
            px, py = double_gyre.advance(px, py, k * 0.1, z, z, z, rng.uniform(0, .5, 100),
                                   rng.uniform(.5, 2, 100), integrator=integrator)
        assert np.array_equal(px, x) and np.array_equal(py, y)


def test_saturation_and_clamping_hold_for_any_input():
    rng = np.random.default_rng(4)
    u = rng.normal(0, 100, (10000, 2))
    s = dynamics.saturate(u)
    assert s.min() >= -0.2 and s.max() <= 0.2
    inside = np.abs(u) <= 0.2
    assert np.array_equal(s[inside], u[inside])
    x, y = rng.uniform(-0.1, 2.1, 10000), rng.uniform(-0.1, 1.1, 10000)
    A = rng.uniform(0, 5, 10000)
    nx, ny = double_gyre.advance(x, y, rng.uniform(0, 80, 10000), s[:, 0], s[:, 1], A,
                           rng.uniform(0, .5, 10000), rng.uniform(.5, 2, 10000))
    assert nx.min() >= 0 and nx.max() <= 2 and ny.min() >= 0 and ny.max() <= 1
