"""Observation vectors of the paper's five agents (DESIGN.md, Observations).

One implementation, used by the gymnasium env, the policy node and the bag dataset builder:
an ObservationBuilder keeps the sensing memory of N robots and turns raw readings (t,
position, goal, flow velocity, vorticity, A, eps, omega) into (N, dim) float64 vectors in the
paper's layout. Values are raw SI; any normalisation lives inside the policy.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

KINDS = ('naive', 'velocity', 'vorticity', 'velocity_history', 'vorticity_history')
PARAM_NAMES = {'eps': ('eps', 'omega'), 'A': ('A', 'omega')}


@dataclasses.dataclass(frozen=True)
class ObservationSpec:
    """What an agent senses: kind, memory M (history kinds only) and the global parameters."""

    kind: str = 'velocity_history'
    memory: int = 10
    with_params: bool = False
    varied: str = 'eps'
    """Which amplitude with_params appends beside omega: 'eps' (preset paper) or 'A'."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'unknown observation kind {self.kind!r}; choose one of {KINDS}')
        if isinstance(self.memory, bool) or not isinstance(self.memory, (int, np.integer)):
            raise ValueError(f'memory M must be an integer, got {self.memory!r}')
        if self.memory < 1:
            raise ValueError(f'memory M must be >= 1, got {self.memory}')
        if self.varied not in PARAM_NAMES:
            raise ValueError(f"varied must be 'eps' or 'A', got {self.varied!r}")
        if not self.is_history:
            # Memory has no meaning for the memoryless kinds; normalise it so specs compare.
            object.__setattr__(self, 'memory', 1)
        object.__setattr__(self, 'memory', int(self.memory))
        object.__setattr__(self, 'with_params', bool(self.with_params))

    @property
    def is_history(self) -> bool:
        return self.kind.endswith('_history')

    @property
    def channels(self) -> int:
        """Flow values per reading kept in memory: 2 for velocity, 1 for vorticity, 0 naive."""
        return {'naive': 0, 'velocity': 2, 'velocity_history': 2}.get(self.kind, 1)

    @property
    def dim(self) -> int:
        base = 3 if self.kind == 'naive' else 2 + self.channels * self.memory
        return base + (2 if self.with_params else 0)

    @property
    def needs(self) -> frozenset[str]:
        """Sensor streams the agent reads beyond pose and goal."""
        need = set()
        if self.channels == 2:
            need.add('velocity')
        elif self.channels == 1:
            need.add('vorticity')
        if self.with_params:
            need.add('params')
        return frozenset(need)

    def feature_names(self) -> list[str]:
        names = ['t', 'd_x', 'd_y'] if self.kind == 'naive' else ['d_x', 'd_y']
        for lag in range(self.memory if self.channels else 0):
            suffix = '[t]' if lag == 0 else f'[t-{lag}]'
            if self.channels == 2:
                names += [f'v_x{suffix}', f'v_y{suffix}']
            else:
                names.append(f'zeta{suffix}')
        if self.with_params:
            names += list(PARAM_NAMES[self.varied])
        return names

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> 'ObservationSpec':
        return ObservationSpec(**{f.name: d[f.name] for f in dataclasses.fields(ObservationSpec)
                                  if f.name in d})


class Readings(NamedTuple):
    """Raw readings of N robots at one time: t (N,) [s], position and goal (N, 2) [m],
    flow velocity (N, 2) [m/s], vorticity (N,) [1/s], A, eps, omega (N,)."""

    t: np.ndarray
    position: np.ndarray
    goal: np.ndarray
    velocity: np.ndarray
    vorticity: np.ndarray
    A: np.ndarray
    eps: np.ndarray
    omega: np.ndarray


class ObservationBuilder:
    """Incremental observations for N robots that step together.

    History is kept in a ring of 2M slots written twice, so the newest-first window
    [p, p + M) is always one contiguous slice: no per-step shifting of the whole memory.
    """

    def __init__(self, spec: ObservationSpec, n: int = 1) -> None:
        if n < 1:
            raise ValueError(f'need n >= 1 robots, got {n}')
        self.spec = spec
        self.n = n
        m, c = spec.memory, spec.channels
        self._ring = np.zeros((n, 2 * m, c))
        self._p = 0
        self._started = np.zeros(n, dtype=bool)

    def _flow(self, r: Readings) -> np.ndarray:
        if self.spec.channels == 2:
            return np.asarray(r.velocity, dtype=np.float64).reshape(self.n, 2)
        return np.asarray(r.vorticity, dtype=np.float64).reshape(self.n, 1)

    def reset(self, readings: Readings, mask: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes (all robots, or those in mask) from their first readings: the
        memory is padded with that reading. Returns the observations of all N robots."""
        mask = np.ones(self.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if self.spec.channels:
            self._ring[mask] = self._flow(readings)[mask, None, :]
        self._started |= mask
        return self.observe(readings)

    def push(self, readings: Readings) -> np.ndarray:
        """Append the next readings of all N robots; returns their observations."""
        if not self._started.all():
            raise RuntimeError('push() before reset() for some robots')
        if self.spec.channels:
            m = self.spec.memory
            self._p = (self._p - 1) % m
            flow = self._flow(readings)
            self._ring[:, self._p] = flow
            self._ring[:, self._p + m] = flow
        return self.observe(readings)

    def observe(self, r: Readings) -> np.ndarray:
        """Observation vectors (N, dim) of the current memory and readings r."""
        m = self.spec.memory
        window = self._ring[:, self._p:self._p + m] if self.spec.channels else None
        return _layout(self.spec, r, window)


def episode_observations(spec: ObservationSpec, readings: Readings) -> np.ndarray:
    """Observations (T, dim) of one robot's readings stacked over an episode's T steps: what
    an ObservationBuilder reset at the first reading and pushed each later one returns, in
    one vectorised pass (the bag dataset builder)."""
    window = None
    if spec.channels:
        n = len(readings.t)
        flow = (np.asarray(readings.velocity, dtype=np.float64).reshape(n, 2)
                if spec.channels == 2 else
                np.asarray(readings.vorticity, dtype=np.float64).reshape(n, 1))
        # newest first; before the first reading the memory holds the first reading (reset)
        lags = np.maximum(np.arange(n)[:, None] - np.arange(spec.memory)[None, :], 0)
        window = flow[lags]
    return _layout(spec, readings, window)


def _layout(spec: ObservationSpec, r: Readings, window: np.ndarray | None) -> np.ndarray:
    """The paper's vector layout for N robots from readings r and the newest-first flow memory
    window (N, M, channels)."""
    d = np.asarray(r.position, dtype=np.float64).reshape(-1, 2) - np.asarray(
        r.goal, dtype=np.float64).reshape(-1, 2)
    n = len(d)
    out = np.empty((n, spec.dim))
    col = 0
    if spec.kind == 'naive':
        out[:, 0] = r.t
        col = 1
    out[:, col:col + 2] = d
    col += 2
    if spec.channels:
        width = spec.channels * spec.memory
        out[:, col:col + width] = window.reshape(n, width)
        col += width
    if spec.with_params:
        out[:, col] = r.A if spec.varied == 'A' else r.eps
        out[:, col + 1] = r.omega
    return out
