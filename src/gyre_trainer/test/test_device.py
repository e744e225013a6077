"""The device path of the batched TD3: UpdateStep (the update a CUDA graph replays, run
eagerly here), warm-up without side effects, device-free states, --device errors; and on a
machine with CUDA, the graph against the eager update and a CPU state resumed on CUDA."""
import warnings

import pytest
import torch

from gyre_trainer.algo.device import resolve_device, slow_bf16_reason
from gyre_trainer.algo.graphs import UpdateStep
from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import BatchedTD3, TD3Config

pytestmark = pytest.mark.unit
cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason='needs a CUDA device')

DIMS, SEEDS = [6, 4, 5], [1, 5, 10]


def learner(device='cpu', bf16=False, capturable=False):
    cfg = TD3Config(hidden=32, batch_size=16, bf16=bf16)
    td3 = BatchedTD3(cfg, DIMS, SEEDS, device, capturable=capturable)
    buf = ReplayBuffer(3, 400, 6, device)
    g = torch.Generator().manual_seed(7)
    obs = torch.zeros(3, 300, 6)
    nxt = torch.zeros(3, 300, 6)
    for i, d in enumerate(DIMS):
        obs[i, :, :d] = torch.randn(300, d, generator=g)
        nxt[i, :, :d] = torch.randn(300, d, generator=g)
    buf.add(obs, torch.rand(3, 300, 2, generator=g) * 2 - 1, torch.randn(3, 300, generator=g),
            nxt, torch.zeros(3, 300))
    return td3, buf


def train(td3, buf, step, updates=12):
    idx = buf.sample_indices(td3.generators, td3.cfg.batch_size, updates)
    noise = td3.smoothing_noise(td3.cfg.batch_size, updates)
    return [{k: v.clone() for k, v in step(idx[u], noise[u]).items()} for u in range(updates)]


def weights(td3):
    return [p.detach().cpu().clone() for name in ('actor', 'critic', 'actor_target',
                                                  'critic_target')
            for p in getattr(td3, name).parameters()]


@pytest.mark.parametrize('bf16', [False, True])
def test_update_step_is_the_update(bf16):
    a, buf_a = learner(bf16=bf16)
    b, buf_b = learner(bf16=bf16)
    outs_a = train(a, buf_a, lambda i, n: a.update(buf_a.gather(i), n))
    outs_b = train(b, buf_b, UpdateStep(b, buf_b, graph=False))
    assert a.updates == b.updates == 12
    for x, y in zip(weights(a), weights(b)):
        assert torch.equal(x, y)
    assert [sorted(o) for o in outs_a] == [sorted(o) for o in outs_b]
    assert 'actor_loss' in outs_b[1] and 'actor_loss' not in outs_b[0]  # policy_delay 2


@pytest.mark.parametrize('fresh', [True, False])
def test_warm_up_before_a_capture_changes_nothing(fresh):
    """The warm-up runs real updates (Adam makes its moments); afterwards every weight,
    target and moment is as before, so the run goes on as if no warm-up had happened."""
    a, buf_a = learner(bf16=True)
    b, buf_b = learner(bf16=True)
    step_a, step_b = UpdateStep(a, buf_a, graph=False), UpdateStep(b, buf_b, graph=False)
    if not fresh:
        train(a, buf_a, step_a, 4)
        train(b, buf_b, step_b, 4)
    before = weights(b)
    other = [torch.Generator().manual_seed(99)] * 3  # not the agents' streams
    step_b.idx.copy_(buf_b.sample_indices(other, 16, 1)[0])
    for actor_step in (False, True):
        step_b.warm_up(actor_step, runs=3)
    assert all(torch.equal(x, y) for x, y in zip(before, weights(b)))
    assert b.updates == a.updates
    train(a, buf_a, step_a, 6)
    train(b, buf_b, step_b, 6)
    for x, y in zip(weights(a), weights(b)):
        assert torch.equal(x, y)
    for opt_a, opt_b in ((a.actor_opt, b.actor_opt), (a.critic_opt, b.critic_opt)):
        for pa, pb in zip(opt_a.state.values(), opt_b.state.values()):
            for k in pa:
                assert torch.equal(pa[k], pb[k]), k


