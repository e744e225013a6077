import pytest
import torch

from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import (BatchedTD3, StackedMLP, TD3Config, actor_loss,
                              critic_target, huber, polyak_update, relu_, scale_action,
                              smoothed_target_action)


def test_critic_target_min_of_twins_and_bootstrap_on_truncation():
    r = torch.tensor([1.0, 1.0, -2.0])
    q1 = torch.tensor([5.0, -1.0, 3.0])
    q2 = torch.tensor([4.0, 2.0, 3.5])
    # truncation is not termination: all three bootstrap
    y = critic_target(r, torch.zeros(3), q1, q2, 0.9)
    torch.testing.assert_close(y, torch.tensor([1 + 0.9 * 4, 1 - 0.9, -2 + 0.9 * 3]))
    y = critic_target(r, torch.tensor([0.0, 1.0, 0.0]), q1, q2, 0.9)
    assert y[1] == 1.0


def test_target_smoothing_clips_noise_then_action():
    a = torch.tensor([0.9, -0.2, 0.0])
    noise = torch.tensor([0.8, -0.1, -2.0])
    out = smoothed_target_action(a, noise, 0.5)
    torch.testing.assert_close(out, torch.tensor([1.0, -0.3, -0.5]))


def test_huber_per_agent():
    pred = torch.tensor([[0.0, 3.0], [0.5, 0.0]])
    tgt = torch.zeros(2, 2)
    # 0.5 e^2 for |e| <= 1, |e| - 0.5 beyond
    torch.testing.assert_close(huber(pred, tgt, 1.0), torch.tensor([(0 + 2.5) / 2, 0.125 / 2]))


def test_actor_loss_and_polyak_and_action_scale():
    torch.testing.assert_close(actor_loss(torch.tensor([[1.0, 3.0]])), torch.tensor([-2.0]))
    t, s = [torch.zeros(3)], [torch.ones(3)]
    polyak_update(t, s, 0.25)
    torch.testing.assert_close(t[0], torch.full((3,), 0.25))
    torch.testing.assert_close(scale_action(torch.tensor([-1.0, 0.5]), 0.2),
                               torch.tensor([-0.2, 0.1]))


def reference_mlp(x, weights, biases):
    """The StackedMLP maths written with autograd's ops."""
    h = torch.relu(torch.baddbmm(biases[0], x, weights[0]))
    h = torch.relu(torch.baddbmm(biases[1], h, weights[1]))
    return torch.baddbmm(biases[2], h, weights[2])


def test_stacked_mlp_gradients_equal_autograd_of_the_same_maths():
    gens = [torch.Generator().manual_seed(s) for s in range(4)]
    net = StackedMLP(4, [5, 3, 5, 5], 5, 16, 2, gens)
    x = torch.randn(4, 9, 5, requires_grad=True)
    gy = torch.randn(4, 9, 2)
    ref = [p.detach().clone().requires_grad_(True) for p in net.parameters()]
    out = net(x, grads_to=net.parameters())
    expected = reference_mlp(x, ref[:3], ref[3:])
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-6)
    gx = torch.autograd.grad(out, x, gy, retain_graph=True)[0]
    out.backward(gy)
    grads = torch.autograd.grad(expected, [x, *ref], gy)
    torch.testing.assert_close(gx, grads[0], rtol=1e-5, atol=1e-6)
    for p, g in zip(net.parameters(), grads[1:]):
        assert p.grad is not None and p.grad.shape == p.shape
        torch.testing.assert_close(p.grad, g, rtol=1e-5, atol=1e-6)
    # without grads_to: differentiable in x only, and the weights get nothing
    for p in net.parameters():
        p.grad = None
    sub = x[::2].detach().requires_grad_(True)
    out = net(sub, every=2)
    out.backward(gy[::2])
    expected = reference_mlp(sub, [w[::2] for w in ref[:3]], [b[::2] for b in ref[3:]])
    torch.testing.assert_close(sub.grad, torch.autograd.grad(expected, sub, gy[::2])[0],
                               rtol=1e-5, atol=1e-6)
    assert all(p.grad is None for p in net.parameters())
    with pytest.raises(ValueError, match='every > 1'):
        net(x, every=2, grads_to=net.parameters())


