"""The settings of the training commands, each a frozen dataclass: one documented field per
setting (the string under a field is its help text) and its range checked in __post_init__.

The CLI turns every field into a flag and a `--config` file key (gyre_trainer.cli.flags), so
a flag, a config file and a Python caller meet the same checks, and an out-of-range value is
refused by name (ConfigError) before anything is allocated. This module imports no torch:
`gyre --help` builds every flag without it.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Iterable

from gyre_agent.contract import constants

MAX_HIDDEN = constants.MAX_HIDDEN
"""The widest hidden layer a config accepts (a 2 x 4096 actor and twin critics are already
about 100 MB of weights and Adam moments per agent); checkpoints meet the same bound."""
MAX_BUFFER = 100_000_000
"""Replay transitions per agent at most (the rings are also checked against free memory)."""
MAX_ENVS = 4096
"""Episodes one agent collects in parallel at most."""


class ConfigError(ValueError):
    """A setting out of its range: names the setting, its value and the range."""

    def __init__(self, owner: str, name: str, value: Any, why: str) -> None:
        self.owner, self.name, self.value, self.why = owner, name, value, why
        super().__init__(f'{owner}.{name}={value!r}: {why}')


def _number(value: Any, integer: bool) -> bool:
    if isinstance(value, bool):
        return False
    if integer:
        return isinstance(value, int)
    return isinstance(value, (int, float)) and math.isfinite(value)


def _bound(x: float) -> str:
    return f'{int(x):,}' if float(x).is_integer() and abs(x) < 1e15 else f'{x:g}'


def check_fields(obj: Any, ranges: dict[str, tuple[float, float] | tuple[float, float, str]],
                 ints: Iterable[str] = (), bools: Iterable[str] = (),
                 strings: Iterable[str] = (), choices: dict[str, Iterable[str]] | None = None
                 ) -> None:
    """Raise ConfigError for the first field of obj outside its rule: numbers in
    ranges[name] = (low, high[, 'open' at the low end]) (finite; integers where named in
    ints), bools, strings, and choices."""
    owner = type(obj).__name__
    ints = set(ints)
    for name in bools:
        if not isinstance(getattr(obj, name), bool):
            raise ConfigError(owner, name, getattr(obj, name), 'must be true or false')
    for name in strings:
        if not isinstance(getattr(obj, name), str):
            raise ConfigError(owner, name, getattr(obj, name), 'must be a string')
    for name, allowed in (choices or {}).items():
        if getattr(obj, name) not in tuple(allowed):
            raise ConfigError(owner, name, getattr(obj, name), f'must be one of {list(allowed)}')
    for name, rule in ranges.items():
        value, low, high = getattr(obj, name), rule[0], rule[1]
        is_int = name in ints
        if not _number(value, is_int):
            raise ConfigError(owner, name, value,
                              'must be an integer' if is_int else 'must be a finite number')
        above = value > low if len(rule) > 2 else value >= low
        if not (above and value <= high):
            lo = '(' if len(rule) > 2 else '['
            raise ConfigError(owner, name, value,
                              f'must be in {lo}{_bound(low)}, {_bound(high)}]')


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """Hyperparameters; defaults are the paper's (Appendix, Table) where it gives them."""

    hidden: int = 256
    """Width of each of the 2 hidden ReLU layers of actor and critics."""
    learning_rate: float = 3e-4
    """Adam step size of actor and critics."""
    batch_size: int = 256
    """Transitions per gradient update (per agent)."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target networks."""
    policy_noise: float = 0.2
    """Std of the target policy smoothing noise (normalised action units)."""
    noise_clip: float = 0.5
    """Clip of the target policy smoothing noise (normalised action units)."""
    policy_delay: int = 2
    """Critic updates per actor (and target) update."""
    exploration_noise: float = 0.2
    """Std of the Gaussian exploration noise added to the actor (normalised units: 1 is the
    action limit, 0.2 m/s)."""
    huber_delta: float = 1.0
    """Threshold of the Huber TD loss of both critics."""
    warmup_episodes: int = 200
    """Episodes of uniform random actions before learning starts."""
    episodes: int = 8000
    """Training episodes per agent (warm-up included)."""
    updates_per_step: float = 0.25
    """Update-to-data ratio: gradient updates per collected env step (paper: not stated).
    1/4 learned the most per CPU-second of 1, 1/4 and 1/8 (results/utd-study)."""
    envs_per_agent: int = 8
    """Episodes each agent collects in parallel (one vector env per agent)."""
    buffer_size: int = 1_000_000
    """Replay capacity per agent (transitions)."""
    bf16: bool = False
    """Run the networks in bf16 (AMX matmuls, fp32 accumulation) on bf16 copies of the fp32
    weights; gradients, Adam and the Polyak averages stay fp32. Fast only where bf16 is native
    (CUDA; CPUs with AVX512-BF16 or AMX): elsewhere a RuntimeWarning says it is slower."""
    bc_alpha: float = 0.0
    """TD3+BC (Fujimoto and Gu, 2021) when > 0 (their 2.5): the actor minimises
    -alpha Q / mean|Q| + (pi(s) - a)^2, for learning from a fixed dataset."""
    warm_start: str = ''
    """A controller (flow_compensating) that acts in the warm-up episodes instead of uniform
    random commands, and that the actor is cloned from when the warm-up ends (behaviour
    cloning, the critics learning its values by TD meanwhile), before TD3 goes on ('' : none).
    Every agent must observe what the controller reads."""
    warm_start_updates: int = 20_000
    """Updates of that cloning (actor: mean squared error to the controller's actions)."""

    def __post_init__(self) -> None:
        check_fields(self, {
            'hidden': (1, MAX_HIDDEN), 'learning_rate': (0, 1, 'open'),
            'batch_size': (1, 65536), 'gamma': (0, 0.9999), 'tau': (0, 1, 'open'),
            'policy_noise': (0, 10), 'noise_clip': (0, 10), 'policy_delay': (1, 1000),
            'exploration_noise': (0, 10), 'huber_delta': (0, 1e6, 'open'),
            'warmup_episodes': (0, 10**8), 'episodes': (1, 10**8),
            'updates_per_step': (0, 64, 'open'), 'envs_per_agent': (1, MAX_ENVS),
            'buffer_size': (self.batch_size, MAX_BUFFER), 'bc_alpha': (0, 1e6),
            'warm_start_updates': (1, 10**8)},
            ints=('hidden', 'batch_size', 'policy_delay', 'warmup_episodes', 'episodes',
                  'envs_per_agent', 'buffer_size', 'warm_start_updates'), bools=('bf16',),
            strings=('warm_start',))


