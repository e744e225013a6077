"""The readable manual of the batched TD3: one agent of BatchedTD3 (stacked weights, a
hand-written backward, zero-padded inputs, fused Adam) takes the same update as the plain
single-agent TD3 below, written with nn.Sequential as CleanRL writes it (allclose)."""
import copy

import pytest
import torch
from torch import nn

from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import BatchedTD3, TD3Config


class PlainTD3:
    """TD3 (Fujimoto et al., 2018) for one agent, the textbook way."""

    def __init__(self, actor: nn.Module, q1: nn.Module, q2: nn.Module, cfg: TD3Config) -> None:
        self.cfg = cfg
        self.actor, self.q1, self.q2 = actor, q1, q2
        self.actor_t, self.q1_t, self.q2_t = (copy.deepcopy(m) for m in (actor, q1, q2))
        self.actor_opt = torch.optim.Adam(actor.parameters(), lr=cfg.learning_rate)
        self.critic_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()],
                                           lr=cfg.learning_rate)
        self.updates = 0

    def update(self, obs, action, reward, next_obs, terminated, noise) -> None:
        cfg = self.cfg
        with torch.no_grad():  # target: clipped double Q with target policy smoothing
            smoothing = (noise * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
            next_action = (torch.tanh(self.actor_t(next_obs)) + smoothing).clamp(-1, 1)
            x = torch.cat([next_obs, next_action], -1)
            q_next = torch.minimum(self.q1_t(x), self.q2_t(x)).squeeze(-1)
            y = reward + cfg.gamma * (1 - terminated) * q_next
        x = torch.cat([obs, action], -1)
        loss = sum(nn.functional.huber_loss(q(x).squeeze(-1), y, delta=cfg.huber_delta)
                   for q in (self.q1, self.q2))
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()
        self.updates += 1
        if self.updates % cfg.policy_delay == 0:  # delayed actor and target updates
            pi = torch.tanh(self.actor(obs))
            actor_loss = -self.q1(torch.cat([obs, pi], -1)).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            with torch.no_grad():
                for net, target in ((self.actor, self.actor_t), (self.q1, self.q1_t),
                                    (self.q2, self.q2_t)):
                    for p, pt in zip(net.parameters(), target.parameters()):
                        pt.lerp_(p, cfg.tau)


def mlp(stacked, net: int, rows: list[int]) -> nn.Sequential:
    """Net `net` of a StackedMLP as nn.Sequential; rows: the input rows the agent uses (its
    observation, and for a critic the action's two rows at the end of the padded input)."""
    (w1, w2, w3), (b1, b2, b3) = stacked.weights, stacked.biases
    layers = [nn.Linear(len(rows), w1.shape[2]), nn.ReLU(), nn.Linear(*w2.shape[1:]),
              nn.ReLU(), nn.Linear(*w3.shape[1:])]
    with torch.no_grad():
        for layer, w, b in zip(layers[::2], (w1[net, rows], w2[net], w3[net]),
                               (b1[net, 0], b2[net, 0], b3[net, 0])):
            layer.weight.copy_(w.T)
            layer.bias.copy_(b)
    return nn.Sequential(*layers)


@pytest.mark.parametrize('agent', [0, 1])
def test_one_agent_of_the_batch_takes_the_plain_td3_update(agent):
    cfg = TD3Config(hidden=32, batch_size=16, huber_delta=0.7)
    dims = [5, 3]  # agent 1's observation is zero-padded to the batch's width 5
    td3 = BatchedTD3(cfg, dims, seeds=[3, 4])
    width, d = max(dims), dims[agent]
    obs_rows = list(range(d))
    critic_rows = obs_rows + [width, width + 1]
    plain = PlainTD3(mlp(td3.actor, agent, obs_rows), mlp(td3.critic, 2 * agent, critic_rows),
                     mlp(td3.critic, 2 * agent + 1, critic_rows), cfg)

    g = torch.Generator().manual_seed(0)
    k, b = len(dims), cfg.batch_size
    buf = ReplayBuffer(k, 64, width, 'cpu')
    obs, next_obs = torch.randn(k, 64, width, generator=g), torch.randn(k, 64, width, generator=g)
    for i, di in enumerate(dims):
        obs[i, :, di:], next_obs[i, :, di:] = 0.0, 0.0
    buf.add(obs, torch.rand(k, 64, 2, generator=g) * 2 - 1, torch.randn(k, 64, generator=g),
            next_obs, (torch.rand(k, 64, generator=g) < 0.1).float())
    for _ in range(4):  # two critic-only updates and two with the actor and the targets
        idx = torch.randint(64, (k, b), generator=g)
        noise = torch.randn(k, b, 2, generator=g)
        batch = buf.gather(idx)
        td3.update(batch, noise)
        o, a, r, no, t = (x[agent] for x in batch)
        plain.update(o[:, :d], a, r, no[:, :d], t, noise[agent])

    for name, stacked, net, rows in (
            ('actor', td3.actor, agent, obs_rows), ('q1', td3.critic, 2 * agent, critic_rows),
            ('q2', td3.critic, 2 * agent + 1, critic_rows),
            ('actor_t', td3.actor_target, agent, obs_rows),
            ('q1_t', td3.critic_target, 2 * agent, critic_rows)):
        want = [p.detach() for p in getattr(plain, name).parameters()]
        got = mlp(stacked, net, rows)
        for w, p in zip(want, got.parameters()):
            assert torch.allclose(p, w, atol=1e-6, rtol=1e-5), name
    pad = td3.actor.weights[0][1, 3:]  # agent 1's padded input rows never learn
    assert agent == 0 or torch.count_nonzero(pad) == 0
