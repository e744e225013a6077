"""Replay memory of K agents that collect in lockstep: one preallocated ring per agent, on the
device the update runs on; indices are drawn from the agents' CPU generators."""
from __future__ import annotations

from typing import Sequence

import torch


def ring_bytes(k: int, capacity: int, obs_width: int) -> int:
    """Bytes of the rings of K agents (float32 obs, next obs, action, reward, terminated)."""
    return 4 * k * capacity * (2 * obs_width + 4)


def available_memory() -> int | None:
    """Bytes the kernel says can be allocated without swapping (MemAvailable; None where
    /proc/meminfo does not say)."""
    try:
        with open('/proc/meminfo') as f:
            for line in f:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_fits(k: int, capacity: int, obs_width: int, device: torch.device) -> None:
    """ValueError before allocating rings that the machine's free memory cannot hold (on the
    CPU: MemAvailable, leaving a fifth of it)."""
    need = ring_bytes(k, capacity, obs_width)
    free = available_memory() if device.type == 'cpu' else None
    if free is not None and need > 0.8 * free:
        raise ValueError(f'replay of {k} agents x {capacity:,} transitions x {obs_width} '
                         f'observation floats needs {need / 2**30:.1f} GiB, and this machine '
                         f'has {free / 2**30:.1f} GiB free: lower --buffer-size (or --episodes, '
                         'which bounds it)')


class ReplayBuffer:
    """Preallocated tensors (K, capacity, ...): one ring per agent, written in lockstep."""

    def __init__(self, k: int, capacity: int, obs_width: int,
                 device: torch.device | str = 'cpu') -> None:
        check_fits(k, capacity, obs_width, torch.device(device))
        self.k, self.capacity = k, capacity
        self.device = torch.device(device)
        zeros = dict(device=self.device)
        self.obs = torch.zeros(k, capacity, obs_width, **zeros)
        self.next_obs = torch.zeros(k, capacity, obs_width, **zeros)
        self.action = torch.zeros(k, capacity, 2, **zeros)
        self.reward = torch.zeros(k, capacity, **zeros)
        self.terminated = torch.zeros(k, capacity, **zeros)
        # row offset of each agent's ring in the flattened (K * capacity) view
        self._offsets = (torch.arange(k, device=self.device) * capacity)[:, None]
        self.pos = 0
        self.size = 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        """Append n transitions per agent: obs (K, n, W), action (K, n, 2), reward (K, n)."""
        n = obs.shape[1]
        idx = (torch.arange(n, device=self.device) + self.pos) % self.capacity
        dev = self.device
        self.obs[:, idx] = obs.to(dev)
        self.action[:, idx] = action.to(dev)
        self.reward[:, idx] = reward.to(dev)
        self.next_obs[:, idx] = next_obs.to(dev)
        self.terminated[:, idx] = terminated.to(dev)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample_indices(self, generators: Sequence[torch.Generator], batch: int,
                       updates: int) -> torch.Tensor:
        """(updates, K, batch) indices, each agent from its own generator, on the device."""
        return torch.stack([torch.randint(self.size, (updates, batch), generator=g)
                            for g in generators], dim=1).to(self.device)

    def gather(self, idx: torch.Tensor):
        """Batches for indices (K, B): obs (K, B, W), action, reward (K, B), ... Nothing
        here waits for the host (a CUDA graph of the update captures it)."""
        k, b = idx.shape
        flat = (idx + self._offsets).reshape(-1)

        def take(t: torch.Tensor) -> torch.Tensor:
            return t.view(k * self.capacity, -1).index_select(0, flat).view(k, b, -1)

        return (take(self.obs), take(self.action), take(self.reward).view(k, b),
                take(self.next_obs), take(self.terminated).view(k, b))

    def state_dict(self) -> dict:
        """The filled part in CPU tensors (loads on any device)."""
        n = self.size
        return {'obs': self.obs[:, :n].cpu().clone(),
                'next_obs': self.next_obs[:, :n].cpu().clone(),
                'action': self.action[:, :n].cpu().clone(),
                'reward': self.reward[:, :n].cpu().clone(),
                'terminated': self.terminated[:, :n].cpu().clone(), 'pos': self.pos, 'size': n}

    def load_state_dict(self, s: dict) -> None:
        n = s['size']
        for name in ('obs', 'next_obs', 'action', 'reward', 'terminated'):
            getattr(self, name)[:, :n] = s[name]
        self.pos, self.size = s['pos'], n
