"""The turbulence generator against exact solutions: the decaying Taylor-Green vortex, a
divergence-free velocity, and its energy spectrum."""
import math

import numpy as np
import pytest

from gyre_sim.flows.turbulence import Turbulence, TurbulenceConfig, generate


def taylor_green(n: int, viscosity: float) -> Turbulence:
    cfg = TurbulenceConfig(nx=n, lx=2 * math.pi, ly=2 * math.pi, viscosity=viscosity,
                           drag=0.0, forcing=0.0)
    x = np.arange(n) * 2 * math.pi / n
    xx, yy = np.meshgrid(x, x)
    return Turbulence(cfg, zeta=2 * np.sin(xx) * np.sin(yy))


def test_the_decaying_taylor_green_vortex_is_exact():
    sim = taylor_green(32, viscosity=0.05)
    sim.advance(2.0, max_dt=0.1)
    x = sim.x
    xx, yy = np.meshgrid(x, x)
    decay = math.exp(-2 * 0.05 * sim.t)
    assert np.max(np.abs(sim.vorticity() - 2 * np.sin(xx) * np.sin(yy) * decay)) < 1e-6
    u, v = sim.velocity()
    assert np.max(np.abs(u - np.sin(xx) * np.cos(yy) * decay)) < 1e-6
    assert np.max(np.abs(v + np.cos(xx) * np.sin(yy) * decay)) < 1e-6


def test_forced_turbulence_is_divergence_free_and_its_spectrum_adds_up():
    sim = Turbulence(TurbulenceConfig(nx=64, seed=3))
    sim.advance(20.0)
    u, v = sim.velocity()
    speed = float(np.sqrt(np.mean(u ** 2 + v ** 2)))
    assert speed > 0.1  # the forcing drives a flow
    assert np.max(np.abs(sim.divergence())) < 1e-10 * max(speed, 1.0) * 64
    k, e = sim.spectrum()
    assert math.isclose(e.sum(), 0.5 * float(np.mean(u ** 2 + v ** 2)), rel_tol=1e-9)
    assert not np.any(sim.zeta_hat[~sim.dealias])  # nothing beyond the 2/3 dealiasing cut
    cut = sim.cfg.ny / 3
    kf = sim.cfg.forcing_wavenumber
    band = (k > kf + 1) & (k < cut - 2)
    slope = np.polyfit(np.log(k[band]), np.log(e[band] + 1e-300), 1)[0]
    assert slope < -2.5, slope  # the enstrophy cascade beyond k_f: steeper than k^-3 + 0.5


def test_generate_writes_a_cf_field_at_the_double_gyres_rms_speed(tmp_path):
    xr = pytest.importorskip('xarray')
    info = generate(tmp_path / 't.nc', TurbulenceConfig(nx=32), spin_up=5.0, duration=1.5,
                    frame_dt=0.5)
    ds = xr.open_dataset(tmp_path / 't.nc')
    assert ds['u'].attrs['standard_name'] == 'eastward_sea_water_velocity'
    assert ds['u'].dims == ('time', 'y', 'x') and ds['u'].shape == (4, 16, 32)
    rms = float(np.sqrt((ds['u'] ** 2 + ds['v'] ** 2).mean()))
    assert abs(rms - 0.2236) < 1e-3 and info['frames'] == 4
    assert ds['x'].attrs['units'] == 'm' and float(ds['x'][-1]) < 2.0
    assert abs(float(ds['time'][1]) - 0.5) < 0.1  # about frame_dt apart, once scaled
    from gyre_sim.flows.gridded import GriddedFlow
    g = GriddedFlow(tmp_path / 't.nc')  # periodic in x and y: the box is the task's domain
    assert g.domain == (0.0, 2.0, 0.0, 1.0)
    edge = g.fields(np.array([0.0, 2.0]), np.array([0.3, 0.3]), np.array([0.2, 0.2]))
    assert edge.vx[0] == edge.vx[1] and edge.vy[0] == edge.vy[1]
