"""The experiment grids' fixed parts: budgets (what is trained and how much), the grids'
agents, their groups, and the baselines every agent is compared with."""
from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any, Sequence

from gyre_agent.observations import KINDS, ObservationSpec
from gyre_sim.episodes import get_preset
from gyre_sim.flows.double_gyre import ROBUSTNESS
from gyre_trainer.configs import TD3Config
from gyre_trainer.jsonl import read_records
from gyre_trainer.labels import AgentSpec

CONTROLLERS = ('straight', 'flow_compensating')
"""The baselines without flow knowledge: cheap, so they also run the robustness conditions and
every agent is compared with them."""
BASELINES = CONTROLLERS + ('oracle',)
HISTORY = ('velocity_history', 'vorticity_history')
GRIDS = ('paper', 'blind')
TEST_SET = 'test'
READ_AT = (3000, 8000)
"""Episode counts at which the paper's training metric is read: velocity history's peak
(about 3,000 episodes) and the end of its training (8,000)."""
THRESHOLDS = (0.5, 0.7)
"""Validation success levels whose first crossing measures learning speed."""


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    episodes: int
    """Training episodes per agent."""
    warmup_episodes: int
    seeds: tuple[int, ...]
    memories: tuple[int, ...]
    """Memory sweep of the (blind) history agents; M = 10 is the grid's own."""
    eval_episodes: int
    """Held-out test episodes for agents, straight and flow_compensating."""
    oracle_episodes: int
    robust_episodes: int
    hidden: int = 256
    batch_size: int = 256
    buffer_size: int = 1_000_000
    utd: float = 0.25
    bf16: bool = False
    """bf16 updates: 2x faster on CPUs with AMX, many times slower on those without
    (docs/performance.md), so fp32 unless a budget was trained in bf16."""
    eval_every: int = 0
    """Validation every this many training episodes (0: none); needed for actor = 'best'
    and for the learning-speed figures."""
    validation_episodes: int = 200
    actor: str = 'final'
    """Which actor of an agent is evaluated: 'final' (policy.pt) or 'best' (best.pt, the
    best on the validation set: never chosen on the test set)."""
    velocity_noise: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)
    vorticity_noise: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5)
    param_conditions: tuple[tuple[str, tuple[float, float]], ...] = ROBUSTNESS
    """Robustness in the flow's parameters: (name, (low, high)) replacing the preset's range
    (the double gyre's, the paper's; not run in a flow without parameters)."""

    def __post_init__(self) -> None:
        if self.actor not in ('final', 'best'):
            raise ValueError(f"budget {self.name}: actor must be 'final' or 'best'")
        if self.actor == 'best' and not self.eval_every:
            raise ValueError(f'budget {self.name}: the best actor needs validation '
                             '(eval_every > 0)')

    def td3_config(self, **overrides: Any) -> TD3Config:
        """The TD3 settings this budget trains with (overrides: e.g. a smaller buffer for a
        measurement)."""
        fields = {'episodes': self.episodes, 'warmup_episodes': self.warmup_episodes,
                  'hidden': self.hidden, 'batch_size': self.batch_size,
                  'buffer_size': self.buffer_size, 'updates_per_step': self.utd,
                  'bf16': self.bf16}
        return TD3Config(**{**fields, **overrides})

    def training(self) -> dict:
        """The fields that decide what is trained (a resume must not change them)."""
        keys = ('episodes', 'warmup_episodes', 'seeds', 'memories', 'hidden', 'batch_size',
                'buffer_size', 'utd', 'bf16', 'eval_every', 'validation_episodes')
        return json.loads(json.dumps({k: getattr(self, k) for k in keys}))


BUDGETS = {
    # The paper's budget: 8,000 episodes, UTD 1/4, the validation-best actor on 5,000 test
    # episodes (enough to order agents 0.02 apart).
    'paper': Budget('paper', 8000, 200, (1, 5, 10), (5, 10, 15), 5000, 5000, 500,
                    eval_every=200, actor='best'),
    # What fits a few hours here, all stages: a round of the 42-agent batch (8 episodes each;
    # 800 batched updates at UTD 1/8) takes 130-190 s with --threads 2 on the 2-core machine,
    # so 600 episodes train in about 2.2 h. Its final actors on the quick 1,000-episode set.
    'cpu': Budget('cpu', 600, 200, (1, 5, 10), (5, 10, 15), 1000, 1000, 200,
                  buffer_size=250_000, utd=0.125, bf16=True),
    'smoke': Budget('smoke', 16, 8, (1,), (5, 10), 12, 4, 6, hidden=32, batch_size=64,
                    buffer_size=20_000, bf16=False, eval_every=8, validation_episodes=6,
                    actor='best', velocity_noise=(0.05,), vorticity_noise=(0.25,),
                    param_conditions=(ROBUSTNESS[3], ROBUSTNESS[4])),
}


def grid_agents(budget: Budget, preset: str, grid: str = 'paper') -> list[AgentSpec]:
    """`paper`: five kinds x {blind, with params} x seeds, plus the memory sweep (blind);
    `blind`: five blind kinds x seeds."""
    if grid not in GRIDS:
        raise ValueError(f'grid {grid!r} is not one of {GRIDS}')
    observed = get_preset(preset).observed
    agents = []
    for kind in KINDS:
        for with_params in (False, True) if grid == 'paper' else (False,):
            memory = 10 if kind in HISTORY else 1
            spec = ObservationSpec(kind, memory, with_params, observed if with_params else ())
            agents += [AgentSpec(spec, s)
                       for s in budget.seeds]
    if grid == 'paper':
        for kind in HISTORY:
            for m in budget.memories:
                if m != 10:
                    agents += [AgentSpec(ObservationSpec(kind, m, False), s)
                               for s in budget.seeds]
    return agents


def group_of(a: AgentSpec) -> str:
    """An agent's label without its seed: the seeds of one group are one agent kind."""
    return a.group


GROUP_BY = ('kind', 'seed')


def training_groups(agents: Sequence[AgentSpec], by: str) -> dict[str, list[AgentSpec]]:
    """The grid split into separately trained batches: one per agent kind (its seeds) or one
    per seed (every kind)."""
    if by not in GROUP_BY:
        raise ValueError(f'group by {by!r}: one of {GROUP_BY}')
    groups: dict[str, list[AgentSpec]] = {}
    for a in agents:
        groups.setdefault(group_of(a) if by == 'kind' else f'seed{a.seed}', []).append(a)
    return groups


def trainer_finished(run_dir: pathlib.Path, agents: Sequence[AgentSpec], episodes: int) -> bool:
    """True when every agent's metrics reach the last episode (the run completed)."""
    for a in agents:
        path = run_dir / a.label / 'metrics.jsonl'
        if not path.exists() or not (run_dir / a.label / 'policy.pt').exists():
            return False
        try:
            rows = read_records(path)
        except ValueError:
            return False
        if not rows or rows[-1].get('episode') != episodes - 1:
            return False
    return True
