"""Replay memory of K agents that collect in lockstep: one preallocated ring per agent."""
from __future__ import annotations

from typing import Sequence

import torch


class ReplayBuffer:
    """Preallocated tensors (K, capacity, ...): one ring per agent, written in lockstep."""

    def __init__(self, k: int, capacity: int, obs_width: int) -> None:
        self.k, self.capacity = k, capacity
        self.obs = torch.zeros(k, capacity, obs_width)
        self.next_obs = torch.zeros(k, capacity, obs_width)
        self.action = torch.zeros(k, capacity, 2)
        self.reward = torch.zeros(k, capacity)
        self.terminated = torch.zeros(k, capacity)
        self.pos = 0
        self.size = 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        """Append n transitions per agent: obs (K, n, W), action (K, n, 2), reward (K, n)."""
        n = obs.shape[1]
        idx = (torch.arange(n) + self.pos) % self.capacity
        self.obs[:, idx] = obs
        self.action[:, idx] = action
        self.reward[:, idx] = reward
        self.next_obs[:, idx] = next_obs
        self.terminated[:, idx] = terminated
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample_indices(self, generators: Sequence[torch.Generator], batch: int,
                       updates: int) -> torch.Tensor:
        """(updates, K, batch) indices, each agent from its own generator."""
        return torch.stack([torch.randint(self.size, (updates, batch), generator=g)
                            for g in generators], dim=1)

    def gather(self, idx: torch.Tensor):
        """Batches for indices (K, B): obs (K, B, W), action, reward (K, B), ..."""
        k, b = idx.shape
        flat = (idx + (torch.arange(k) * self.capacity)[:, None]).reshape(-1)

        def take(t: torch.Tensor) -> torch.Tensor:
            return t.view(k * self.capacity, -1).index_select(0, flat).view(k, b, -1)

        return (take(self.obs), take(self.action), take(self.reward).view(k, b),
                take(self.next_obs), take(self.terminated).view(k, b))

    def state_dict(self) -> dict:
        n = self.size
        return {'obs': self.obs[:, :n].clone(), 'next_obs': self.next_obs[:, :n].clone(),
                'action': self.action[:, :n].clone(), 'reward': self.reward[:, :n].clone(),
                'terminated': self.terminated[:, :n].clone(), 'pos': self.pos, 'size': n}

    def load_state_dict(self, s: dict) -> None:
        n = s['size']
        for name in ('obs', 'next_obs', 'action', 'reward', 'terminated'):
            getattr(self, name)[:, :n] = s[name]
        self.pos, self.size = s['pos'], n
