import numpy as np
import pytest

from gyre_sim import flow


def random_points(n=200, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 2, n)
    y = rng.uniform(0, 1, n)
    t = rng.uniform(0, 80, n)
    A = rng.uniform(0.0, 0.5, n)
    eps = rng.uniform(0, 0.5, n)
    omega = rng.uniform(0.5, 2 * np.pi / 3, n)
    return x, y, t, A, eps, omega


def test_velocity_is_curl_of_stream_function():
    x, y, t, A, eps, omega = random_points()
    h = 1e-6
    psi = flow.stream_function
    dpsi_dy = (psi(x, y + h, t, A, eps, omega) - psi(x, y - h, t, A, eps, omega)) / (2 * h)
    dpsi_dx = (psi(x + h, y, t, A, eps, omega) - psi(x - h, y, t, A, eps, omega)) / (2 * h)
    vx, vy = flow.velocity(x, y, t, A, eps, omega)
    np.testing.assert_allclose(vx, -dpsi_dy, atol=1e-8, rtol=0)
    np.testing.assert_allclose(vy, dpsi_dx, atol=1e-8, rtol=0)


def test_vorticity_is_curl_of_velocity_and_laplacian_of_psi():
    x, y, t, A, eps, omega = random_points(seed=1)
    h = 1e-6
    v = flow.velocity
    dvy_dx = (v(x + h, y, t, A, eps, omega)[1] - v(x - h, y, t, A, eps, omega)[1]) / (2 * h)
    dvx_dy = (v(x, y + h, t, A, eps, omega)[0] - v(x, y - h, t, A, eps, omega)[0]) / (2 * h)
    zeta = flow.vorticity(x, y, t, A, eps, omega)
    np.testing.assert_allclose(zeta, dvy_dx - dvx_dy, atol=1e-7, rtol=0)
    h = 1e-4
    psi = lambda xx, yy: flow.stream_function(xx, yy, t, A, eps, omega)  # noqa: E731
    lap = (psi(x + h, y) + psi(x - h, y) + psi(x, y + h) + psi(x, y - h) - 4 * psi(x, y)) / h**2
    np.testing.assert_allclose(zeta, lap, atol=1e-6, rtol=0)


def test_fields_agree_with_separate_functions():
    x, y, t, A, eps, omega = random_points(seed=2)
    ff = flow.fields(x, y, t, A, eps, omega)
    vx, vy = flow.velocity(x, y, t, A, eps, omega)
    np.testing.assert_allclose(ff.vx, vx, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(ff.vy, vy, rtol=1e-15, atol=1e-15)


def test_no_flow_through_walls():
    rng = np.random.default_rng(3)
    n = 500
    t, A = rng.uniform(0, 80, n), rng.uniform(0, 0.5, n)
    eps, omega = rng.uniform(0, 0.5, n), rng.uniform(0.5, 2.1, n)
    s = rng.uniform(0, 1, n)
    for wall_x in (0.0, 2.0):
        vx, _ = flow.velocity(np.full(n, wall_x), s, t, A, eps, omega)
        assert np.max(np.abs(vx)) < 1e-12
    for wall_y in (0.0, 1.0):
        _, vy = flow.velocity(2 * s, np.full(n, wall_y), t, A, eps, omega)
        assert np.max(np.abs(vy)) < 1e-12


def test_steady_gyre_values():
    # eps = 0: psi = A sin(pi x) sin(pi y); centre of the left gyre turns clockwise.
    vx, vy = flow.velocity(0.5, 0.0 + 1e-9, 0.0, 0.1, 0.0, 1.0)
    assert vx == pytest.approx(-np.pi * 0.1 * np.sin(np.pi * 0.5), rel=1e-9)
    zeta = flow.vorticity(0.5, 0.5, 3.0, 0.1, 0.0, 1.0)
    assert zeta == pytest.approx(-2 * np.pi**2 * 0.1, rel=1e-12)


def test_sample_grid_shapes_and_bounds():
    g = flow.sample_grid(1.0, 0.1, 0.25, 1.0, nx=41, ny=21)
    assert g.vorticity.shape == (21, 41)
    assert g.x[0, 0] == 0.0 and g.x[0, -1] == 2.0 and g.y[-1, 0] == 1.0
    np.testing.assert_allclose(g.vorticity, flow.vorticity(g.x, g.y, 1.0, 0.1, 0.25, 1.0))
    with pytest.raises(ValueError, match='nx=1'):
        flow.sample_grid(0.0, 0.1, 0.1, 1.0, nx=1)
