"""Episode draws: start, goal and the flow's parameters under a preset (docs/design.md,
Physics).

A preset fixes the ranges; every draw comes from a numpy Generator, so a seed reproduces the
same episodes in any process. Held-out evaluation sets live in a seed space of their own (a
two-word SeedSequence entropy tagged HELDOUT_TAG) that a training run, seeded by one integer,
never draws from.
"""
from __future__ import annotations

import dataclasses
import math
import zlib
from typing import Mapping, NamedTuple

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y
from gyre_sim.flows import FLOWS, Flow
from gyre_sim.flows.double_gyre import PRESETS as DOUBLE_GYRE_PRESETS

HELDOUT_TAG = 0x67797265  # 'gyre': first entropy word of every held-out episode stream


TASK_RANGE_KEYS = ('start_x', 'start_y', 'goal_x', 'goal_y')
"""The drawn quantities of every episode; a preset adds one range per flow parameter."""
UNIFORMS = 7
"""Uniforms one draw consumes: 4 for start and goal, one per flow parameter and at least 3
(the double gyre's), pinned or not, so that pinning a value does not shift the others' draws
and every flow's episodes have the same starts and goals for the same stream."""


@dataclasses.dataclass(frozen=True)
class Preset:
    """One episode distribution: ranges (low, high) of the start, the goal and each
    parameter of its flow (low == high pins it), and the parameters an agent "with
    parameters" observes. The double gyre's presets (`paper`, `paper-literal`) come from
    gyre_sim.flows.double_gyre; a flow without parameters uses a preset's starts and goals."""

    name: str
    start_x: tuple[float, float] = (0.1, 1.9)
    start_y: tuple[float, float] = (0.1, 0.9)
    goal_x: tuple[float, float] = (0.1, 1.9)
    goal_y: tuple[float, float] = (0.1, 0.9)
    params: tuple[tuple[str, tuple[float, float]], ...] = ()
    """(name, (low, high)) per parameter, in the flow's order."""
    observed: tuple[str, ...] = ()
    """The parameters observations with parameters append, in order."""
    flow: str = 'double_gyre'
    """The flow whose parameters `params` are (a registered flow: gyre_sim.flows.FLOWS)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, 'params', tuple((str(n), (float(lo), float(hi)))
                                                 for n, (lo, hi) in self.params))
        object.__setattr__(self, 'observed', tuple(self.observed))
        bounds = {'start_x': DOMAIN_X, 'goal_x': DOMAIN_X, 'start_y': DOMAIN_Y,
                  'goal_y': DOMAIN_Y}
        for name, (lo, hi) in self.ranges.items():
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f'preset {self.name!r}: range {name}={lo, hi} is not finite')
            if lo > hi:
                raise ValueError(f'preset {self.name!r}: range {name}={lo, hi} is empty')
            if name in bounds and (lo < 0.0 or hi > bounds[name]):
                raise ValueError(f'preset {self.name!r}: range {name}={lo, hi} leaves the '
                                 f'domain [0, {bounds[name]}]')
        if self.params:
            if self.flow not in FLOWS:
                raise ValueError(f'preset {self.name!r}: unknown flow {self.flow!r} for its '
                                 f'parameters; choose one of {sorted(FLOWS)}')
            flow = self.flow_model()
            if self.param_names != flow.param_names:
                raise ValueError(f'preset {self.name!r}: flow {self.flow} takes parameters '
                                 f'{list(flow.param_names)}, got {list(self.param_names)}')
            for name, (lo, hi) in self.params:
                flow.check_param(name, lo, hi, f'preset {self.name!r}')
        unknown = [n for n in self.observed if n not in self.param_names]
        if unknown:
            raise ValueError(f'preset {self.name!r}: observes {unknown}, which it does not '
                             f'draw ({list(self.param_names)})')

    def flow_model(self) -> Flow:
        return FLOWS[self.flow]()

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.params)

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """Every drawn quantity's (low, high): the task's four, then the parameters."""
        return {**{k: getattr(self, k) for k in TASK_RANGE_KEYS}, **dict(self.params)}

    @property
    def range_keys(self) -> tuple[str, ...]:
        return TASK_RANGE_KEYS + self.param_names

    @property
    def pin_keys(self) -> tuple[str, ...]:
        """What reset options may pin: start, goal and each parameter."""
        return ('start', 'goal') + self.param_names

    @property
    def strength(self) -> float:
        """The sensor table's normalisation argument for this preset (the double gyre: its
        largest amplitude); a preset without parameters has the `paper` preset's."""
        if not self.params:
            return PRESETS['paper'].strength
        return self.flow_model().strength(dict(self.params))

    def param_normalisation(self, name: str) -> tuple[float, float]:
        """(loc, scale) of an observed parameter under this preset."""
        return self.flow_model().param_normalisation(name, *dict(self.params)[name])

    def with_ranges(self, **ranges: tuple[float, float]) -> 'Preset':
        """A copy with some ranges replaced (validated): task keys and parameter names."""
        unknown = set(ranges) - set(self.range_keys)
        if unknown:
            raise ValueError(f'preset {self.name!r}: unknown range(s) {sorted(unknown)}; '
                             f'allowed: {list(self.range_keys)}')
        ranges = {k: tuple(map(float, v)) for k, v in ranges.items()}
        params = tuple((n, ranges.get(n, r)) for n, r in self.params)
        return dataclasses.replace(self, params=params, **{k: v for k, v in ranges.items()
                                                           if k in TASK_RANGE_KEYS})


