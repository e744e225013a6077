"""The flow interface: what the simulator needs of a current or wind field.

A Flow gives velocity and vorticity at N points and times at once (numpy arrays that
broadcast), the rectangle it is defined on, which points are walls (land, missing cells), the
names of the parameter vector an episode draws for it (the double gyre's (A, eps, omega); a
flow from data has none), a characteristic speed (its RMS speed: what "strong" means against
the robot's 0.2 m/s), and an identity: a stable id and a content hash that episode messages,
bags and checkpoints carry, so that a recording or a policy names the flow it came from.

Parameters travel as a sequence of arrays, one per name of param_names (columns, not an
(N, P) matrix: the double gyre's hot path takes them as they are stored), or None.

`advance` moves robots one control step through the flow: classic RK4 (or Euler) with the
flow's velocity at the sub-steps and the command held, then clamped to the domain; a robot
whose step ends on a wall stays where it was (it stops at the coast). `place` maps points of
the task's domain [0, 2] x [0, 1] m (where starts and goals are drawn) onto the flow's own
rectangle, and off walls onto the nearest open point.
"""
from __future__ import annotations

import abc
import hashlib
import json

from typing import Mapping

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y
from gyre_sim import dynamics
from gyre_sim.flow import FlowFields

TASK_DOMAIN = (0.0, DOMAIN_X, 0.0, DOMAIN_Y)

__all__ = ['Flow', 'FlowFields']


class Flow(abc.ABC):
    name: str = 'flow'
    param_names: tuple[str, ...] = ()
    """The per-episode parameter vector (empty: the flow has none)."""
    param_bounds: Mapping[str, tuple[float, float]] = {}
    """The values each parameter may take: a preset's ranges and a pinned value lie inside."""
    param_descriptions: Mapping[str, str] = {}
    """What each parameter is, with its unit (sim_node's parameter descriptions)."""

    @property
    @abc.abstractmethod
    def domain(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres."""

    @property
    @abc.abstractmethod
    def characteristic_speed(self) -> float:
        """RMS speed (m/s) over the domain and time (and the parameter draws)."""

    @abc.abstractmethod
    def fields(self, x, y, t, params=None) -> FlowFields:
        """Velocity and vorticity at points (x, y) and times t (arrays that broadcast);
        params: one array per parameter name (broadcasting with x), None for a flow
        without parameters."""

    def velocity(self, x, y, t, params=None) -> tuple[np.ndarray, np.ndarray]:
        f = self.fields(x, y, t, params)
        return f.vx, f.vy

    def advance(self, x, y, t, ux, uy, params=None, dt: float = 0.1,
                integrator: str = 'rk4',
                flow_now: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Positions after one step of length dt with commands (ux, uy) held (already
        saturated); flow_now, the velocity at (x, y, t) if known, saves one evaluation."""
        def velocity(px, py, pt):
            return self.velocity(px, py, pt, params)
        nx, ny = dynamics.integrate(velocity, x, y, t, ux, uy, dt, integrator, flow_now)
        x0, x1, y0, y1 = self.domain
        nx, ny = np.clip(nx, x0, x1), np.clip(ny, y0, y1)
        blocked = self.is_wall(nx, ny)
        if blocked.any():
            nx, ny = np.where(blocked, x, nx), np.where(blocked, y, ny)
        return nx, ny

    def place(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) points of the task domain mapped onto this flow's domain (the same array
        where the two agree), moved off walls."""
        x0, x1, y0, y1 = self.domain
        if (x0, x1, y0, y1) != TASK_DOMAIN:
            points = np.stack([x0 + points[:, 0] * ((x1 - x0) / DOMAIN_X),
                               y0 + points[:, 1] * ((y1 - y0) / DOMAIN_Y)], axis=1)
        wall = self.is_wall(points[:, 0], points[:, 1])
        if wall.any():
            points = points.copy()
            points[wall] = self.nearest_open(points[wall])
        return points

    def nearest_open(self, points: np.ndarray) -> np.ndarray:
        """The nearest open (non-wall) point to each of points (N, 2); a flow with walls
        implements it."""
        raise NotImplementedError(f'flow {self.name} reports walls but cannot move points '
                                  'off them')

    def strength(self, ranges: Mapping[str, tuple[float, float]]) -> float:
        """The sensor table's normalisation argument under a preset's parameter ranges: the
        scales are pi s for velocity and 2 pi^2 s for vorticity, so by default s is the RMS
        speed over pi (the double gyre: its largest amplitude A)."""
        return self.characteristic_speed / np.pi

    def param_normalisation(self, name: str, low: float, high: float) -> tuple[float, float]:
        """(loc, scale) of an observed parameter drawn from [low, high]: by default its
        middle and half-width."""
        return (low + high) / 2, max((high - low) / 2, 1e-3)

    def period(self, params=None) -> float | None:
        """The flow's period in seconds with these parameters (one value each), if it is
        periodic in time (None: not, or not known)."""
        return None

    def is_wall(self, x, y) -> np.ndarray:
        """True where the point is land or a missing cell (no flow, no robot)."""
        return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape, dtype=bool)

    @abc.abstractmethod
    def describe(self) -> dict:
        """What identifies the flow: its kind and every setting that changes its values
        (computed once: a file's bytes are hashed at the first call)."""

    def __eq__(self, other: object) -> bool:
        """Flows are equal when they are the same kind with the same content (a file's
        bytes): what episode messages and checkpoints compare by hash."""
        return type(other) is type(self) and other.content_hash == self.content_hash

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.content_hash))

    @property
    def flow_id(self) -> str:
        """A stable, readable id: the kind and the source."""
        d = self.describe()
        return f"{d['kind']}:{d.get('source', 'closed form')}"

    @property
    def content_hash(self) -> str:
        """sha256 of describe() (for a file: of its bytes too), 16 hex digits."""
        blob = json.dumps(self.describe(), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def check_params(self, params):
        """params as given (a sequence of one array per parameter name), or a ValueError
        naming the flow and its parameters."""
        if not self.param_names:
            if params is not None and len(params):
                raise ValueError(f'flow {self.name} has no parameters, got {len(params)}')
            return None
        if params is None or len(params) != len(self.param_names):
            got = 'none' if params is None else f'{len(params)} arrays'
            raise ValueError(f'flow {self.name} takes parameters {list(self.param_names)}, '
                             f'got {got}')
        return params

    def check_param(self, name: str, low: float, high: float, what: str) -> None:
        """A ValueError naming `what` (a preset range, a pinned value) unless [low, high] lies
        inside the parameter's bounds."""
        if name not in self.param_names:
            raise ValueError(f'{what}: flow {self.name} has no parameter {name!r} (it has '
                             f'{list(self.param_names) or "none"})')
        lo, hi = self.param_bounds.get(name, (-np.inf, np.inf))
        if low < lo or high > hi:
            value = low if low == high else (low, high)
            raise ValueError(f'{what}: {name} must lie in [{lo:g}, {hi:g}], got {value}')
