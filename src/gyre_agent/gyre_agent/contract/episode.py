"""EpisodeInfo: what the `episode` topic carries at every episode start (docs/design.md)."""
from __future__ import annotations

import dataclasses
import json
import math

from gyre_agent.contract.constants import CONTRACT_VERSION, NS_PER_S


MAX_MESSAGE = 65536
"""Characters an episode message may have (one is about 300)."""
MAX_NS = (2**31 - 1) * NS_PER_S
"""The last stamp builtin_interfaces/Time holds (int32 seconds)."""
MAX_DT_NS = 3600 * NS_PER_S
MAX_HORIZON = 10**7
MAX_INDEX = 2**62
DOUBLE_GYRE = 'double_gyre:closed form'
"""The flow id of the paper's double gyre (gyre_sim.flows.DoubleGyre.flow_id)."""
OPTIONAL = {'flow': DOUBLE_GYRE, 'flow_hash': ''}
"""Keys a message may lack (messages of earlier builds: the double gyre)."""
LEGACY_PARAM_KEYS = ('A', 'eps', 'omega')
"""Messages of earlier builds carried the double gyre's parameters as these top-level keys
(0 in a flow without parameters) instead of `params`; read as the double gyre's vector."""
MAX_PARAMS = 64


def params_key(params) -> tuple[tuple[str, float], ...]:
    """A parameter vector's (name, value) pairs in an order of their own: flow/params and
    the episode message name the same vector in either order (earlier recordings label it
    A,omega,eps)."""
    return tuple(sorted(params))


def _no_constant(name: str) -> float:
    raise ValueError(f'{name} is not a finite number')


def _int(d: dict, key: str, low: int, high: int) -> int:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f'episode message: {key} = {v!r} is not an integer')
    if not low <= v <= high:
        raise ValueError(f'episode message: {key} = {v} is outside [{low}, {high}]')
    return v


def _float(d: dict, key: str, v=None) -> float:
    v = d[key] if v is None else v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f'episode message: {key} = {v!r} is not a finite number')
    return float(v)


def _point(d: dict, key: str) -> tuple[float, float]:
    v = d[key]
    if not isinstance(v, list) or len(v) != 2:
        raise ValueError(f'episode message: {key} = {v!r} is not [x, y]')
    return (_float(d, key, v[0]), _float(d, key, v[1]))


def _params(d: dict) -> tuple[tuple[str, float], ...]:
    v = d['params']
    if not isinstance(v, list) or len(v) > MAX_PARAMS or not all(
            isinstance(p, list) and len(p) == 2 and isinstance(p[0], str) and 0 < len(p[0]) <= 64
            for p in v):
        raise ValueError(f'episode message: params = {v!r} is not a list of [name, value]')
    names = [p[0] for p in v]
    if len(set(names)) != len(names):
        raise ValueError(f'episode message: params names {names} repeat')
    return tuple((n, _float(d, f'params.{n}', x)) for n, x in v)


def _text(d: dict, key: str) -> str:
    v = d[key]
    if not isinstance(v, str) or len(v) > 200:
        raise ValueError(f'episode message: {key} = {v!r} is not a name')
    return v


@dataclasses.dataclass(frozen=True)
class EpisodeInfo:
    """Everything needed to recover episode boundaries and flow time from the recorded
    topics alone."""

    index: int
    start_ns: int
    """Stamp of step 0; step k is stamped start_ns + k * dt_ns."""
    dt_ns: int
    horizon: int
    start: tuple[float, float]
    goal: tuple[float, float]
    params: tuple[tuple[str, float], ...]
    """The flow's parameter vector of this episode as (name, value) pairs in the flow's
    order (empty: a flow without parameters, which publishes no flow/params)."""
    preset: str
    seed: int
    contract: int = CONTRACT_VERSION
    flow: str = DOUBLE_GYRE
    """The flow's id (gyre_sim.flows)."""
    flow_hash: str = ''
    """The flow's content hash (16 hex digits; '' in messages of earlier builds)."""

    @property
    def has_params(self) -> bool:
        return bool(self.params)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.params)

    @property
    def param_values(self) -> tuple[float, ...]:
        return tuple(v for _, v in self.params)

    def describe_params(self) -> str:
        """'A = 0.100, eps = 0.250, omega = 1.500' (or 'no parameters')."""
        return ', '.join(f'{n} = {v:.3f}' for n, v in self.params) or 'no parameters'

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> 'EpisodeInfo':
        """The episode message's EpisodeInfo, or a ValueError naming what is wrong: not JSON
        (NaN and Infinity are not JSON), another contract version, a missing key, a field of
        the wrong type or outside what a step stamp can hold. Every consumer (policy_node,
        viz_node, the bag readers) goes through this one check."""
        if not isinstance(text, str) or len(text) > MAX_MESSAGE:
            raise ValueError(f'episode message is not a JSON text of at most {MAX_MESSAGE} '
                             'characters')
        try:
            d = json.loads(text, parse_constant=_no_constant)
        except (ValueError, RecursionError) as e:  # NaN, Infinity: parse_constant refuses
            raise ValueError(f'episode message is not JSON: {e}') from None
        if not isinstance(d, dict):
            raise ValueError('episode message is not a JSON object')
        if d.get('contract') != CONTRACT_VERSION or isinstance(d.get('contract'), bool):
            raise ValueError(f"episode message of contract version {d.get('contract')!r}, "
                             f'this build reads version {CONTRACT_VERSION}')
        fields = {f.name for f in dataclasses.fields(EpisodeInfo)}
        d = {**OPTIONAL, **d}
        if 'params' not in d and all(k in d for k in LEGACY_PARAM_KEYS):
            d['params'] = [[k, d[k]] for k in LEGACY_PARAM_KEYS] \
                if d['flow'] == DOUBLE_GYRE else []
        missing = fields - set(d)
        if missing:
            raise ValueError(f'episode message lacks {sorted(missing)}')
        info = EpisodeInfo(
            index=_int(d, 'index', 0, MAX_INDEX), start_ns=_int(d, 'start_ns', 0, MAX_NS),
            dt_ns=_int(d, 'dt_ns', 1, MAX_DT_NS), horizon=_int(d, 'horizon', 1, MAX_HORIZON),
            start=_point(d, 'start'), goal=_point(d, 'goal'), params=_params(d),
            preset=_text(d, 'preset'),
            seed=_int(d, 'seed', 0, 2**64 - 1), contract=CONTRACT_VERSION,
            flow=_text(d, 'flow'), flow_hash=_text(d, 'flow_hash'))
        if info.end_ns > MAX_NS:
            raise ValueError(f'episode message: its last step (start_ns {info.start_ns} + '
                             f'horizon {info.horizon} x dt_ns {info.dt_ns}) does not fit a '
                             'ROS time stamp')
        return info

    def step_of(self, stamp_ns: int) -> int | None:
        """Step index k of a stamp inside this episode, or None if it is not one of its."""
        off = stamp_ns - self.start_ns
        if off < 0 or off % self.dt_ns:
            return None
        k = off // self.dt_ns
        return int(k) if k <= self.horizon else None

    @property
    def end_ns(self) -> int:
        """Stamp of the final readings (step horizon)."""
        return self.start_ns + self.horizon * self.dt_ns

    @property
    def dt(self) -> float:
        return self.dt_ns / NS_PER_S
