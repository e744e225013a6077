"""What online and offline training share: an agent of a batch, its fixed input
normalisation, the padded batch of observations, and the export of one agent as a Policy."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from gyre_agent.contract.constants import U_MAX
from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import ActorMLP, Policy, normalisation
from gyre_trainer.algo.td3 import BatchedTD3


def agent_normalisation(specs, preset) -> tuple[np.ndarray, np.ndarray]:
    """Padded (K, W) loc and scale of the policies' fixed input normalisation."""
    width = max(s.dim for s in specs)
    loc = np.zeros((len(specs), width), np.float32)
    scale = np.ones((len(specs), width), np.float32)
    for i, spec in enumerate(specs):
        lo, sc = normalisation(spec, preset.strength, preset.param_normalisation)
        loc[i, :spec.dim], scale[i, :spec.dim] = lo, sc
    return loc, scale


def normalise(obs_list: Sequence[np.ndarray], loc: np.ndarray, scale: np.ndarray) -> torch.Tensor:
    """Per-agent float32 obs (n, d_i) -> normalised, zero-padded (K, n, W) tensor."""
    k, width = loc.shape
    n = obs_list[0].shape[0]
    out = np.zeros((k, n, width), np.float32)
    for i, o in enumerate(obs_list):
        d = o.shape[1]
        out[i, :, :d] = (o - loc[i, :d]) / scale[i, :d]
    return torch.from_numpy(out)


def export_policy(td3: BatchedTD3, i: int, spec: ObservationSpec, loc: np.ndarray,
                  scale: np.ndarray, metadata: dict) -> Policy:
    """Agent i of a batch as a standalone Policy (the checkpoint format of docs/design.md)."""
    hidden = (td3.cfg.hidden, td3.cfg.hidden)
    actor = ActorMLP(spec.dim, hidden, U_MAX)
    state = td3.actor_member(i)
    state['obs_loc'] = torch.from_numpy(loc[:spec.dim].copy())
    state['obs_scale'] = torch.from_numpy(scale[:spec.dim].copy())
    actor.load_state_dict(state)
    return Policy(spec, actor, metadata, hidden)


def env_seeds(agent_seed: int, n: int) -> list[int]:
    """Per-env seeds of an agent: one-word ints from SeedSequence([seed, i]) (never the
    three-word held-out stream)."""
    return [int(np.random.SeedSequence([agent_seed, i]).generate_state(1)[0]) for i in range(n)]