def test_states_are_device_free_and_resume_into_a_fresh_learner():
    a, buf_a = learner(bf16=True)
    step = UpdateStep(a, buf_a, graph=False)
    train(a, buf_a, step, 5)
    state, ring = a.state_dict(), buf_a.state_dict()

    def tensors(x):
        if isinstance(x, torch.Tensor):
            yield x
        elif isinstance(x, dict):
            for v in x.values():
                yield from tensors(v)
        elif isinstance(x, (list, tuple)):
            for v in x:
                yield from tensors(v)
    assert all(t.device.type == 'cpu' for t in [*tensors(state), *tensors(ring)])
    b, buf_b = learner(bf16=True)
    b.load_state_dict(state)
    buf_b.load_state_dict(ring)
    train(a, buf_a, step, 4)
    train(b, buf_b, UpdateStep(b, buf_b, graph=False), 4)
    for x, y in zip(weights(a), weights(b)):
        assert torch.equal(x, y)


def test_device_names_are_checked():
    assert resolve_device('cpu').type == 'cpu'
    assert resolve_device('auto').type == ('cuda' if torch.cuda.is_available() else 'cpu')
    with pytest.raises(ValueError, match='not a torch device'):
        resolve_device('gpu0')
    with pytest.raises(ValueError, match='cpu or cuda'):
        resolve_device('meta')
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match='--device cuda: torch .* use --device cpu'):
            resolve_device('cuda')


def test_a_graph_needs_a_cuda_learner():
    td3, buf = learner()
    with pytest.raises(ValueError, match='needs the learner on a CUDA device'):
        UpdateStep(td3, buf, graph=True)


@cuda
@pytest.mark.parametrize('bf16', [False, True])
def test_cuda_graph_replays_the_eager_update(bf16):
    eager, buf_e = learner('cuda', bf16=bf16)
    graphed, buf_g = learner('cuda', bf16=bf16, capturable=True)
    outs_e = train(eager, buf_e, UpdateStep(eager, buf_e, graph=False), 20)
    outs_g = train(graphed, buf_g, UpdateStep(graphed, buf_g, graph=True), 20)
    for oe, og in zip(outs_e, outs_g):
        torch.testing.assert_close(og['critic_loss'], oe['critic_loss'], rtol=1e-3, atol=1e-4)
    for x, y in zip(weights(eager), weights(graphed)):
        torch.testing.assert_close(y, x, rtol=1e-3, atol=1e-5)


@cuda
def test_a_cpu_state_resumes_on_cuda_and_back():
    cpu, buf_c = learner(bf16=True)
    train(cpu, buf_c, UpdateStep(cpu, buf_c, graph=False), 4)
    gpu, buf_g = learner('cuda', bf16=True, capturable=True)
    gpu.load_state_dict(cpu.state_dict())
    buf_g.load_state_dict(buf_c.state_dict())
    train(gpu, buf_g, UpdateStep(gpu, buf_g, graph=True), 4)
    back, buf_b = learner(bf16=True)
    back.load_state_dict(gpu.state_dict())
    buf_b.load_state_dict(buf_g.state_dict())
    assert back.updates == 8
    train(back, buf_b, UpdateStep(back, buf_b, graph=False), 2)


def test_bf16_warns_exactly_where_it_is_emulated():
    assert slow_bf16_reason(torch.device('cuda')) is None
    reason = slow_bf16_reason(torch.device('cpu'))
    assert (reason is None) == torch.ops.mkldnn._is_mkldnn_bf16_supported()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        learner(bf16=True)
        learner(bf16=False)
    slow = [w for w in caught if 'bf16' in str(w.message)]
    assert len(slow) == (0 if reason is None else 1)
    if reason is not None:
        assert issubclass(slow[0].category, RuntimeWarning) and '--bf16' in str(slow[0].message)
