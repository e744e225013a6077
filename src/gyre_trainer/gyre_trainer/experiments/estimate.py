"""Wall-time estimates of training runs, from a few timed updates and env steps (`gyre train
--estimate`, `gyre experiment --estimate`): a run's hours on this machine, a grid's as one batch
and as Ray groups on clusters of equal workers."""
from __future__ import annotations

import dataclasses
import tempfile
import time
from typing import Any, Callable, Sequence

import numpy as np
import torch

from gyre_agent.contract.constants import HORIZON, U_MAX
from gyre_sim.episodes import heldout_episodes
from gyre_trainer.algo.device import resolve_device
from gyre_trainer.configs import TD3Config
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.budgets import BUDGETS, GROUP_BY, grid_agents, training_groups
from gyre_trainer.labels import AgentSpec
from gyre_trainer.training.online import RunConfig, Trainer


def fleet_settings(run: RunConfig) -> dict:
    """The RunConfig fields of fleets, for the scratch runs that time a run like it."""
    return {'fleet': run.fleet, 'separation_radius': run.separation_radius,
            'separation_weight': run.separation_weight}


WARMUP_UPDATES = 3
"""Updates run before timing: the first ones allocate and (on CUDA) capture graphs."""
BLOCK = 5
"""Updates (env steps) per timed block: the median block is the figure, so that a few slow
blocks (another process's burst on a shared machine) do not move the projection; a block,
not one update, so that CUDA still queues its kernels as the trainer lets it."""


def median_block_seconds(run_one: Callable[[int], object], count: int,
                         sync: Callable[[], object]) -> float:
    """Seconds per call of run_one(i), i = 0 .. count - 1, as the median over blocks of
    BLOCK calls."""
    per_block = []
    for start in range(0, count, BLOCK):
        n = min(BLOCK, count - start)
        t0 = time.perf_counter()
        for i in range(start, start + n):
            run_one(i)
        sync()
        per_block.append((time.perf_counter() - t0) / n)
    return float(np.median(per_block))


def measure_batch(agents: Sequence[AgentSpec], cfg: TD3Config, preset: str, device: str,
                  updates: int = 30, steps: int = 50,
                  fleet: dict | None = None) -> tuple[float, float]:
    """Seconds per batched update and per env step (action and step of every env) of
    `agents` trained as one batch with `cfg` on `device`, as the trainer runs them (the
    median over blocks of BLOCK)."""
    cfg = dataclasses.replace(cfg, buffer_size=max(cfg.batch_size, 10_000))
    tr = Trainer(agents, cfg, RunConfig(out='/nonexistent', preset=preset, eval_every=0,
                                        progress=False, device=device, **(fleet or {})))
    sync = torch.cuda.synchronize if tr.device.type == 'cuda' else (lambda: None)
    tr.buffer.size = tr.buffer.capacity  # zeros are as fast to learn from as data
    n = WARMUP_UPDATES + updates
    idx = tr.buffer.sample_indices(tr.td3.generators, cfg.batch_size, n)
    noise = tr.td3.smoothing_noise(cfg.batch_size, n)
    for u in range(WARMUP_UPDATES):
        tr.update(idx[u], noise[u])
    sync()
    per_update = median_block_seconds(
        lambda u: tr.update(idx[WARMUP_UPDATES + u], noise[WARMUP_UPDATES + u]), updates, sync)
    tr.envs.reset([[a.seed] * cfg.envs_per_agent for a in agents])
    obs = tr._normalise(tr.envs.observe())

    def step(_: int) -> None:
        nonlocal obs
        with torch.no_grad():
            acts = tr.td3.act(obs).cpu().numpy()
        obs = tr._normalise(tr.envs.step(acts * U_MAX)[0])

    return per_update, median_block_seconds(step, steps, lambda: None)


def training_hours(cfg: TD3Config, per_update: float, per_step: float) -> float:
    """Training wall time of a batch from its seconds per update and per env step: every
    round steps the envs HORIZON times; rounds after the warm-up add utd updates per
    collected step of each env."""
    n = cfg.envs_per_agent
    rounds = cfg.episodes // n
    train_rounds = rounds - cfg.warmup_episodes // n
    return (rounds * HORIZON * per_step + train_rounds * HORIZON * n
            * cfg.updates_per_step * per_update) / 3600


def makespan(hours: Sequence[float], workers: int) -> float:
    """Wall time of independent tasks on `workers` equal workers, longest first to the
    least loaded worker (what a scheduler that starts tasks as workers free up achieves)."""
    loads = [0.0] * workers
    for h in sorted(hours, reverse=True):
        loads[loads.index(min(loads))] += h
    return max(loads)


