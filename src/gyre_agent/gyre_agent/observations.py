"""Observation vectors of the agents (docs/design.md, Observations).

One implementation, used by the gymnasium env, the policy node and the dataset builder: an
ObservationBuilder keeps the sensing memory of N robots and turns raw readings (t, position,
goal, sensor readings, the flow's parameters) into (N, dim) float64 vectors in the paper's
layout:

  [t,] d_x, d_y, s[t], s[t-1], ..., s[t-M+1] [, p_1, ..., p_K]

with d = robot - goal, s the readings of the kind's sensor (all its channels), M the memory
(1 for a kind without history) and the flow parameters named by `params` appended when
with_params (the double gyre under preset paper: eps, omega). Which
sensor a kind reads, and whether it keeps a history or observes t, is the kind table
(gyre_agent.contract.sensors). Values are raw SI; any normalisation lives inside the policy.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import numpy as np

from gyre_agent.contract import sensors as table
from gyre_agent.contract.constants import DT, HORIZON, MAX_MEMORY
from gyre_agent.contract.readings import MAX_NEIGHBOURS, Readings, neighbour_features
from gyre_agent.contract.sensors import sensor_of_feature

LEGACY_OBSERVED = {'eps': ('eps', 'omega'), 'A': ('A', 'omega')}
"""Checkpoints of earlier builds named the double gyre's observed parameters by `varied`
(the amplitude appended beside omega); read as these names."""


KINDS = ('naive', 'velocity', 'vorticity', 'velocity_history', 'vorticity_history')
"""The paper's five kinds (its agent grid); table.KINDS may hold more."""


def kinds() -> tuple[str, ...]:
    """Every observation kind of the kind table (the paper's and any registered since)."""
    return tuple(table.KINDS)


@dataclasses.dataclass(frozen=True)
class ObservationSpec:
    """What an agent senses: kind, memory M (history kinds only) and the global parameters.

    The derived values (sensor, channels, dim, needs) are computed once per spec: the policy
    node's builder reads them at every step."""

    kind: str = 'velocity_history'
    memory: int = 10
    with_params: bool = False
    params: tuple[str, ...] = ()
    """The flow parameters with_params appends, in order (a preset's `observed`: the double
    gyre's (eps, omega) under preset paper, (A, omega) under paper-literal)."""
    neighbours: int = 0
    """In a fleet: the relative positions (dx, dy) of the k nearest fleet-mates, nearest
    first, appended last (0: none)."""

    def __post_init__(self) -> None:
        table.kind(self.kind)  # ValueError naming the kinds there are
        if isinstance(self.memory, bool) or not isinstance(self.memory, (int, np.integer)):
            raise ValueError(f'memory M must be an integer, got {self.memory!r}')
        if not 1 <= self.memory <= MAX_MEMORY:
            raise ValueError(f'memory M must be in [1, {MAX_MEMORY}] (an episode\'s readings), '
                             f'got {self.memory}')
        if isinstance(self.params, str):
            raise ValueError(f'params must be a tuple of parameter names, got {self.params!r} '
                             f'(earlier builds\' varied {self.params!r} is '
                             f'{LEGACY_OBSERVED.get(self.params, "no such value")})')
        params = tuple(self.params)
        if not all(isinstance(n, str) and n for n in params) or len(set(params)) != len(params):
            raise ValueError(f'params must be distinct parameter names, got {self.params!r}')
        if self.with_params and not params:
            raise ValueError('observations with parameters need the names of the flow '
                             'parameters they observe (params, e.g. a preset\'s observed)')
        object.__setattr__(self, 'params', params if self.with_params else ())
        k = self.neighbours
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or \
                not 0 <= k <= MAX_NEIGHBOURS:
            raise ValueError(f'neighbours must be an integer in [0, {MAX_NEIGHBOURS}], got '
                             f'{self.neighbours!r}')
        object.__setattr__(self, 'neighbours', int(self.neighbours))
        if not self.is_history:
            # Memory has no meaning for the memoryless kinds; normalise it so specs compare.
            object.__setattr__(self, 'memory', 1)
        object.__setattr__(self, 'memory', int(self.memory))
        object.__setattr__(self, 'with_params', bool(self.with_params))

    @functools.cached_property
    def kind_row(self) -> table.Kind:
        return table.kind(self.kind)

    @functools.cached_property
    def is_history(self) -> bool:
        return self.kind_row.history

    @functools.cached_property
    def sensor(self) -> table.Sensor | None:
        """The sensor this kind reads (None: position only)."""
        name = self.kind_row.sensor
        return table.SENSORS[name] if name is not None else None

    @functools.cached_property
    def channels(self) -> int:
        """Values per reading kept in memory: the sensor's channels, 0 without a sensor."""
        s = self.sensor
        return s.channels if s is not None else 0

    @functools.cached_property
    def dim(self) -> int:
        base = 2 + (1 if self.kind_row.time else 0) + self.channels * self.memory
        return base + len(self.params) + 2 * self.neighbours

    @functools.cached_property
    def needs(self) -> frozenset[str]:
        """Sensor streams the agent reads beyond pose and goal ('params': flow/params)."""
        need = set()
        if self.sensor is not None:
            need.add(self.sensor.name)
        if self.with_params:
            need.add('params')
        if self.neighbours:
            need.add('neighbours')
        return frozenset(need)

    def feature_names(self) -> list[str]:
        names = (['t'] if self.kind_row.time else []) + ['d_x', 'd_y']
        s = self.sensor
        for lag in range(self.memory if s is not None else 0):
            suffix = '[t]' if lag == 0 else f'[t-{lag}]'
            names += [f'{f}{suffix}' for f in s.features]
        if self.with_params:
            names += list(self.params)
        return names + self.neighbour_features()

    def neighbour_features(self) -> list[str]:
        return list(neighbour_features(self.neighbours))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> 'ObservationSpec':
        d = dict(d)
        if 'params' not in d and d.get('with_params'):
            varied = d.get('varied', 'eps')
            if varied not in LEGACY_OBSERVED:
                raise ValueError(f'observation spec: varied = {varied!r} is not one of '
                                 f'{sorted(LEGACY_OBSERVED)}')
            d['params'] = LEGACY_OBSERVED[varied]
        return ObservationSpec(**{f.name: d[f.name] for f in dataclasses.fields(ObservationSpec)
                                  if f.name in d})