def test_bf16_relu_through_the_int16_bits_equals_relu():
    h = torch.tensor([-3.0, -0.0, 0.0, 1e-30, 2.5, -1e-30, float('inf'), -float('inf')])
    out = relu_(h.bfloat16())
    assert out.dtype == torch.bfloat16
    assert torch.equal(out, torch.relu(h.bfloat16()))  # -0 becomes +0, equal as values
    assert torch.equal(out.float().gt(0), h.gt(0))  # so the backward's mask is relu's


def test_config_defaults_are_the_papers_and_validated():
    c = TD3Config()
    assert (c.hidden, c.learning_rate, c.batch_size, c.gamma, c.tau) == (256, 3e-4, 256, .99,
                                                                          .005)
    assert (c.policy_noise, c.noise_clip, c.policy_delay, c.exploration_noise) == (.2, .5, 2, .2)
    assert (c.warmup_episodes, c.episodes) == (200, 8000)
    with pytest.raises(ValueError, match='gamma'):
        TD3Config(gamma=1.0)
    with pytest.raises(ValueError, match='updates_per_step'):
        TD3Config(updates_per_step=0)


def filled_buffer(k, dims, width, n=600, seed=0):
    g = torch.Generator().manual_seed(seed)
    buf = ReplayBuffer(k, 1000, width)
    obs = torch.zeros(k, n, width)
    nxt = torch.zeros(k, n, width)
    for i, d in enumerate(dims):
        obs[i, :, :d] = torch.randn(n, d, generator=g)
        nxt[i, :, :d] = torch.randn(n, d, generator=g)
    buf.add(obs, torch.rand(k, n, 2, generator=g) * 2 - 1, torch.randn(k, n, generator=g), nxt,
            torch.zeros(k, n))
    return buf


def test_agent_in_batch_of_three_follows_the_same_updates_as_alone():
    cfg = TD3Config(hidden=32, batch_size=16)
    dims, seeds = [6, 22, 3], [1, 5, 10]
    batch = BatchedTD3(cfg, dims, seeds)
    solo = BatchedTD3(cfg, [22], [5])
    # same initial weights (the padded rows of the batch are zero)
    for pb, ps in zip(batch.actor.parameters(), solo.actor.parameters()):
        torch.testing.assert_close(pb[1, :ps.shape[1]], ps[0], rtol=0, atol=0)
    # agent 1's data identical in both buffers
    bbuf = filled_buffer(3, dims, 22, seed=3)
    sbuf = ReplayBuffer(1, 1000, 22)
    sbuf.add(bbuf.obs[1:2, :600], bbuf.action[1:2, :600], bbuf.reward[1:2, :600],
             bbuf.next_obs[1:2, :600], bbuf.terminated[1:2, :600])
    updates = 60
    bidx = bbuf.sample_indices(batch.generators, cfg.batch_size, updates)
    sidx = sbuf.sample_indices(solo.generators, cfg.batch_size, updates)
    assert torch.equal(bidx[:, 1], sidx[:, 0])
    bnoise = batch.smoothing_noise(cfg.batch_size, updates)
    snoise = solo.smoothing_noise(cfg.batch_size, updates)
    assert torch.equal(bnoise[:, 1], snoise[:, 0])
    for u in range(updates):
        lb = batch.update(bbuf.gather(bidx[u]), bnoise[u])
        ls = solo.update(sbuf.gather(sidx[u]), snoise[u])
        torch.testing.assert_close(lb['critic_loss'][1], ls['critic_loss'][0], rtol=1e-5,
                                   atol=1e-6)
    for name in ('actor', 'critic', 'actor_target', 'critic_target'):
        members = [1] if name.startswith('actor') else [2, 3]
        for pb, ps in zip(getattr(batch, name).parameters(), getattr(solo, name).parameters()):
            for j, m in enumerate(members):  # agent 1 is the widest: no padding to strip
                torch.testing.assert_close(pb[m], ps[j], rtol=1e-4, atol=1e-6)
    # padded weights of the short agents stayed exactly zero
    assert torch.all(batch.actor.weights[0][2, 3:] == 0)
    assert torch.all(batch.critic.weights[0][0, 6:22] == 0)


