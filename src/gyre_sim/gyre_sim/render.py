"""Frames of an episode as RGB arrays (numpy, no figure): the vorticity field of the flow at
the current time in a diverging colour map (blue clockwise, red anticlockwise), the target
circle, the trail so far coloured from dark to bright, and the robot. The env's
render_mode='rgb_array' and the colour scale of the rerun views (gyre_sim.viz) use it."""
from __future__ import annotations

import functools

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y
from gyre_sim.flow import sample_grid
from gyre_sim.reward import DELTA

PIXELS_PER_M = 200
"""Frame resolution: 400 x 200 pixels for the 2 x 1 m domain."""


@functools.lru_cache(maxsize=1)
def _lut() -> np.ndarray:
    from matplotlib import colormaps  # noqa: PLC0415 - matplotlib is slow to import
    return (colormaps['RdBu_r'](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def colourise(values: np.ndarray, limit: float) -> np.ndarray:
    """Map values in [-limit, limit] to RGB uint8 with a diverging map (blue < 0 < red)."""
    idx = np.clip((values / limit + 1.0) * 127.5, 0, 255).astype(np.int64)
    return _lut()[idx]


@functools.lru_cache(maxsize=64)
def vorticity_limit(A: float, eps: float, omega: float) -> float:
    """Colour-scale bound: the largest |zeta| over the domain and one flow period."""
    period = 2 * np.pi / omega if omega > 0 else 1.0
    return float(max(np.abs(sample_grid(t, A, eps, omega, 61, 31).vorticity).max()
                     for t in np.linspace(0, period, 9)) or 1.0)


def flow_vorticity_limit(flow, duration: float) -> float:
    """Colour-scale bound of a flow without parameters (a gyre_sim.flows.Flow): the largest
    |zeta| on a 61 x 31 grid over its domain at 9 times over `duration` seconds."""
    x0, x1, y0, y1 = flow.domain
    gx, gy = np.meshgrid(np.linspace(x0, x1, 61), np.linspace(y0, y1, 31))
    return float(max(np.nanmax(np.abs(flow.fields(gx, gy, t).vorticity))
                     for t in np.linspace(0, duration, 9)) or 1.0)


def _pixel(p: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of positions (N, 2) in m (row 0 at the top: y up)."""
    col = np.clip((p[:, 0] * PIXELS_PER_M).astype(int), 0, int(DOMAIN_X * PIXELS_PER_M) - 1)
    row = np.clip(height - 1 - (p[:, 1] * PIXELS_PER_M).astype(int), 0, height - 1)
    return row, col


def _disk(img: np.ndarray, centre: np.ndarray, radius: float, colour, ring: bool = False):
    h, w, _ = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r, c = _pixel(centre[None], h)
    d = np.hypot(yy - r[0], xx - c[0])
    mask = (np.abs(d - radius) < 1.0) if ring else (d <= radius)
    img[mask] = colour


def frame(t: float, A: float, eps: float, omega: float, goal: np.ndarray,
          trail: np.ndarray) -> np.ndarray:
    """(200, 400, 3) uint8 frame at time t: field, target circle, trail (N, 2), robot."""
    nx, ny = int(DOMAIN_X * PIXELS_PER_M), int(DOMAIN_Y * PIXELS_PER_M)
    g = sample_grid(t, A, eps, omega, nx // 2, ny // 2)
    field = colourise(g.vorticity, vorticity_limit(A, eps, omega))[::-1]  # row 0 at the top
    img = np.ascontiguousarray(np.repeat(np.repeat(field, 2, axis=0), 2, axis=1))
    _disk(img, goal, DELTA * PIXELS_PER_M, (0, 0, 0), ring=True)
    _disk(img, goal, 3, (0, 0, 0))
    if len(trail) > 1:
        seg = [np.linspace(a, b, max(2, int(np.hypot(*(b - a)) * PIXELS_PER_M) + 1))
               for a, b in zip(trail[:-1], trail[1:])]
        shade = np.concatenate([np.full(len(s), i / max(len(seg) - 1, 1))
                                for i, s in enumerate(seg)])
        r, c = _pixel(np.concatenate(seg), ny)
        img[r, c] = (np.stack([0.2 + 0.8 * shade, 0.8 + 0.2 * shade, 0.2 + 0.8 * shade], 1)
                     * 255).astype(np.uint8)
    if len(trail):
        _disk(img, trail[-1], 5, (0, 0, 0))
        _disk(img, trail[-1], 3.5, (255, 221, 0))
    return img