def check_observations(obs, spec: ObservationSpec, name: str,
                       dtype: type = np.float64) -> np.ndarray:
    """obs as an (N, dim) array of the spec's layout (one vector becomes N = 1), or a
    ValueError naming the actor, the spec and the shape it got."""
    obs = np.asarray(obs, dtype=dtype)
    if obs.ndim == 1:
        obs = obs[None]
    if obs.ndim != 2 or obs.shape[1] != spec.dim:
        raise ValueError(f'{name}: observation must be (N, {spec.dim}) for {spec.kind} '
                         f'M={spec.memory} with_params={spec.with_params}, got '
                         f'{np.shape(obs)}')
    return obs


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
        return np.asarray(r.sensors[self.spec.sensor.name],
                          dtype=np.float64).reshape(self.n, self.spec.channels)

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
        flow = np.asarray(readings.sensors[spec.sensor.name],
                          dtype=np.float64).reshape(n, spec.channels)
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
    if spec.kind_row.time:
        out[:, 0] = r.t
        col = 1
    out[:, col:col + 2] = d
    col += 2
    if spec.channels:
        width = spec.channels * spec.memory
        out[:, col:col + width] = window.reshape(n, width)
        col += width
    for i, name in enumerate(spec.params):
        out[:, col + i] = r.params[name]
    col += len(spec.params)
    if spec.neighbours:
        if r.neighbours is None or r.neighbours.shape[1] < 2 * spec.neighbours:
            have = 0 if r.neighbours is None else r.neighbours.shape[1] // 2
            raise ValueError(f'observations of {spec.neighbours} neighbours need readings of '
                             f'a fleet with them, got {have}')
        out[:, col:] = r.neighbours[:, :2 * spec.neighbours]
    return out


def normalisation(spec: ObservationSpec, strength: float,
                  param_normalisation: Callable[[str], tuple[float, float]] | None = None,
                  horizon_s: float = HORIZON * DT) -> tuple[np.ndarray, np.ndarray]:
    """Fixed per-feature (loc, scale) so every input is O(1) for the preset's flow strength:
    t around the episode's middle, d_y by half the domain height, a sensor's readings by its
    table scale of `strength` (flow velocity by pi strength, vorticity by 2 pi^2 strength;
    the double gyre's strength is its largest A), each parameter by param_normalisation(name)
    (a preset's)."""
    loc, scale = [], []
    for name in spec.feature_names():
        sensor = sensor_of_feature(name)
        if sensor is not None:
            loc.append(0.0), scale.append(sensor.scale(strength))
        elif name == 't':
            loc.append(horizon_s / 2), scale.append(horizon_s / 2)
        elif name == 'd_x':
            loc.append(0.0), scale.append(1.0)
        elif name == 'd_y':
            loc.append(0.0), scale.append(0.5)
        elif name in spec.neighbour_features():
            loc.append(0.0), scale.append(1.0)
        elif name in spec.params:
            if param_normalisation is None:
                raise ValueError(f'normalisation of parameter {name!r} needs the preset\'s '
                                 'param_normalisation')
            lo, sc = param_normalisation(name)
            loc.append(lo), scale.append(sc)
        else:  # pragma: no cover - feature_names() and this table move together
            raise AssertionError(name)
    return np.asarray(loc, np.float32), np.asarray(scale, np.float32)