def test_updates_change_only_their_own_agent():
    cfg = TD3Config(hidden=16, batch_size=8)
    td3 = BatchedTD3(cfg, [4, 4], [0, 1])
    buf = filled_buffer(2, [4, 4], 4)
    buf.reward[1] = 0.0
    buf.obs[1] = 0.0
    buf.next_obs[1] = 0.0
    before = [p[1].clone() for p in td3.critic.parameters()]
    idx = buf.sample_indices(td3.generators, 8, 1)[0]
    td3.update(buf.gather(idx), torch.zeros(2, 8, 2))
    after = [p[1] for p in td3.critic.parameters()]
    assert any(not torch.equal(a, b) for a, b in zip(before, after))  # agent 0's twin 1
    # agent 1 (nets 2, 3) learned from its own data only: compare with a solo agent 1
    solo = BatchedTD3(cfg, [4], [1])
    solo.update((buf.obs[1:2, idx[1]], buf.action[1:2, idx[1]], buf.reward[1:2, idx[1]],
                 buf.next_obs[1:2, idx[1]], buf.terminated[1:2, idx[1]]), torch.zeros(1, 8, 2))
    for pb, ps in zip(td3.critic.parameters(), solo.critic.parameters()):
        torch.testing.assert_close(pb[2:4], ps[0:2], rtol=1e-5, atol=1e-6)


def test_replay_ring_wraps_and_state_round_trips():
    buf = ReplayBuffer(2, 5, 3)
    for i in range(4):
        buf.add(torch.full((2, 2, 3), float(i)), torch.zeros(2, 2, 2),
                torch.full((2, 2), float(i)), torch.zeros(2, 2, 3), torch.zeros(2, 2))
    assert buf.size == 5 and buf.pos == 3
    assert buf.reward[0].tolist() == [2.0, 3.0, 3.0, 1.0, 2.0]
    other = ReplayBuffer(2, 5, 3)
    other.load_state_dict(buf.state_dict())
    assert torch.equal(other.obs, buf.obs) and other.pos == buf.pos


def test_q1_alone_equals_the_first_twin():
    td3 = BatchedTD3(TD3Config(hidden=16, batch_size=8), [5, 3], [0, 1])
    obs, action = torch.randn(2, 8, 5), torch.rand(2, 8, 2) * 2 - 1
    q1, _ = td3.q_values('critic', obs, action)
    torch.testing.assert_close(td3.q1_values('critic', obs, action), q1, rtol=1e-6, atol=1e-6)


def test_bf16_runs_on_copies_of_the_fp32_weights_and_tracks_fp32_learning():
    dims, seeds = [6, 4], [3, 4]
    fp32 = BatchedTD3(TD3Config(hidden=32, batch_size=32), dims, seeds)
    bf16 = BatchedTD3(TD3Config(hidden=32, batch_size=32, bf16=True), dims, seeds)
    buf = filled_buffer(2, dims, 6, seed=2)
    initial = {name: [p.detach().clone() for p in getattr(fp32, name).parameters()]
               for name in ('actor', 'critic')}
    idx = buf.sample_indices(fp32.generators, 32, 40)
    noise = fp32.smoothing_noise(32, 40)
    for u in range(40):
        lf = fp32.update(buf.gather(idx[u]), noise[u])
        lb = bf16.update(buf.gather(idx[u]), noise[u])
        torch.testing.assert_close(lb['critic_loss'], lf['critic_loss'], rtol=0.05, atol=0.02)
    for name in ('actor', 'critic', 'actor_target', 'critic_target'):
        master, low = getattr(bf16, name), bf16.low[name].net
        for m, p in zip(master.parameters(), low.parameters()):
            assert m.dtype == torch.float32 and p.dtype == torch.bfloat16
            assert torch.equal(p, m.detach().bfloat16())  # the copy is the current master
    for name in ('actor', 'critic'):  # bf16 moved the weights as fp32 did, up to rounding
        for m, f, f0 in zip(getattr(bf16, name).parameters(), getattr(fp32, name).parameters(),
                            initial[name]):
            moved, apart = (f - f0).abs().mean(), (m - f).abs().mean()
            assert 0 < apart < 0.2 * moved, (name, float(apart), float(moved))
    # padded rows stay zero in bf16 too, and a restored state refreshes the copies
    assert torch.all(bf16.actor.weights[0][1, 4:] == 0)
    restored = BatchedTD3(TD3Config(hidden=32, batch_size=32, bf16=True), dims, [7, 8])
    restored.load_state_dict(bf16.state_dict())
    obs = torch.randn(2, 5, 6)
    assert torch.equal(restored.act(obs), bf16.act(obs))