def preset_names() -> tuple[str, ...]:
    from gyre_sim.episodes import PRESETS  # noqa: PLC0415 - numpy only
    return tuple(sorted(PRESETS))


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything besides TD3's hyperparameters that a training run needs."""

    out: str
    """Run folder."""
    preset: str = dataclasses.field(default='paper', metadata={'choices': preset_names})
    """Flow preset the episodes are drawn from."""
    flow: str = dataclasses.field(default='double_gyre', metadata={'metavar': 'FLOW'})
    """The flow: double_gyre, or a CF NetCDF / Zarr file of u, v over (time, y, x)
    (training and validation both run in it; policies record its id and content hash)."""
    eval_every: int = 400
    """Validation every this many episodes per agent (0: never)."""
    eval_episodes: int = 200
    """Episodes of the validation set."""
    checkpoint_minutes: float = 10.0
    """Save train_state.pt at the first round boundary this long after the last save (0:
    every round); always at the end."""
    buffer_in_state: bool = True
    """Keep the replay buffer in train_state.pt (false: a smaller state and an inexact
    resume that refills 2 rounds first)."""
    threads: int = 0
    """torch intra-op threads (0: leave torch's default)."""
    progress: bool = True
    """A progress bar on a terminal, a line every 30 s otherwise."""
    tensorboard: str = dataclasses.field(default='', metadata={'metavar': 'DIR'})
    """Write TensorBoard scalars under this folder, one run per agent ('': none)."""
    device: str = dataclasses.field(default='auto', metadata={'metavar': '{auto,cpu,cuda[:N]}'})
    """Where the networks, replay rings and updates live: cpu, cuda[:N] or auto (the GPU when
    torch sees one). The envs step in numpy on the CPU either way."""
    cuda_graph: bool = True
    """On CUDA, replay the update as a CUDA graph (gyre_trainer.algo.graphs)."""
    fleet: int = 1
    """Robots per fleet: each agent's envs_per_agent episodes are fleets of this many robots
    in one flow, all acting with the agent's one actor (parameter sharing); validation runs
    in fleets too (1: every robot alone, the paper's task)."""
    separation_radius: float = 0.1
    """m: a fleet-mate closer than this costs (gyre_sim.env.Separation)."""
    separation_weight: float = 0.0
    """Weight of the separation term of the reward in fleets (0: none)."""

    def __post_init__(self) -> None:
        check_fields(self, {'eval_every': (0, 10**8), 'eval_episodes': (1, 100_000),
                            'checkpoint_minutes': (0, 10**6), 'threads': (0, 1024),
                            'fleet': (1, MAX_ENVS), 'separation_radius': (0, 100, 'open'),
                            'separation_weight': (0, 1e6)},
                     ints=('eval_every', 'eval_episodes', 'threads', 'fleet'),
                     bools=('buffer_in_state', 'progress', 'cuda_graph'),
                     strings=('out', 'tensorboard', 'device', 'flow'),
                     choices={'preset': preset_names()})
        if not self.out:
            raise ConfigError('RunConfig', 'out', self.out, 'a run folder is needed')
        if self.eval_episodes % self.fleet:
            raise ConfigError('RunConfig', 'eval_episodes', self.eval_episodes,
                              f'must be a multiple of fleet ({self.fleet}): validation runs '
                              'in fleets')
        if self.separation_weight > 0 and self.fleet == 1:
            raise ConfigError('RunConfig', 'separation_weight', self.separation_weight,
                              'needs fleet >= 2 (one robot per flow has nobody to avoid)')


