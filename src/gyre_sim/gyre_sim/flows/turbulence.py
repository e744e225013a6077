"""Forced two-dimensional turbulence: the paper's "highly chaotic velocity fields".

The incompressible Navier-Stokes equations in vorticity form on a doubly periodic box
[0, Lx) x [0, Ly),

    d(zeta)/dt + u . grad(zeta) = nu lap(zeta) - mu zeta + f,    u = (d psi/dy, -d psi/dx),
    lap(psi) = -zeta,

solved pseudo-spectrally (numpy.fft): derivatives exact in Fourier space, the advection term
computed in physical space and dealiased by the 2/3 rule, time stepped by classic RK4 with an
integrating factor for the viscous term (the diffusion is integrated exactly, so the step is
limited by advection alone: CFL 0.5 by default). f is a steady Kolmogorov-type forcing at
wavenumber k_f (f = F cos(k_f 2 pi y / Ly)), mu a linear drag that removes the energy the
inverse cascade carries to the largest scales. Checked (src/gyre_sim/test/test_turbulence.py)
against the decaying Taylor-Green vortex (exact to 1e-6), for a divergence-free velocity (to
round-off) and for its energy spectrum.

`generate` runs a field to a statistically steady state, records snapshots of the velocity
over a duration, scales them so that their RMS speed relative to the robot's
0.2 m/s is the double gyre's (RMS 0.224 m/s under preset `paper`, 1.12x the robot's top
component speed; the time axis scaled to keep the flow's own dynamics), and writes them as a
CF-convention NetCDF file of eastward_sea_water_velocity / northward_sea_water_velocity over
(time, y, x) in metres and seconds, the format gyre_sim.flows.gridded reads.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from gyre_sim.flows.double_gyre import RMS_SPEED


@dataclasses.dataclass(frozen=True)
class TurbulenceConfig:
    """The simulated box, its physics and its numerics (nondimensional until scaled)."""

    nx: int = 256
    """Grid points along x (ny = nx * Ly / Lx)."""
    lx: float = 2.0
    ly: float = 1.0
    viscosity: float = 2e-4
    drag: float = 0.1
    """Linear drag mu (1/s)."""
    forcing: float = 2.0
    """Amplitude F of the forcing."""
    forcing_wavenumber: int = 4
    """k_f: forcing cycles across Ly."""
    cfl: float = 0.5
    seed: int = 0
    """Seed of the initial small-scale vorticity."""

    def __post_init__(self) -> None:
        ny = self.nx * self.ly / self.lx
        if self.nx < 8 or self.nx % 2 or abs(ny - round(ny)) > 1e-9 or round(ny) % 2:
            raise ValueError(f'nx = {self.nx} must be even, >= 8, with nx * ly / lx even too')
        for name in ('lx', 'ly', 'viscosity', 'cfl'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)}')
        if self.drag < 0 or not 1 <= self.forcing_wavenumber < round(ny) // 3:
            raise ValueError('drag must be >= 0 and the forcing wavenumber inside the '
                             'dealiased band')

    @property
    def ny(self) -> int:
        return round(self.nx * self.ly / self.lx)


class Turbulence:
    """The spectral state zeta_hat (ny, nx // 2 + 1) and its time stepper."""

    def __init__(self, cfg: TurbulenceConfig, zeta: np.ndarray | None = None) -> None:
        self.cfg = cfg
        nx, ny = cfg.nx, cfg.ny
        self.x = np.arange(nx) * cfg.lx / nx
        self.y = np.arange(ny) * cfg.ly / ny
        kx = 2 * np.pi / cfg.lx * np.fft.rfftfreq(nx, 1.0 / nx)
        ky = 2 * np.pi / cfg.ly * np.fft.fftfreq(ny, 1.0 / ny)
        self.kx, self.ky = np.meshgrid(kx, ky)
        self.k2 = self.kx ** 2 + self.ky ** 2
        self.inv_k2 = np.where(self.k2 > 0, 1.0 / np.where(self.k2 > 0, self.k2, 1.0), 0.0)
        # 2/3 rule: modes beyond two thirds of the largest wavenumber on each axis are zeroed
        keep_x = np.abs(np.fft.rfftfreq(nx, 1.0 / nx)) < nx / 3
        keep_y = np.abs(np.fft.fftfreq(ny, 1.0 / ny)) < ny / 3
        self.dealias = np.outer(keep_y, keep_x)
        self.linear = -(cfg.viscosity * self.k2 + cfg.drag)  # exact: the integrating factor
        _, yy = np.meshgrid(self.x, self.y)
        force = cfg.forcing * np.cos(cfg.forcing_wavenumber * 2 * np.pi * yy / cfg.ly)
        self.force_hat = np.fft.rfft2(force) * self.dealias
        if zeta is None:
            rng = np.random.default_rng(cfg.seed)
            zeta = 1e-3 * rng.standard_normal((ny, nx))
        self.zeta_hat = np.fft.rfft2(zeta) * self.dealias
        self.t = 0.0

    # ---------------------------------------------------------------- fields
    def velocity_hat(self, zeta_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        psi_hat = zeta_hat * self.inv_k2
        return 1j * self.ky * psi_hat, -1j * self.kx * psi_hat

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) on the grid (ny, nx)."""
        u_hat, v_hat = self.velocity_hat(self.zeta_hat)
        shape = (self.cfg.ny, self.cfg.nx)
        return np.fft.irfft2(u_hat, shape), np.fft.irfft2(v_hat, shape)

    def vorticity(self) -> np.ndarray:
        return np.fft.irfft2(self.zeta_hat, (self.cfg.ny, self.cfg.nx))

    def divergence(self) -> np.ndarray:
        """du/dx + dv/dy on the grid (zero to round-off: the velocity comes from psi)."""
        u_hat, v_hat = self.velocity_hat(self.zeta_hat)
        return np.fft.irfft2(1j * self.kx * u_hat + 1j * self.ky * v_hat,
                             (self.cfg.ny, self.cfg.nx))

    def spectrum(self) -> tuple[np.ndarray, np.ndarray]:
        """Shell-summed kinetic energy spectrum E(k) (k in units of 2 pi / Ly), whose sum is
        the mean kinetic energy (u^2 + v^2) / 2 of the grid (Parseval)."""
        u_hat, v_hat = self.velocity_hat(self.zeta_hat)
        n = self.cfg.nx * self.cfg.ny
        weight = np.full(self.kx.shape, 2.0)  # rfft: the other half of the spectrum
        weight[:, 0] = 1.0
        if self.cfg.nx % 2 == 0:
            weight[:, -1] = 1.0
        energy = 0.5 * weight * (np.abs(u_hat) ** 2 + np.abs(v_hat) ** 2) / n ** 2
        shell = np.rint(np.sqrt(self.k2) * self.cfg.ly / (2 * np.pi)).astype(int)
        e = np.bincount(shell.ravel(), energy.ravel())
        return np.arange(len(e)), e

    # ---------------------------------------------------------------- time stepping
    def _rhs(self, zeta_hat: np.ndarray) -> np.ndarray:
        """-u . grad(zeta) + f in Fourier space, dealiased."""
        shape = (self.cfg.ny, self.cfg.nx)
        u_hat, v_hat = self.velocity_hat(zeta_hat)
        u, v = np.fft.irfft2(u_hat, shape), np.fft.irfft2(v_hat, shape)
        zx = np.fft.irfft2(1j * self.kx * zeta_hat, shape)
        zy = np.fft.irfft2(1j * self.ky * zeta_hat, shape)
        return (-np.fft.rfft2(u * zx + v * zy) + self.force_hat) * self.dealias

    def stable_dt(self) -> float:
        u, v = self.velocity()
        speed = max(float(np.max(np.abs(u)) / (self.cfg.lx / self.cfg.nx)
                          + np.max(np.abs(v)) / (self.cfg.ly / self.cfg.ny)), 1e-12)
        return self.cfg.cfl / speed

    def step(self, dt: float) -> None:
        """One RK4 step of length dt for v = exp(-L t) zeta_hat (the linear part exact)."""
        e_half = np.exp(self.linear * dt / 2)
        e_full = e_half * e_half
        z = self.zeta_hat
        k1 = self._rhs(z)
        k2 = self._rhs(e_half * (z + dt / 2 * k1))
        k3 = self._rhs(e_half * z + dt / 2 * k2)
        k4 = self._rhs(e_full * z + dt * e_half * k3)
        self.zeta_hat = e_full * z + dt / 6 * (e_full * k1 + 2 * e_half * (k2 + k3) + k4)
        self.t += dt

    def advance(self, duration: float, max_dt: float = 0.05) -> int:
        """Integrate for `duration` seconds with steps within the CFL limit; returns the
        number of steps."""
        steps = 0
        end = self.t + duration
        while self.t < end - 1e-12:
            dt = min(self.stable_dt(), max_dt, end - self.t)
            self.step(dt)
            steps += 1
        return steps


def generate(out: str | pathlib.Path, cfg: TurbulenceConfig, spin_up: float, duration: float,
             frame_dt: float, rms_speed: float = RMS_SPEED) -> dict:
    """Spin a field up for `spin_up` model seconds, then record snapshots of its velocity
    covering `duration` seconds frame_dt apart, scaled to RMS speed `rms_speed` (m/s):
    velocities times s, time divided by s, so the scaled field is the same flow run s times
    faster. s is estimated at the end of the spin-up (to space the snapshots frame_dt apart
    once scaled) and fixed by the record's own RMS speed; the time axis uses the latter, so
    the frames lie about frame_dt apart. Writes a CF NetCDF file (periodic in x and y, the
    attribute gyre_periodic); returns what was written."""
    import xarray as xr  # noqa: PLC0415 - only to write the file
    if not (duration > 0 and frame_dt > 0 and duration >= frame_dt):
        raise ValueError(f'need 0 < frame_dt <= duration, got frame_dt={frame_dt}, '
                         f'duration={duration}')
    sim = Turbulence(cfg)
    spin_steps = sim.advance(spin_up)
    u, v = sim.velocity()
    raw = float(np.sqrt(np.mean(u ** 2 + v ** 2)))
    if not math.isfinite(raw) or raw == 0:
        raise ValueError(f'the field has RMS speed {raw} after the spin-up: nothing to scale')
    every = frame_dt * rms_speed / raw  # model seconds between snapshots
    frames = int(math.ceil(duration / frame_dt)) + 1
    us, vs = [], []
    for k in range(frames):
        if k:
            sim.advance(every)
        u, v = sim.velocity()
        us.append(u)
        vs.append(v)
    u, v = np.stack(us), np.stack(vs)
    scale = rms_speed / float(np.sqrt(np.mean(u ** 2 + v ** 2)))
    time = np.arange(frames) * every / scale
    attrs = {'units': 'm s-1'}
    ds = xr.Dataset(
        {'u': (('time', 'y', 'x'), (u * scale).astype(np.float32),
               {**attrs, 'standard_name': 'eastward_sea_water_velocity'}),
         'v': (('time', 'y', 'x'), (v * scale).astype(np.float32),
               {**attrs, 'standard_name': 'northward_sea_water_velocity'})},
        coords={'time': ('time', time, {'units': 's', 'standard_name': 'time'}),
                'y': ('y', sim.y, {'units': 'm', 'standard_name': 'projection_y_coordinate'}),
                'x': ('x', sim.x, {'units': 'm', 'standard_name': 'projection_x_coordinate'})},
        attrs={'Conventions': 'CF-1.8', 'title': 'gyre: forced 2D turbulence',
               'source': f'gyre_sim.flows.turbulence {dataclasses.asdict(cfg)}',
               'gyre_periodic': 'x y', 'gyre_box': f'{cfg.lx} {cfg.ly}',
               'gyre_rms_speed': rms_speed, 'gyre_scale': scale})
    out = pathlib.Path(out)
    ds.to_netcdf(out)
    return {'path': str(out), 'frames': frames, 'spin_up_steps': spin_steps,
            'scale': scale, 'rms_speed': rms_speed, 'duration_s': float(time[-1]),
            'grid': (cfg.ny, cfg.nx)}