PRESETS: dict[str, Preset] = {
    name: Preset(name, params=tuple(p['params'].items()), observed=p['observed'])
    for name, p in DOUBLE_GYRE_PRESETS.items()}


def register_preset(preset: Preset) -> Preset:
    """Make a preset choosable by its name (sim_node's preset, gyre's --preset in-process)."""
    if preset.name in PRESETS:
        raise ValueError(f'preset {preset.name!r} is registered already')
    PRESETS[preset.name] = preset
    return preset


def unregister_preset(name: str) -> None:
    if name in DOUBLE_GYRE_PRESETS:
        raise ValueError(f'preset {name!r} is the double gyre\'s and cannot be unregistered')
    PRESETS.pop(name, None)


def get_preset(name: str | Preset) -> Preset:
    if isinstance(name, Preset):
        return name
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f'unknown preset {name!r}; choose one of {sorted(PRESETS)}') from None


class Episodes(NamedTuple):
    """N episodes as arrays: start and goal (N, 2), the flow parameters (N, P) in the
    preset's (and its flow's) order, all float64."""

    start: np.ndarray
    goal: np.ndarray
    params: np.ndarray

    def __len__(self) -> int:  # type: ignore[override]
        return self.start.shape[0]

    def select(self, idx) -> 'Episodes':
        return Episodes(*(np.asarray(f)[idx] for f in self))

    @staticmethod
    def concatenate(parts: list['Episodes']) -> 'Episodes':
        return Episodes(*(np.concatenate(fs) for fs in zip(*parts)))

    @staticmethod
    def from_arrays(arrays) -> 'Episodes':
        """Episodes from their arrays as saved (a train state's); states of earlier builds
        saved each of the double gyre's three parameters as an array of its own."""
        arrays = [np.asarray(a) for a in arrays]
        if len(arrays) == 5:
            return Episodes(arrays[0], arrays[1], np.stack(arrays[2:], axis=1))
        return Episodes(*arrays)


def _check_point(name: str, value) -> np.ndarray:
    p = np.asarray(value, dtype=np.float64)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f'pinned {name} must be a finite (x, y) pair, got {value!r}')
    if not (0.0 <= p[0] <= DOMAIN_X and 0.0 <= p[1] <= DOMAIN_Y):
        raise ValueError(f'pinned {name}={tuple(p)} is outside the domain [0, 2] x [0, 1]')
    return p


def _check_scalar(preset: Preset, name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'pinned {name} must be a number, got {value!r}') from None
    if not math.isfinite(v):
        raise ValueError(f'pinned {name} must be finite, got {v}')
    preset.flow_model().check_param(name, v, v, 'pinned')
    return v


def draw_episode(rng: np.random.Generator, preset: Preset,
                 pinned: Mapping[str, object] | None = None) -> Episodes:
    """One episode (N = 1) drawn from rng; keys of `pinned` (preset.pin_keys) override the
    draw. Always consumes the same uniforms (UNIFORMS), pinned or not."""
    p = preset
    u = rng.random(4 + max(UNIFORMS - 4, len(p.params)))

    def lerp(r, w):
        return r[0] + w * (r[1] - r[0])

    start = np.array([lerp(p.start_x, u[0]), lerp(p.start_y, u[1])])
    goal = np.array([lerp(p.goal_x, u[2]), lerp(p.goal_y, u[3])])
    values = [lerp(r, w) for (_, r), w in zip(p.params, u[4:])]
    if pinned:
        unknown = set(pinned) - set(p.pin_keys)
        if unknown:
            raise ValueError(f'unknown reset option(s) {sorted(unknown)}; allowed: '
                             f'{p.pin_keys}')
        if 'start' in pinned:
            start = _check_point('start', pinned['start'])
        if 'goal' in pinned:
            goal = _check_point('goal', pinned['goal'])
        values = [_check_scalar(p, n, pinned[n]) if n in pinned else v
                  for n, v in zip(p.param_names, values)]
    return Episodes(start[None], goal[None], np.array([values], dtype=np.float64))


def heldout_episodes(n: int, preset: str | Preset = 'paper', name: str = 'test') -> Episodes:
    """The first n episodes of the named held-out set (a prefix of a fixed infinite list)."""
    if n < 1:
        raise ValueError(f'held-out set needs n >= 1 episodes, got {n}')
    preset = get_preset(preset)
    set_id = zlib.crc32(name.encode())
    return Episodes.concatenate([
        draw_episode(np.random.default_rng([HELDOUT_TAG, set_id, i]), preset) for i in range(n)])
