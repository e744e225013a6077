"""Parametric double-gyre flow in closed form (docs/design.md, Physics).

psi(x, y, t) = A sin(pi f) sin(pi y),  f = a x^2 + b x,  a = eps sin(omega t),  b = 1 - 2a.

Every function is vectorised over numpy float64 arrays that broadcast against each other, so
one call evaluates N robots (or a whole grid) at once. No finite differences anywhere.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y  # noqa: F401 - re-exported

PI = np.pi


class FlowFields(NamedTuple):
    """Velocity and vorticity sampled at the same points."""

    vx: np.ndarray
    vy: np.ndarray
    vorticity: np.ndarray


def _coefficients(t, eps, omega):
    a = eps * np.sin(omega * t)
    return a, 1.0 - 2.0 * a


def stream_function(x, y, t, A, eps, omega) -> np.ndarray:
    """psi(x, y, t)."""
    a, b = _coefficients(t, eps, omega)
    f = (a * x + b) * x
    return A * np.sin(PI * f) * np.sin(PI * y)


def flow_terms(x, y, a, pa):
    """Shared terms at (x, y) given a = eps sin(omega t) and pa = pi A: (v_x, v_y, sin(pi f),
    cos(pi f), sin(pi y), df/dx). One arithmetic for the env, the integrator and the sensors,
    so a velocity computed for a reading equals the one the integrator uses, bit for bit."""
    b = 1.0 - 2.0 * a
    ax = a * x
    pf = PI * ((ax + b) * x)
    py = PI * y
    sin_f, cos_f = np.sin(pf), np.cos(pf)
    sin_y = np.sin(py)
    dfdx = 2.0 * ax + b
    vx = -pa * sin_f * np.cos(py)
    vy = pa * cos_f * sin_y * dfdx
    return vx, vy, sin_f, cos_f, sin_y, dfdx


def velocity(x, y, t, A, eps, omega) -> tuple[np.ndarray, np.ndarray]:
    """(v_x, v_y) = (-dpsi/dy, dpsi/dx)."""
    a, _ = _coefficients(t, eps, omega)
    vx, vy, *_ = flow_terms(x, y, a, PI * A)
    return vx, vy


def vorticity(x, y, t, A, eps, omega) -> np.ndarray:
    """zeta = dv_y/dx - dv_x/dy, the Laplacian of psi."""
    return fields(x, y, t, A, eps, omega).vorticity


def fields(x, y, t, A, eps, omega) -> FlowFields:
    """Velocity and vorticity together, sharing the trigonometric terms."""
    a, _ = _coefficients(t, eps, omega)
    pa = PI * A
    vx, vy, sin_f, cos_f, sin_y, dfdx = flow_terms(x, y, a, pa)
    zeta = -PI * pa * sin_f * sin_y * (dfdx * dfdx + 1.0) + 2.0 * a * pa * cos_f * sin_y
    return FlowFields(vx, vy, zeta)


class GridFields(NamedTuple):
    """Fields on a regular grid; arrays have shape (ny, nx), row 0 at y = 0."""

    x: np.ndarray
    y: np.ndarray
    stream: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    vorticity: np.ndarray


def sample_grid(t: float, A: float, eps: float, omega: float, nx: int = 201,
                ny: int = 101) -> GridFields:
    """Sample psi, v and zeta on an nx-by-ny grid covering the closed domain (for plots, viz)."""
    if nx < 2 or ny < 2:
        raise ValueError(f'grid needs at least 2 points per axis, got nx={nx}, ny={ny}')
    xs = np.linspace(0.0, DOMAIN_X, nx)
    ys = np.linspace(0.0, DOMAIN_Y, ny)
    x, y = np.meshgrid(xs, ys)
    ff = fields(x, y, t, A, eps, omega)
    return GridFields(x, y, stream_function(x, y, t, A, eps, omega), ff.vx, ff.vy, ff.vorticity)
