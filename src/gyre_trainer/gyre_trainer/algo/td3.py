"""TD3 (Fujimoto et al., 2018) for K independent agents as one batched computation.

Every network of every agent is a stack of weights with a leading agent axis; one forward is
a chain of torch.baddbmm calls over all agents (critics: 2K stacked nets), and its backward is
written out in one autograd Function (_StackedMLPFunction). Agents whose observations are
shorter than the widest are zero-padded: padded inputs are zero, so their weights get zero
gradients and Adam leaves them at zero. Each agent keeps its own RNG
(torch.Generator), replay buffer slice and Adam moments (Adam is elementwise), so an agent
trained in a batch follows the same updates as the same agent trained alone.

Actions inside TD3 are in normalised units [-1, 1]; the env command is action * u_max.
Read top to bottom: config, pure loss pieces, batched MLP, the update. The replay buffer is
gyre_trainer.algo.replay; the update replayed as a CUDA graph is gyre_trainer.algo.graphs.

Devices: the networks, targets, Adam moments and the update live on `device`. Every random
draw (initial weights, exploration, warm-up, replay indices, smoothing noise) comes from the
agents' CPU generators, so an agent draws the same numbers on every device and its RNG state
resumes across devices; state_dict() holds CPU tensors only.
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import torch
import torch.nn.functional as F

from gyre_trainer.algo.device import slow_bf16_reason
from gyre_trainer.configs import TD3Config  # noqa: F401 - defined without torch, used here


# ----------------------------------------------------------------------------- pure pieces
def critic_target(reward: torch.Tensor, terminated: torch.Tensor, q1_next: torch.Tensor,
                  q2_next: torch.Tensor, gamma: float) -> torch.Tensor:
    """y = r + gamma (1 - terminated) min(Q1', Q2'). Truncation is not termination: it
    bootstraps (this env only truncates)."""
    return reward + gamma * (1.0 - terminated) * torch.minimum(q1_next, q2_next)


def smoothed_target_action(target_action: torch.Tensor, noise: torch.Tensor,
                           noise_clip: float) -> torch.Tensor:
    """Target policy smoothing: a' = clip(pi'(s') + clip(noise, -c, c), -1, 1)."""
    return (target_action + noise.clamp(-noise_clip, noise_clip)).clamp(-1.0, 1.0)


def huber(pred: torch.Tensor, target: torch.Tensor, delta: float) -> torch.Tensor:
    """Huber TD loss per agent: mean over the batch axis (last), shape (..., B) -> (...)."""
    return F.huber_loss(pred, target, reduction='none', delta=delta).mean(-1)


def actor_loss(q1_of_policy: torch.Tensor) -> torch.Tensor:
    """-Q1(s, pi(s)) averaged over the batch axis (last)."""
    return -q1_of_policy.mean(-1)


def td3_bc_actor_loss(q1_of_policy: torch.Tensor, policy_action: torch.Tensor,
                      data_action: torch.Tensor, alpha: float) -> torch.Tensor:
    """TD3+BC: -lambda Q1(s, pi(s)) + (pi(s) - a)^2 with lambda = alpha / mean|Q| (the
    normaliser is not differentiated), per agent: (K, B) and (K, B, 2) -> (K,)."""
    lam = alpha / q1_of_policy.abs().mean(-1, keepdim=True).detach().clamp_min(1e-6)
    bc = (policy_action - data_action).pow(2).sum(-1)
    return (-lam * q1_of_policy + bc).mean(-1)


@torch.no_grad()
def polyak_update(targets: Sequence[torch.Tensor], sources: Sequence[torch.Tensor],
                  tau: float) -> None:
    """target <- tau source + (1 - tau) target, in place."""
    torch._foreach_lerp_(list(targets), list(sources), tau)


def scale_action(action: torch.Tensor, u_max: float) -> torch.Tensor:
    """Normalised [-1, 1] action -> command in m/s."""
    return action * u_max


# ----------------------------------------------------------------------------- batched MLP
def relu_(h: torch.Tensor) -> torch.Tensor:
    """In-place ReLU. bf16 on the CPU through its int16 bits: a set sign bit (negative, -0,
    -NaN) becomes +0, the same values as relu but for -NaN, without a float pass over the
    tensor (faster on the CPU only; a GPU's relu is one fused pass either way)."""
    if h.dtype == torch.bfloat16 and h.device.type == 'cpu':
        h.view(torch.int16).clamp_min_(0)
        return h
    return h.relu_()


class _StackedMLPFunction(torch.autograd.Function):
    """Forward and backward of a StackedMLP as one autograd node. Written out so that the
    weight gradients go straight into `grads_to` (the fp32 masters' .grad under bf16) in
    their dtype: autograd's version of the same maths makes a zero-filled copy of every
    weight gradient per net slice, and under bf16 a second copy into fp32 buffers
    (docs/performance.md, the batched TD3 update)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, every: int, params: list[torch.Tensor],
                *grads_to: torch.Tensor) -> torch.Tensor:
        if grads_to and every != 1:
            raise ValueError('weight gradients of a net slice (every > 1) are not supported')
        w1, w2, w3, b1, b2, b3 = params if every == 1 else [p[::every] for p in params]
        h1 = relu_(torch.baddbmm(b1, x, w1))
        h2 = relu_(torch.baddbmm(b2, h1, w2))
        ctx.save_for_backward(x, h1, h2)
        ctx.weights = (w1, w2, w3)
        ctx.grad_dtype = grads_to[0].dtype if grads_to else None
        return torch.baddbmm(b3, h2, w3)

    @staticmethod
    def backward(ctx, gy: torch.Tensor):
        x, h1, h2 = ctx.saved_tensors
        w1, w2, w3 = ctx.weights
        gy = gy.to(h2.dtype)
        gh2 = torch.ops.aten.threshold_backward(torch.bmm(gy, w3.mT), h2, 0)
        gh1 = torch.ops.aten.threshold_backward(torch.bmm(gh2, w2.mT), h1, 0)
        gx = torch.bmm(gh1, w1.mT) if ctx.needs_input_grad[0] else None
        grads: list[torch.Tensor | None] = [None] * (len(ctx.needs_input_grad) - 3)
        if grads:
            grads = [g.to(ctx.grad_dtype) for g in (
                torch.bmm(x.mT, gh1), torch.bmm(h1.mT, gh2), torch.bmm(h2.mT, gy),
                gh1.sum(1, keepdim=True), gh2.sum(1, keepdim=True), gy.sum(1, keepdim=True))]
        return (gx, None, None, *grads)


class StackedMLP:
    """`n` independent MLPs in -> hidden -> hidden -> out with stacked weights (n, fan_in,
    fan_out); forward(x: (n, B, in)) -> (n, B, out)."""

    def __init__(self, n: int, fan_ins: Sequence[int], in_width: int, hidden: int, out: int,
                 generators: Sequence[torch.Generator]) -> None:
        self.n, self.in_width, self.hidden, self.out = n, in_width, hidden, out
        widths = [(in_width, hidden), (hidden, hidden), (hidden, out)]
        self.weights = [torch.zeros(n, a, b) for a, b in widths]
        self.biases = [torch.zeros(n, 1, b) for _, b in widths]
        for i in range(n):
            self.init_member(i, fan_ins[i], generators[i])
        for p in self.parameters():
            p.requires_grad_(True)

    def to_(self, device: torch.device) -> 'StackedMLP':
        """Move the weights to `device` (initialised on the CPU: the same on every device)."""
        self.weights = [w.detach().to(device).requires_grad_(w.requires_grad)
                        for w in self.weights]
        self.biases = [b.detach().to(device).requires_grad_(b.requires_grad)
                       for b in self.biases]
        return self

    @torch.no_grad()
    def init_member(self, i: int, fan_in: int, g: torch.Generator) -> None:
        """nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), drawn from g in the
        order weight, bias per layer; padded input rows stay zero."""
        fans = [fan_in, self.hidden, self.hidden]
        rows = [fan_in, self.hidden, self.hidden]
        for w, b, fan, r in zip(self.weights, self.biases, fans, rows):
            bound = 1.0 / math.sqrt(fan)
            w[i].zero_()
            w[i, :r] = (torch.rand(r, w.shape[2], generator=g) * 2 - 1) * bound
            b[i, 0] = (torch.rand(b.shape[2], generator=g) * 2 - 1) * bound

    def parameters(self) -> list[torch.Tensor]:
        return self.weights + self.biases

    def forward(self, x: torch.Tensor, every: int = 1,
                grads_to: Sequence[torch.Tensor] = ()) -> torch.Tensor:
        """every = 2: run only nets 0, 2, 4, ... (x then has n / 2 rows). grads_to: the
        tensors that receive the weight gradients (these weights, or the fp32 masters of a
        low-precision copy; order of parameters()); empty: no weight gradients."""
        return _StackedMLPFunction.apply(x, every, self.parameters(), *grads_to)

    __call__ = forward

    def clone_detached(self, dtype: torch.dtype | None = None) -> 'StackedMLP':
        c = object.__new__(StackedMLP)
        c.n, c.in_width, c.hidden, c.out = self.n, self.in_width, self.hidden, self.out
        c.weights = [w.detach().to(dtype, copy=True) for w in self.weights]
        c.biases = [b.detach().to(dtype, copy=True) for b in self.biases]
        return c


class LowPrecisionCopy:
    """A bf16 copy of an fp32 StackedMLP to run forwards and backwards on: the master keeps
    the fp32 weights that Adam and the Polyak averages update, and receives the gradients
    (StackedMLP.forward's grads_to). Casting once per weight change instead of once per
    forward (what autocast does) halves the casts of a TD3 update."""

    def __init__(self, master: StackedMLP, dtype: torch.dtype) -> None:
        self.master = master
        self.net = master.clone_detached(dtype)

    @torch.no_grad()
    def refresh(self) -> None:
        """Copy the master's current weights in (after an optimiser or Polyak step)."""
        torch._foreach_copy_(self.net.parameters(), self.master.parameters())


# ----------------------------------------------------------------------------- TD3
class BatchedTD3:
    """K TD3 learners. obs_dims[i] is agent i's observation size; inputs are normalised by
    the caller (the policy's fixed loc/scale, applied once when stored) and zero-padded to the
    widest."""

    def __init__(self, cfg: TD3Config, obs_dims: Sequence[int], seeds: Sequence[int],
                 device: torch.device | str = 'cpu', capturable: bool = False) -> None:
        """capturable: Adam keeps its step counts on the device, as a CUDA graph of the
        update needs (gyre_trainer.algo.graphs)."""
        self.cfg = cfg
        self.device = torch.device(device)
        self.k = len(obs_dims)
        self.obs_dims = list(obs_dims)
        self.width = max(obs_dims)
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]
        h = cfg.hidden
        self.actor = StackedMLP(self.k, self.obs_dims, self.width, h, 2, self.generators)
        # Critic i of agent k is net 2k + i; its input is [obs padded to W, action].
        twin_gens = [g for g in self.generators for _ in range(2)]
        twin_fans = [d + 2 for d in self.obs_dims for _ in range(2)]
        self.critic = StackedMLP(2 * self.k, twin_fans, self.width + 2, h, 1, twin_gens)
        self._fix_action_rows(twin_fans)
        self.actor.to_(self.device)
        self.critic.to_(self.device)
        self.actor_target = self.actor.clone_detached()
        self.critic_target = self.critic.clone_detached()
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.learning_rate,
                                          fused=True, capturable=capturable)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.learning_rate,
                                           fused=True, capturable=capturable)
        self.updates = 0
        self.cloning = False
        """Behaviour cloning: the actor step fits the batch's actions (a warm start), the
        critics learn as usual."""
        # bf16: forwards and backwards run on these copies, refreshed after every step.
        self.low: dict[str, LowPrecisionCopy] = {}
        if cfg.bf16:
            reason = slow_bf16_reason(self.device)
            if reason is not None:
                warnings.warn(f'bf16: {reason}', RuntimeWarning, stacklevel=2)
            for name in ('actor', 'critic', 'actor_target', 'critic_target'):
                self.low[name] = LowPrecisionCopy(getattr(self, name), torch.bfloat16)

    @torch.no_grad()
    def _fix_action_rows(self, twin_fans: Sequence[int]) -> None:
        # init_member filled rows [0, d + 2); move the 2 action rows to the end of the padded
        # input so every agent reads its action at columns W, W + 1.
        w1 = self.critic.weights[0]
        for j, fan in enumerate(twin_fans):
            d = fan - 2
            action_rows = w1[j, d:d + 2].clone()
            w1[j, d:d + 2] = 0.0
            w1[j, self.width:self.width + 2] = action_rows

    def _net(self, name: str) -> StackedMLP:
        """The network the computation runs on: the bf16 copy under bf16, else the master."""
        return self.low[name].net if name in self.low else getattr(self, name)

    def _run(self, name: str, x: torch.Tensor, every: int = 1,
             weight_grads: bool = False) -> torch.Tensor:
        """Network `name` on x (cast to its dtype), output in fp32; weight_grads: the master's
        .grad receives the weight gradients."""
        net = self._net(name)
        grads_to = getattr(self, name).parameters() if weight_grads else ()
        return net(x.to(net.weights[0].dtype), every, grads_to).float()

    def _step(self, name: str, opt: torch.optim.Optimizer) -> None:
        opt.step()
        if name in self.low:
            self.low[name].refresh()

    def act(self, obs: torch.Tensor, actor: str = 'actor',
            weight_grads: bool = False) -> torch.Tensor:
        """Deterministic normalised actions (K, n, 2) for normalised obs (K, n, W)."""
        return torch.tanh(self._run(actor, obs, weight_grads=weight_grads))

    def q_values(self, critic: str, obs: torch.Tensor, action: torch.Tensor,
                 weight_grads: bool = False):
        """(Q1, Q2), each (K, B), for obs (K, B, W) and actions (K, B, 2)."""
        # [obs padded to W, action], cast before it is repeated for the twins
        x = torch.cat([obs, action], dim=-1).to(self._net(critic).weights[0].dtype)
        # (2K, B, W + 2): nets 2k, 2k + 1 see agent k (repeat_interleave without its
        # host-side size computation, which a CUDA graph cannot capture)
        x = x.unsqueeze(1).expand(-1, 2, -1, -1).reshape(2 * self.k, *x.shape[1:])
        q = self._run(critic, x, weight_grads=weight_grads).squeeze(-1).view(self.k, 2, -1)
        return q[:, 0], q[:, 1]

    def q1_values(self, critic: str, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q1 (K, B) alone, differentiable in the action only (what the actor loss needs):
        runs half the critic nets."""
        return self._run(critic, torch.cat([obs, action], dim=-1), every=2).squeeze(-1)

    def update(self, batch, noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """One TD3 update of all agents. batch from ReplayBuffer.gather; noise (K, B, 2)
        standard normal from the agents' generators. Returns per-agent losses (K,); the
        actor, its loss and the targets are updated every policy_delay-th call."""
        self.updates += 1
        return self.update_step(batch, noise, self.updates % self.cfg.policy_delay == 0)

    def update_step(self, batch, noise: torch.Tensor, actor_step: bool
                    ) -> dict[str, torch.Tensor]:
        """The computation of one update without the counter: the critics, and with
        actor_step the actor and the targets. Nothing in it waits for the host (a CUDA graph
        captures it)."""
        cfg = self.cfg
        obs, action, reward, next_obs, terminated = batch
        with torch.no_grad():
            next_action = smoothed_target_action(self.act(next_obs, 'actor_target'),
                                                 noise * cfg.policy_noise, cfg.noise_clip)
            q1_next, q2_next = self.q_values('critic_target', next_obs, next_action)
            y = critic_target(reward, terminated, q1_next, q2_next, cfg.gamma)
        q1, q2 = self.q_values('critic', obs, action, weight_grads=True)
        critic_losses = huber(q1, y, cfg.huber_delta) + huber(q2, y, cfg.huber_delta)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_losses.sum().backward()
        self._step('critic', self.critic_opt)
        out = {'critic_loss': critic_losses.detach(), 'q': q1.detach().mean(-1)}
        if actor_step:
            pi = self.act(obs, weight_grads=True)
            q1_pi = self.q1_values('critic', obs, pi)
            if self.cloning:
                actor_losses = (pi - action).pow(2).sum(-1).mean(-1)
            elif cfg.bc_alpha > 0:
                actor_losses = td3_bc_actor_loss(q1_pi, pi, action, cfg.bc_alpha)
            else:
                actor_losses = actor_loss(q1_pi)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_losses.sum().backward()
            self._step('actor', self.actor_opt)
            polyak_update(self.actor_target.parameters(), self.actor.parameters(), cfg.tau)
            polyak_update(self.critic_target.parameters(), self.critic.parameters(), cfg.tau)
            for name in ('actor_target', 'critic_target'):
                if name in self.low:
                    self.low[name].refresh()
            out['actor_loss'] = actor_losses.detach()
        return out

    @torch.no_grad()
    def sync_targets(self) -> None:
        """Targets := the current networks (after a warm start, whose targets trailed)."""
        for target, net in ((self.actor_target, self.actor), (self.critic_target, self.critic)):
            for t, p in zip(target.parameters(), net.parameters()):
                t.copy_(p)
        for name in ('actor_target', 'critic_target'):
            if name in self.low:
                self.low[name].refresh()

    def smoothing_noise(self, batch: int, updates: int) -> torch.Tensor:
        """(updates, K, batch, 2) standard normal, each agent from its own generator."""
        return torch.stack([torch.randn(updates, batch, 2, generator=g)
                            for g in self.generators], dim=1).to(self.device)

    def exploration(self, n: int) -> torch.Tensor:
        """(K, n, 2) standard normal exploration noise."""
        return torch.stack([torch.randn(n, 2, generator=g)
                            for g in self.generators]).to(self.device)

    def uniform_actions(self, n: int) -> torch.Tensor:
        """(K, n, 2) uniform actions in [-1, 1] for the warm-up."""
        return torch.stack([torch.rand(n, 2, generator=g) * 2 - 1
                            for g in self.generators]).to(self.device)

    # -- per-agent export and full state
    def actor_member(self, i: int) -> dict[str, torch.Tensor]:
        """Agent i's actor as an ActorMLP state_dict (net.0, net.2, net.4), unpadded."""
        d = self.obs_dims[i]
        (w1, w2, w3), (b1, b2, b3) = self.actor.weights, self.actor.biases
        return {'net.0.weight': w1[i, :d].detach().T.contiguous().cpu(),
                'net.0.bias': b1[i, 0].detach().cpu().clone(),
                'net.2.weight': w2[i].detach().T.contiguous().cpu(),
                'net.2.bias': b2[i, 0].detach().cpu().clone(),
                'net.4.weight': w3[i].detach().T.contiguous().cpu(),
                'net.4.bias': b3[i, 0].detach().cpu().clone()}

    def state_dict(self) -> dict:
        """The full learner state in CPU tensors (loads on any device)."""
        return {'actor': [p.detach().cpu().clone() for p in self.actor.parameters()],
                'critic': [p.detach().cpu().clone() for p in self.critic.parameters()],
                'actor_target': [p.cpu().clone() for p in self.actor_target.parameters()],
                'critic_target': [p.cpu().clone() for p in self.critic_target.parameters()],
                'actor_opt': to_cpu(self.actor_opt.state_dict()),
                'critic_opt': to_cpu(self.critic_opt.state_dict()),
                'generators': [g.get_state() for g in self.generators],
                'updates': self.updates}

    @torch.no_grad()
    def load_state_dict(self, s: dict) -> None:
        """Load a state_dict() saved on any device (Adam moves its moments to the weights'
        device, and keeps step counts where this optimiser keeps them)."""
        for name in ('actor', 'critic', 'actor_target', 'critic_target'):
            for p, v in zip(getattr(self, name).parameters(), s[name]):
                p.copy_(v)
        self.actor_opt.load_state_dict(s['actor_opt'])
        self.critic_opt.load_state_dict(s['critic_opt'])
        for g, st in zip(self.generators, s['generators']):
            g.set_state(st)
        self.updates = int(s['updates'])
        for low in self.low.values():
            low.refresh()


def to_cpu(obj):
    """A nested dict / list with every tensor copied to the CPU (copies: a state loaded from
    it must not share Adam's moments with the learner it came from)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu().clone()
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_cpu(v) for v in obj)
    return obj
