"""One TD3 update of all agents from static index and noise tensors, replayed as a CUDA graph.

At gyre's network sizes a batched update on a GPU is bound by kernel launches (some sixty per
update, each a few microseconds of work); a CUDA graph launches the whole update at once. There
are two graphs: the critic update, and the critic + actor + target update of every
policy_delay-th step. The replay gather runs inside the graph (the ring is preallocated, so its
address is fixed); the indices and the smoothing noise are drawn from the agents' CPU
generators and copied into the graph's input tensors, one transfer per update.

Capture needs warm-up runs first (Adam creates its moments, cuBLAS its workspaces). They run
on the learner's real tensors, so UpdateStep puts back a snapshot of every weight, target and
Adam moment afterwards: capturing changes no number of the training.

With graph=False (the CPU, or --no-cuda-graph) the same object runs the same update eagerly,
so the tests on the CPU run the code the GPU replays, all but the capture itself.
"""
from __future__ import annotations

import contextlib

import torch

from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import BatchedTD3

WARMUP_RUNS = 2
"""Eager updates before a capture (the CUDA graph documentation's whole-network example uses a
few on a side stream)."""


class UpdateStep:
    """Callable (idx (K, B), noise (K, B, 2)) -> per-agent losses: td3.update on the batch the
    indices pick from `buffer`. graph=True: replayed as CUDA graphs (learner on CUDA only);
    the returned tensors are then the graph's outputs, overwritten by the next replay."""

    def __init__(self, td3: BatchedTD3, buffer: ReplayBuffer, graph: bool) -> None:
        if graph and td3.device.type != 'cuda':
            raise ValueError(f'a CUDA graph of the update needs the learner on a CUDA device, '
                             f'not {td3.device}')
        if graph and not all(g['capturable'] for opt in (td3.actor_opt, td3.critic_opt)
                             for g in opt.param_groups):
            raise ValueError('a CUDA graph of the update needs BatchedTD3(capturable=True)')
        if buffer.device != td3.device:
            raise ValueError(f'the replay buffer is on {buffer.device}, the learner on '
                             f'{td3.device}')
        self.td3, self.buffer, self.graph = td3, buffer, graph
        b = td3.cfg.batch_size
        self.idx = torch.zeros(td3.k, b, dtype=torch.long, device=td3.device)
        self.noise = torch.zeros(td3.k, b, 2, device=td3.device)
        self.graphs: dict[bool, torch.cuda.CUDAGraph] = {}
        self.outputs: dict[bool, dict[str, torch.Tensor]] = {}

    def __call__(self, idx: torch.Tensor, noise: torch.Tensor) -> dict[str, torch.Tensor]:
        self.idx.copy_(idx, non_blocking=True)
        self.noise.copy_(noise, non_blocking=True)
        td3 = self.td3
        td3.updates += 1
        actor_step = td3.updates % td3.cfg.policy_delay == 0
        if not self.graph:
            return td3.update_step(self.buffer.gather(self.idx), self.noise, actor_step)
        if actor_step not in self.graphs:
            self.capture(actor_step)
        self.graphs[actor_step].replay()
        return self.outputs[actor_step]

    def capture(self, actor_step: bool) -> None:
        """Warm up, put the state back, capture the update of this kind as a graph."""
        self.warm_up(actor_step)
        td3 = self.td3
        for opt in (td3.actor_opt, td3.critic_opt):
            opt.zero_grad(set_to_none=True)  # the graph allocates its own gradients
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            out = td3.update_step(self.buffer.gather(self.idx), self.noise, actor_step)
        self.graphs[actor_step], self.outputs[actor_step] = graph, out

    def warm_up(self, actor_step: bool, runs: int = WARMUP_RUNS) -> None:
        """`runs` eager updates of this kind (on a side stream on CUDA), then every weight,
        target and Adam moment as before them (moments Adam created meanwhile: zero, which
        is what a fresh Adam starts from)."""
        td3 = self.td3
        saved = self._snapshot()
        side = contextlib.nullcontext()
        if td3.device.type == 'cuda':
            stream = torch.cuda.Stream(device=td3.device)
            stream.wait_stream(torch.cuda.current_stream(td3.device))
            side = torch.cuda.stream(stream)
        with side:
            for _ in range(runs):
                td3.update_step(self.buffer.gather(self.idx), self.noise, actor_step)
        if td3.device.type == 'cuda':
            torch.cuda.current_stream(td3.device).wait_stream(stream)
        self._restore(saved)

    def _tensors(self) -> list[torch.Tensor]:
        td3 = self.td3
        return [*td3.actor.parameters(), *td3.critic.parameters(),
                *td3.actor_target.parameters(), *td3.critic_target.parameters()]

    @torch.no_grad()
    def _snapshot(self) -> dict:
        opts = {}
        for name in ('actor_opt', 'critic_opt'):
            opt = getattr(self.td3, name)
            opts[name] = {id(p): {k: v.clone() for k, v in st.items()
                                  if isinstance(v, torch.Tensor)}
                          for p, st in opt.state.items()}
        return {'tensors': [t.detach().clone() for t in self._tensors()], 'opts': opts}

    @torch.no_grad()
    def _restore(self, saved: dict) -> None:
        for t, v in zip(self._tensors(), saved['tensors']):
            t.copy_(v)
        for name, states in saved['opts'].items():
            for p, st in getattr(self.td3, name).state.items():
                before = states.get(id(p), {})
                for k, v in st.items():
                    if isinstance(v, torch.Tensor):
                        v.copy_(before[k]) if k in before else v.zero_()
        for low in self.td3.low.values():
            low.refresh()
        for opt in (self.td3.actor_opt, self.td3.critic_opt):
            opt.zero_grad(set_to_none=True)
