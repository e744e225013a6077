"""The agent-label scheme, in one place: `{kind}[_m{M}][_params][_n{k}]_s{seed}`, the name of an
agent's folder in a run and of its files in a study; without the seed suffix it names the
agent kind that the seeds of one study share. No torch here (the CLI and reports use it)."""
from __future__ import annotations

import dataclasses
import re

from gyre_agent.contract import sensors as sensor_table
from gyre_agent.observations import ObservationSpec

SEEDED_LABEL = re.compile(r'^(?P<group>.+)_s(?P<seed>\d+)$')
"""An agent label: its group (kind, memory, params), then _s<seed>."""


def kind_label(kind: str, memory: int, with_params: bool, neighbours: int = 0) -> str:
    """The label of an agent kind without a seed (`velocity_history_m10_params`): the memory
    of a history kind, `_params` for one that observes its flow's parameters (whichever),
    `_n{k}` for one that observes its k nearest fleet-mates."""
    mem = f'_m{memory}' if sensor_table.kind(kind).history else ''
    near = f'_n{neighbours}' if neighbours else ''
    return f'{kind}{mem}{"_params" if with_params else ""}{near}'


def spec_label(spec: ObservationSpec) -> str:
    """The label of an observation spec without a seed (kind_label)."""
    return kind_label(spec.kind, spec.memory, spec.with_params, spec.neighbours)


def group_label(label: str) -> str:
    """An agent label without its seed suffix (`velocity_history_m10_s5` ->
    `velocity_history_m10`); a label without a seed suffix is returned as it is."""
    m = SEEDED_LABEL.match(label)
    return m['group'] if m else label


def seed_of(label: str) -> int | None:
    """The seed of an agent label, None when it has no seed suffix."""
    m = SEEDED_LABEL.match(label)
    return int(m['seed']) if m else None


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """One learner of a batch: what it observes and its seed."""

    spec: ObservationSpec
    seed: int

    @property
    def label(self) -> str:
        return f'{spec_label(self.spec)}_s{self.seed}'

    @property
    def group(self) -> str:
        return spec_label(self.spec)
