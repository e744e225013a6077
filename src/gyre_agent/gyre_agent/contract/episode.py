"""EpisodeInfo: what the `episode` topic carries at every episode start (docs/design.md)."""
from __future__ import annotations

import dataclasses
import json

from gyre_agent.contract.constants import CONTRACT_VERSION, NS_PER_S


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
    A: float
    eps: float
    omega: float
    preset: str
    seed: int
    contract: int = CONTRACT_VERSION

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> 'EpisodeInfo':
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f'episode message is not JSON: {e}') from None
        if not isinstance(d, dict):
            raise ValueError('episode message is not a JSON object')
        if d.get('contract') != CONTRACT_VERSION:
            raise ValueError(f"episode message of contract version {d.get('contract')!r}, "
                             f'this build reads version {CONTRACT_VERSION}')
        fields = {f.name for f in dataclasses.fields(EpisodeInfo)}
        missing = fields - set(d)
        if missing:
            raise ValueError(f'episode message lacks {sorted(missing)}')
        try:
            info = EpisodeInfo(
                index=int(d['index']), start_ns=int(d['start_ns']), dt_ns=int(d['dt_ns']),
                horizon=int(d['horizon']), start=tuple(map(float, d['start'])),
                goal=tuple(map(float, d['goal'])), A=float(d['A']), eps=float(d['eps']),
                omega=float(d['omega']), preset=str(d['preset']), seed=int(d['seed']),
                contract=int(d['contract']))
        except (TypeError, ValueError) as e:
            raise ValueError(f'episode message has a malformed field: {e}') from None
        if info.dt_ns <= 0 or info.horizon < 1 or len(info.start) != 2 or len(info.goal) != 2:
            raise ValueError(f'episode message with dt_ns={info.dt_ns}, horizon={info.horizon}'
                             f', start={info.start}, goal={info.goal} is not a valid episode')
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