def validation_hours(agents: Sequence[AgentSpec], cfg: TD3Config, preset: str,
                     eval_every: int, eval_episodes: int, fleet: dict | None = None) -> float:
    """Wall time of the periodic validation of a run: one agent's validation measured
    (an untrained actor: the episodes run to the horizon either way), times the agents and
    the validations of the run."""
    if not eval_every:
        return 0.0
    small = dataclasses.replace(cfg, buffer_size=cfg.batch_size)
    tr = Trainer(agents[:1], small, RunConfig(out='/nonexistent', preset=preset, eval_every=0,
                                              progress=False, **(fleet or {})))
    t0 = time.perf_counter()
    evaluate(tr.policy_of(0), preset, pinned=heldout_episodes(eval_episodes, preset,
                                                              name='validation'),
             fleet=tr.run.fleet, separation=tr.separation)
    return (time.perf_counter() - t0) * len(agents) * (cfg.episodes // eval_every) / 3600


def measure_slice(agents: Sequence[AgentSpec], cfg: TD3Config, preset: str, device: str,
                  episodes: int, fleet: dict | None = None) -> dict:
    """Train the batch for real for `episodes` episodes (half of them warm-up) in a scratch
    folder; median seconds of a warm-up round and of a training round, and the projection of
    the whole run (cfg) from them."""
    n = cfg.envs_per_agent
    episodes = max(2 * n, episodes - episodes % (2 * n))
    part = dataclasses.replace(cfg, episodes=episodes, warmup_episodes=episodes // 2)
    with tempfile.TemporaryDirectory(prefix='gyre-slice-') as tmp:
        tr = Trainer(agents, part, RunConfig(out=tmp, preset=preset, eval_every=0,
                                             checkpoint_minutes=1e9, buffer_in_state=False,
                                             progress=False, device=device,
                                             **(fleet or {})))
        t0 = time.perf_counter()
        tr.train()
        wall = time.perf_counter() - t0
    warm = float(np.median([s for w, s in tr.round_seconds if w]))
    train = float(np.median([s for w, s in tr.round_seconds if not w]))
    rounds = cfg.episodes // n
    warm_rounds = cfg.warmup_episodes // n
    return {'episodes': episodes, 'wall_s': wall, 's_per_warmup_round': warm,
            's_per_training_round': train,
            'training_hours': (warm_rounds * warm + (rounds - warm_rounds) * train) / 3600}


def estimate_run(agents: Sequence[AgentSpec], cfg: TD3Config, run: RunConfig,
                 updates: int = 30, steps: int = 50, slice_episodes: int = 0) -> dict:
    """The wall time of one `gyre train` run (these agents as one batch with cfg and run's
    preset, device and validation) on this machine, from a few timed updates and env steps
    (slice_episodes > 0: also from that many episodes trained for real)."""
    if run.threads:
        torch.set_num_threads(run.threads)
    fleet = fleet_settings(run)
    per_update, per_step = measure_batch(agents, cfg, run.preset, run.device, updates, steps,
                                         fleet)
    out: dict[str, Any] = {
        'agents': [a.label for a in agents], 'episodes': cfg.episodes,
        'updates_per_step': cfg.updates_per_step,
        'device': str(resolve_device(run.device)),
        'threads': torch.get_num_threads(),
        'ms_per_batched_update': 1e3 * per_update,
        'ms_per_env_step_all_agents': 1e3 * per_step,
        'training_hours': training_hours(cfg, per_update, per_step),
        'validation_hours': validation_hours(agents, cfg, run.preset, run.eval_every,
                                             run.eval_episodes, fleet)}
    if slice_episodes:
        out['slice'] = measure_slice(agents, cfg, run.preset, run.device, slice_episodes,
                                     fleet)
    out['total_hours'] = (out.get('slice', out)['training_hours'] + out['validation_hours'])
    return out


def estimate_wall_time(budget: str, preset: str = 'paper', updates: int = 30,
                       steps: int = 50, threads: int = 0, grid: str = 'paper',
                       devices: Sequence[str] | None = None,
                       workers: Sequence[int] | None = None,
                       slice_episodes: int = 0) -> dict:
    """Measure a few batched updates and env steps and project the training wall time: the
    whole grid as one batch on each device (default: cpu, and cuda when torch sees one), and
    the grid as Ray groups (by kind and by seed, each group measured as its own batch) on
    clusters of `workers` workers, each as fast as this machine on that device. The
    periodic validation (CPU) comes on top. slice_episodes > 0: also train the whole grid for
    that many episodes for real and project from its measured rounds."""
    if threads:
        torch.set_num_threads(threads)
    b = BUDGETS[budget]
    cfg = b.td3_config()
    agents = grid_agents(b, preset, grid)
    if devices is None:
        devices = ['cpu'] + (['cuda'] if torch.cuda.is_available() else [])
    out: dict[str, Any] = {'agents': len(agents), 'budget': b.name, 'grid': grid,
                           'budget_eval_every': b.eval_every,
                           'cuda_available': torch.cuda.is_available(),
                           'threads': torch.get_num_threads(), 'devices': {}, 'ray': {},
                           'validation_hours': validation_hours(agents, cfg, preset,
                                                                b.eval_every,
                                                                b.validation_episodes)}
    for device in devices:
        per_update, per_step = measure_batch(agents, cfg, preset, device, updates, steps)
        out['devices'][device] = {
            'ms_per_batched_update': 1e3 * per_update,
            'ms_per_agent_update': 1e3 * per_update / len(agents),
            'ms_per_env_step_all_agents': 1e3 * per_step,
            'training_hours': training_hours(cfg, per_update, per_step)}
        if slice_episodes:
            out['devices'][device]['slice'] = measure_slice(agents, cfg, preset, device,
                                                            slice_episodes)
        for by in GROUP_BY:
            groups = training_groups(agents, by)
            hours = {g: training_hours(cfg, *measure_batch(m, cfg, preset, device, updates,
                                                           steps))
                     for g, m in groups.items()}
            ns = sorted(set(workers or (1, 4, len(groups))))
            out['ray'].setdefault(device, {})[by] = {
                'groups': len(groups), 'group_hours': hours,
                'workers': {n: makespan(list(hours.values()), n) for n in ns}}
    return out
