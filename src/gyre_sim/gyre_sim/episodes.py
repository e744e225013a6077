"""Episode draws: start, goal and flow parameters under a preset (docs/design.md, Physics).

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

HELDOUT_TAG = 0x67797265  # 'gyre': first entropy word of every held-out episode stream


A_MAX = 10.0
"""The largest flow amplitude an episode may draw (m^2/s: a top speed of 31 m/s, 150x the
robot's), so that every reading stays finite."""
OMEGA_MAX = 100.0
"""The largest angular frequency (rad/s) an episode may draw."""
RANGE_KEYS = ('start_x', 'start_y', 'goal_x', 'goal_y', 'A', 'eps', 'omega')
"""The drawn quantities of an episode, each a (low, high) range of a Preset."""


@dataclasses.dataclass(frozen=True)
class Preset:
    """Ranges of one episode distribution; each range is (low, high), low == high pins it."""

    name: str
    start_x: tuple[float, float] = (0.1, 1.9)
    start_y: tuple[float, float] = (0.1, 0.9)
    goal_x: tuple[float, float] = (0.1, 1.9)
    goal_y: tuple[float, float] = (0.1, 0.9)
    A: tuple[float, float] = (0.1, 0.1)
    eps: tuple[float, float] = (0.0, 0.5)
    omega: tuple[float, float] = (0.5, 2.0 * math.pi / 3.0)
    varied: str = 'eps'
    """The randomised amplitude that parameter-aware agents observe beside omega."""

    def __post_init__(self) -> None:
        bounds = {'start_x': DOMAIN_X, 'goal_x': DOMAIN_X, 'start_y': DOMAIN_Y,
                  'goal_y': DOMAIN_Y}
        for name in RANGE_KEYS:
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f'preset {self.name!r}: range {name}={lo, hi} is not finite')
            if lo > hi:
                raise ValueError(f'preset {self.name!r}: range {name}={lo, hi} is empty')
            if name in bounds and (lo < 0.0 or hi > bounds[name]):
                raise ValueError(f'preset {self.name!r}: range {name}={lo, hi} leaves the '
                                 f'domain [0, {bounds[name]}]')
        if self.A[0] < 0.0 or self.A[1] > A_MAX:
            raise ValueError(f'preset {self.name!r}: A must lie in [0, {A_MAX}], got range '
                             f'{self.A}')
        if self.eps[0] < 0.0 or self.eps[1] > 0.5:
            # f(x) = a x^2 + (1 - 2a) x maps [0, 2] onto itself only for |a| <= 1/2.
            raise ValueError(f'preset {self.name!r}: eps must lie in [0, 0.5], got {self.eps}')
        if self.omega[0] < 0.0 or self.omega[1] > OMEGA_MAX:
            raise ValueError(f'preset {self.name!r}: omega must lie in [0, {OMEGA_MAX}], got '
                             f'{self.omega}')
        if self.varied not in ('A', 'eps'):
            raise ValueError(f"preset {self.name!r}: varied must be 'A' or 'eps'")

    def with_ranges(self, **ranges: tuple[float, float]) -> 'Preset':
        """A copy with some ranges replaced (validated)."""
        return dataclasses.replace(self, **{k: tuple(map(float, v)) for k, v in ranges.items()})


PRESETS: dict[str, Preset] = {
    # The published code of the paper's group: A fixed, the oscillation amplitude eps random.
    'paper': Preset('paper', A=(0.1, 0.1), eps=(0.0, 0.5), varied='eps'),
    # The paper's text read literally: A in [0, 0.5], eps fixed at 0.1.
    'paper-literal': Preset('paper-literal', A=(0.0, 0.5), eps=(0.1, 0.1), varied='A'),
}


def get_preset(name: str | Preset) -> Preset:
    if isinstance(name, Preset):
        return name
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f'unknown preset {name!r}; choose one of {sorted(PRESETS)}') from None


class Episodes(NamedTuple):
    """N episodes as arrays: start and goal (N, 2), A, eps, omega (N,), all float64."""

    start: np.ndarray
    goal: np.ndarray
    A: np.ndarray
    eps: np.ndarray
    omega: np.ndarray

    def __len__(self) -> int:  # type: ignore[override]
        return self.A.shape[0]

    def select(self, idx) -> 'Episodes':
        return Episodes(*(np.asarray(f)[idx] for f in self))

    @staticmethod
    def concatenate(parts: list['Episodes']) -> 'Episodes':
        return Episodes(*(np.concatenate(fs) for fs in zip(*parts)))


PIN_KEYS = ('start', 'goal', 'A', 'eps', 'omega')


def _check_point(name: str, value) -> np.ndarray:
    p = np.asarray(value, dtype=np.float64)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f'pinned {name} must be a finite (x, y) pair, got {value!r}')
    if not (0.0 <= p[0] <= DOMAIN_X and 0.0 <= p[1] <= DOMAIN_Y):
        raise ValueError(f'pinned {name}={tuple(p)} is outside the domain [0, 2] x [0, 1]')
    return p


def _check_scalar(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'pinned {name} must be a number, got {value!r}') from None
    if not math.isfinite(v):
        raise ValueError(f'pinned {name} must be finite, got {v}')
    if name == 'A' and v < 0.0:
        raise ValueError(f'pinned A must be >= 0, got {v}')
    if name == 'eps' and not 0.0 <= v <= 0.5:
        raise ValueError(f'pinned eps must lie in [0, 0.5], got {v}')
    if name == 'omega' and v < 0.0:
        raise ValueError(f'pinned omega must be >= 0, got {v}')
    return v


def draw_episode(rng: np.random.Generator, preset: Preset,
                 pinned: Mapping[str, object] | None = None) -> Episodes:
    """One episode (N = 1) drawn from rng; keys of `pinned` (PIN_KEYS) override the draw.

    Always consumes the same seven uniforms, pinned or not, so pinning one value does not
    shift the draws of the others.
    """
    u = rng.random(7)
    p = preset

    def lerp(r, w):
        return r[0] + w * (r[1] - r[0])

    start = np.array([lerp(p.start_x, u[0]), lerp(p.start_y, u[1])])
    goal = np.array([lerp(p.goal_x, u[2]), lerp(p.goal_y, u[3])])
    A, eps, omega = lerp(p.A, u[4]), lerp(p.eps, u[5]), lerp(p.omega, u[6])
    if pinned:
        unknown = set(pinned) - set(PIN_KEYS)
        if unknown:
            raise ValueError(f'unknown reset option(s) {sorted(unknown)}; allowed: {PIN_KEYS}')
        if 'start' in pinned:
            start = _check_point('start', pinned['start'])
        if 'goal' in pinned:
            goal = _check_point('goal', pinned['goal'])
        A = _check_scalar('A', pinned.get('A', A))
        eps = _check_scalar('eps', pinned.get('eps', eps))
        omega = _check_scalar('omega', pinned.get('omega', omega))
    return Episodes(start[None], goal[None], np.array([A]), np.array([eps]), np.array([omega]))


def heldout_episodes(n: int, preset: str | Preset = 'paper', name: str = 'test') -> Episodes:
    """The first n episodes of the named held-out set (a prefix of a fixed infinite list)."""
    if n < 1:
        raise ValueError(f'held-out set needs n >= 1 episodes, got {n}')
    preset = get_preset(preset)
    set_id = zlib.crc32(name.encode())
    return Episodes.concatenate([
        draw_episode(np.random.default_rng([HELDOUT_TAG, set_id, i]), preset) for i in range(n)])