@dataclasses.dataclass(frozen=True)
class OfflineConfig:
    """`gyre train-offline`: TD3 or TD3+BC on the transitions of recorded bags."""

    out: str
    """The checkpoint to write (.pt)."""
    algo: str = dataclasses.field(default='td3bc', metadata={'choices': ('td3', 'td3bc')})
    """td3bc: TD3+BC with --bc-alpha (2.5 unless given); td3: plain TD3 on the data."""
    updates: int = 50_000
    """Gradient updates on the fixed dataset."""
    seed: int = 0
    """Seed of the networks and of the replay sampling."""
    namespace: str = ''
    """Robot namespace inside the bags ('': the root); several, comma-separated, read every
    one's transitions (a fleet's bag: robot_0,robot_1)."""
    preset: str = dataclasses.field(default='paper', metadata={'choices': preset_names})
    """The preset the recordings were made under (the input normalisation)."""
    progress: bool = True
    """A progress bar on a terminal, a line every 30 s otherwise."""
    device: str = dataclasses.field(default='auto', metadata={'metavar': '{auto,cpu,cuda[:N]}'})
    """Torch device of the networks and updates."""
    cuda_graph: bool = True
    """On CUDA, replay the update as a CUDA graph."""

    def __post_init__(self) -> None:
        check_fields(self, {'updates': (1, 10**9), 'seed': (0, 2**63 - 1)},
                     ints=('updates', 'seed'), bools=('progress', 'cuda_graph'),
                     strings=('out', 'namespace', 'device'),
                     choices={'algo': ('td3', 'td3bc'), 'preset': preset_names()})


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """`gyre loop`: collect with the ROS stack, train offline on every recording so far,
    evaluate on the held-out set, redeploy."""

    out: str
    """Folder of the iterations (bags, policies, loop.json)."""
    iterations: int = 3
    """Collect-train-deploy rounds."""
    episodes_per_iteration: int = 10
    """Episodes recorded per iteration."""
    updates: int = 20_000
    """Offline updates per iteration."""
    noise_std: float = 0.04
    """Exploration noise (m/s) of the deployed policy while collecting."""
    eval_episodes: int = 200
    """Held-out episodes evaluated after each iteration."""
    seed: int = 0
    """Seed of the collection episodes, the noise and the networks."""
    preset: str = dataclasses.field(default='paper', metadata={'choices': preset_names})
    """Flow preset of the collection and the evaluation."""
    domain_id: int = -1
    """ROS_DOMAIN_ID of the collection nodes (-1: the exported one, else one of our own)."""

    def __post_init__(self) -> None:
        check_fields(self, {'iterations': (1, 10**4), 'episodes_per_iteration': (1, 10**5),
                            'updates': (1, 10**9), 'noise_std': (0, 0.2),
                            'eval_episodes': (1, 100_000), 'seed': (0, 2**31 - 1),
                            'domain_id': (-1, 101)},
                     ints=('iterations', 'episodes_per_iteration', 'updates', 'eval_episodes',
                           'seed', 'domain_id'), strings=('out',),
                     choices={'preset': preset_names()})
