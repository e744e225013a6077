"""Offline training from recorded transitions (`gyre train-offline`): TD3, or TD3+BC
(Fujimoto and Gu, 2021) for a fixed dataset collected by another policy."""
from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Sequence

import numpy as np
import torch

from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import Policy
from gyre_sim.episodes import get_preset
from gyre_agent.contract.constants import U_MAX
from gyre_trainer.algo.device import resolve_device
from gyre_trainer.algo.graphs import UpdateStep
from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import BatchedTD3, TD3Config
from gyre_trainer.data.dataset import Transitions, build_transitions
from gyre_trainer.data.mcap import read_messages
from gyre_trainer.progress import progress as make_progress
from gyre_trainer.training.agents import agent_normalisation, export_policy, normalise


def load_transitions(bags: Sequence[str], spec: ObservationSpec, namespace: str = ''
                     ) -> tuple[Transitions, dict]:
    """Transitions of every bag (each bag, or folder of split parts, is its own stream: stamps
    start again in every recording) and of every robot namespace of the comma-separated
    `namespace` ('' : the root), concatenated."""
    parts, report = [], {'episodes_complete': 0, 'skipped': []}
    for bag in bags:
        for ns in namespace.split(','):
            trans, rep = build_transitions(read_messages([bag]), [spec], ns.strip())
            parts.append(trans[0])
            report['episodes_complete'] += rep['episodes_complete']
            report['skipped'] += [dict(s, bag=str(bag), namespace=ns) for s in rep['skipped']]
    data = Transitions.concatenate(parts)
    if len(data) == 0:
        raise ValueError(f'no complete episode in {list(bags)} ({report["skipped"]})')
    return data, report


def train_offline(data: Transitions, cfg: TD3Config, updates: int, seed: int,
                  preset: str = 'paper', metadata: dict | None = None,
                  progress: bool = False, device: str = 'cpu',
                  cuda_graph: bool = True) -> Policy:
    """`updates` TD3 (cfg.bc_alpha = 0) or TD3+BC updates on a fixed dataset, on `device`
    (cpu, cuda[:N], auto; on CUDA replayed as a CUDA graph unless cuda_graph is False).
    Refuses a dataset with a non-finite value, and never returns an actor with non-finite
    weights."""
    spec = data.spec
    for name in ('obs', 'next_obs', 'action', 'reward'):
        if not np.isfinite(getattr(data, name)).all():
            raise ValueError(f'the dataset holds non-finite {name} values: nothing trains on '
                             'them (the dataset builder skips such episodes)')
    p = get_preset(preset)
    loc, scale = agent_normalisation([spec], p)
    dev = resolve_device(device)
    graph = dev.type == 'cuda' and cuda_graph
    td3 = BatchedTD3(cfg, [spec.dim], [seed], dev, capturable=graph)
    buf = ReplayBuffer(1, max(len(data), cfg.batch_size), spec.dim, dev)
    update = UpdateStep(td3, buf, graph)
    buf.add(normalise([data.obs], loc, scale), torch.from_numpy(
        (data.action / U_MAX).astype(np.float32))[None],
        torch.from_numpy(data.reward.astype(np.float32))[None],
        normalise([data.next_obs], loc, scale),
        torch.from_numpy(data.terminated.astype(np.float32))[None])
    t0 = time.perf_counter()
    chunk = 256
    done = 0
    bar = make_progress(updates, 'train-offline', 'updates', progress)
    while done < updates:
        n = min(chunk, updates - done)
        idx = buf.sample_indices(td3.generators, cfg.batch_size, n)
        noise = td3.smoothing_noise(cfg.batch_size, n)
        for u in range(n):
            update(idx[u], noise[u])
        done += n
        if bar is not None:
            bar.update(n)
    if bar is not None:
        bar.close()
    meta = {'name': f'offline_{"td3bc" if cfg.bc_alpha else "td3"}_{spec.kind}',
            'seed': seed, 'preset': p.name, 'config': dataclasses.asdict(cfg),
            'updates': updates, 'transitions': len(data),
            'train_seconds': time.perf_counter() - t0, **(metadata or {})}
    return export_policy(td3, 0, spec, loc[0], scale[0], meta)


def save(policy: Policy, out: str | pathlib.Path) -> pathlib.Path:
    out = pathlib.Path(out)
    policy.save(out)
    return out
