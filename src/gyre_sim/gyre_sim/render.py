"""Frames of an episode as RGB arrays (numpy, no figure): the vorticity field of the flow at
the current time in a diverging colour map (blue clockwise, red anticlockwise), the target
circle, the trail so far coloured from dark to bright, and the robot. The env's
render_mode='rgb_array' and the colour scale of the rerun views (gyre_sim.viz) use it."""
from __future__ import annotations

import functools

import numpy as np

from gyre_agent.contract.constants import DT, HORIZON
from gyre_sim.reward import DELTA

WIDTH = 400
"""Frame width in pixels (the double gyre's 2 x 1 m domain: 400 x 200, 200 per metre)."""


@functools.lru_cache(maxsize=1)
def _lut() -> np.ndarray:
    from matplotlib import colormaps  # noqa: PLC0415 - matplotlib is slow to import
    return (colormaps['RdBu_r'](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def colourise(values: np.ndarray, limit: float) -> np.ndarray:
    """Map values in [-limit, limit] to RGB uint8 with a diverging map (blue < 0 < red)."""
    idx = np.clip((values / limit + 1.0) * 127.5, 0, 255).astype(np.int64)
    return _lut()[idx]


@functools.lru_cache(maxsize=64)
def vorticity_limit(flow, params: tuple[float, ...] | None = None,
                    duration: float = HORIZON * DT) -> float:
    """Colour-scale bound of a flow (a gyre_sim.flows.Flow) with an episode's parameters:
    the largest |zeta| on a 61 x 31 grid over its domain at 9 times over one period of the
    flow (one of `duration` s if it has none)."""
    x0, x1, y0, y1 = flow.domain
    gx, gy = np.meshgrid(np.linspace(x0, x1, 61), np.linspace(y0, y1, 31))
    p = None if params is None else [np.float64(v) for v in params]
    span = flow.period(p) or duration
    return float(max(np.nanmax(np.abs(flow.fields(gx, gy, t, p).vorticity))
                     for t in np.linspace(0, span, 9)) or 1.0)


def frame_shape(flow) -> tuple[int, int]:
    """(height, width) in pixels of a frame of the flow's domain: 400 wide."""
    x0, x1, y0, y1 = flow.domain
    return max(2, round(WIDTH * (y1 - y0) / (x1 - x0))), WIDTH


def _pixel(p: np.ndarray, domain, shape) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of positions (N, 2) in m (row 0 at the top: y up)."""
    x0, x1, y0, y1 = domain
    h, w = shape
    col = np.clip(((p[:, 0] - x0) * (w / (x1 - x0))).astype(int), 0, w - 1)
    row = np.clip(h - 1 - ((p[:, 1] - y0) * (h / (y1 - y0))).astype(int), 0, h - 1)
    return row, col


def _disk(img: np.ndarray, centre: np.ndarray, radius: float, colour, domain,
          ring: bool = False):
    h, w, _ = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r, c = _pixel(centre[None], domain, (h, w))
    d = np.hypot(yy - r[0], xx - c[0])
    mask = (np.abs(d - radius) < 1.0) if ring else (d <= radius)
    img[mask] = colour


def frame(flow, t: float, params, goal: np.ndarray, trail: np.ndarray) -> np.ndarray:
    """(height, width, 3) uint8 frame of the flow (a gyre_sim.flows.Flow; the double gyre:
    200 x 400) at time t with the episode's parameters (a sequence, or None): field, target
    circle, trail (N, 2), robot."""
    domain = flow.domain
    x0, x1, y0, y1 = domain
    ny, nx = frame_shape(flow)
    scale = nx / (x1 - x0)  # pixels per metre
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx // 2), np.linspace(y0, y1, ny // 2))
    p = None if params is None or not len(params) else tuple(map(float, params))
    zeta = flow.fields(gx, gy, t, None if p is None else [np.float64(v) for v in p]).vorticity
    field = colourise(np.nan_to_num(zeta), vorticity_limit(flow, p))[::-1]  # row 0 at the top
    img = np.ascontiguousarray(np.repeat(np.repeat(field, 2, axis=0), 2, axis=1))
    img = np.pad(img, ((0, max(0, ny - img.shape[0])), (0, max(0, nx - img.shape[1])), (0, 0)),
                 mode='edge')[:ny, :nx]
    _disk(img, goal, DELTA * scale, (0, 0, 0), domain, ring=True)
    _disk(img, goal, 3, (0, 0, 0), domain)
    if len(trail) > 1:
        seg = [np.linspace(a, b, max(2, int(np.hypot(*(b - a)) * scale) + 1))
               for a, b in zip(trail[:-1], trail[1:])]
        shade = np.concatenate([np.full(len(s), i / max(len(seg) - 1, 1))
                                for i, s in enumerate(seg)])
        r, c = _pixel(np.concatenate(seg), domain, (ny, nx))
        img[r, c] = (np.stack([0.2 + 0.8 * shade, 0.8 + 0.2 * shade, 0.2 + 0.8 * shade], 1)
                     * 255).astype(np.uint8)
    if len(trail):
        _disk(img, trail[-1], 5, (0, 0, 0), domain)
        _disk(img, trail[-1], 3.5, (255, 221, 0), domain)
    return img
