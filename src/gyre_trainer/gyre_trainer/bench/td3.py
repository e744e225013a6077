"""`gyre bench td3`: gradient updates per second of the batched TD3 (K = 1, 8 by default;
fp32, bf16) beside a plain single-agent nn.Module TD3 update and Stable-Baselines3's TD3, all
on the velocity_history (M = 10) observation, batch 256, 2 x 256 hidden, in the same process.
With --device cuda, every batched row also runs on the GPU, replayed as a CUDA graph and
eagerly, each against the same row on this machine's CPU.

The machine's speed drifts by tens of percent within a minute, so every implementation is
timed once per round, rounds interleave them, and the table gives medians over rounds and the
median of the per-round ratios (each ratio from windows seconds apart)."""
from __future__ import annotations

import copy
import statistics
import time

import torch
from torch import nn

from gyre_agent.contract.constants import U_MAX
from gyre_trainer.algo.device import describe, resolve_device
from gyre_trainer.algo.graphs import UpdateStep
from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import BatchedTD3, TD3Config

DIM = 22
BATCH = 256


def _time(fn, seconds: float, repeats: int = 3, sync=None) -> float:
    """Median seconds per call of fn() over `repeats` windows of about `seconds`; sync()
    waits for queued device work (CUDA) before a window's clock is read."""
    fn()
    fn()
    sync = sync or (lambda: None)
    sync()
    per_call = []
    for _ in range(repeats):
        calls = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            fn()
            calls += 1
            if calls % 16 == 0:
                sync()  # a window ends on finished work, not on a full launch queue
        sync()
        per_call.append((time.perf_counter() - t0) / calls)
    return statistics.median(per_call)


def batched_update_fn(k: int, bf16: bool, device: torch.device | str = 'cpu',
                      graph: bool = False):
    """One update of K agents per call, as the trainer runs it (UpdateStep, indices and
    noise drawn from the CPU generators in chunks of 64 updates)."""
    cfg = TD3Config(bf16=bf16)
    td3 = BatchedTD3(cfg, [DIM] * k, list(range(k)), device, capturable=graph)
    buf = ReplayBuffer(k, 20000, DIM, device)
    g = torch.Generator().manual_seed(0)
    buf.add(torch.randn(k, 20000, DIM, generator=g), torch.rand(k, 20000, 2, generator=g) * 2 - 1,
            torch.randn(k, 20000, generator=g), torch.randn(k, 20000, DIM, generator=g),
            torch.zeros(k, 20000))
    update = UpdateStep(td3, buf, graph)
    chunk = 64
    state = {'i': chunk}

    def step():
        if state['i'] == chunk:  # indices and noise drawn in chunks, as the trainer does
            state['idx'] = buf.sample_indices(td3.generators, BATCH, chunk)
            state['noise'] = td3.smoothing_noise(BATCH, chunk)
            state['i'] = 0
        i = state['i']
        update(state['idx'][i], state['noise'][i])
        state['i'] += 1
    return step


def plain_update_fn():
    """The ordinary way: nn.Sequential actor and critics, one agent, standard TD3 step."""
    def mlp(i, o):
        return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                             nn.Linear(256, o))
    actor, q1, q2 = mlp(DIM, 2), mlp(DIM + 2, 1), mlp(DIM + 2, 1)
    actor_t, q1_t, q2_t = copy.deepcopy(actor), copy.deepcopy(q1), copy.deepcopy(q2)
    a_opt = torch.optim.Adam(actor.parameters(), 3e-4)
    c_opt = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), 3e-4)
    n = 20000
    obs, nobs = torch.randn(n, DIM), torch.randn(n, DIM)
    act, rew = torch.rand(n, 2) * 2 - 1, torch.randn(n, 1)
    it = {'k': 0}

    def step():
        idx = torch.randint(n, (BATCH,))
        o, a, r, no = obs[idx], act[idx], rew[idx], nobs[idx]
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
            na = (torch.tanh(actor_t(no)) + noise).clamp(-1, 1)
            x = torch.cat([no, na], 1)
            y = r + 0.99 * torch.min(q1_t(x), q2_t(x))
        x = torch.cat([o, a], 1)
        loss = nn.functional.huber_loss(q1(x), y) + nn.functional.huber_loss(q2(x), y)
        c_opt.zero_grad()
        loss.backward()
        c_opt.step()
        it['k'] += 1
        if it['k'] % 2 == 0:
            a_loss = -q1(torch.cat([o, torch.tanh(actor(o))], 1)).mean()
            a_opt.zero_grad()
            a_loss.backward()
            a_opt.step()
            with torch.no_grad():
                for net, tgt in ((actor, actor_t), (q1, q1_t), (q2, q2_t)):
                    for p, pt in zip(net.parameters(), tgt.parameters()):
                        pt.lerp_(p, 0.005)
    return step


def sb3_update_fn():
    try:
        from stable_baselines3 import TD3
        from stable_baselines3.common.logger import Logger
    except ImportError:
        return None
    import numpy as np

    from gyre_sim.env import DoubleGyreNavEnv
    env = DoubleGyreNavEnv('velocity_history', 10)
    model = TD3('MlpPolicy', env, batch_size=BATCH, learning_starts=0, buffer_size=20000,
                policy_kwargs={'net_arch': [256, 256]}, device='cpu', verbose=0)
    # a logger of its own: SB3's default one makes a folder in /tmp on every setup
    model.set_logger(Logger(folder=None, output_formats=[]))
    rb = model.replay_buffer
    rng = np.random.default_rng(0)
    for _ in range(20000 // 1000):
        for _ in range(1000):
            rb.add(rng.normal(size=(1, DIM)).astype(np.float32),
                   rng.normal(size=(1, DIM)).astype(np.float32),
                   rng.uniform(-U_MAX, U_MAX, (1, 2)).astype(np.float32), np.zeros(1), np.zeros(1),
                   [{}])
    model._setup_learn(1)  # noqa: SLF001 - SB3's own setup before train()

    def step():
        model.train(gradient_steps=8, batch_size=BATCH)
    return step, 8


def bench_td3(seconds: float = 1.0, threads: int = 0, rounds: int = 5,
              agents: tuple[int, ...] = (1, 8), device: str = 'cpu',
              precisions: tuple[str, ...] = ('fp32', 'bf16')) -> list[dict]:
    if threads:
        torch.set_num_threads(threads)
    dev = resolve_device(device)
    cuda = dev.type == 'cuda'
    print(f'TD3 gradient updates/s, obs dim {DIM}, batch {BATCH}, 2x256 hidden, '
          f'{torch.get_num_threads()} CPU threads{", " + describe(dev) if cuda else ""}; '
          f'{rounds} interleaved rounds of one {seconds:.1f} s window per implementation',
          flush=True)
    sync = torch.cuda.synchronize if cuda else None
    # name -> (function, updates per call, agents per update, sync, CPU row of the same K)
    impls: dict[str, tuple] = {'plain nn.Module TD3 (K=1)': (plain_update_fn(), 1, 1, None,
                                                             None)}
    sb3 = sb3_update_fn()
    if sb3 is not None:
        fn, per = sb3
        impls['stable-baselines3 TD3 (K=1)'] = (fn, per, 1, None, None)
    for k in agents:
        for precision in precisions:
            bf16 = precision == 'bf16'
            cpu_name = f'gyre batched TD3 K={k} {precision}'
            impls[cpu_name] = (batched_update_fn(k, bf16), 1, k, None, None)
            if cuda:
                for graph in (True, False):
                    name = f'{cpu_name} cuda {"graph" if graph else "eager"}'
                    impls[name] = (batched_update_fn(k, bf16, dev, graph), 1, k, sync,
                                   cpu_name)
    per_agent: dict[str, list[float]] = {name: [] for name in impls}
    for _ in range(rounds):
        for name, (fn, per_call, k, sync_fn, _) in impls.items():
            per_agent[name].append(_time(fn, seconds, repeats=1, sync=sync_fn)
                                   / (per_call * k))
    plain = per_agent['plain nn.Module TD3 (K=1)']
    sb3_s = per_agent.get('stable-baselines3 TD3 (K=1)')

    def ratio(base: list[float] | None, xs: list[float]) -> str:
        if not base:
            return 'n/a'
        return f'{statistics.median(b / x for b, x in zip(base, xs)):.1f}x'

    width = max(len(n) for n in impls) + 2
    print(f"{'implementation':<{width}}{'ms/update':>10}{'ms/agent-update':>17}{'range':>14}"
          f"{'agent-upd/s':>13}{'vs plain':>10}{'vs SB3':>9}{'vs CPU':>9}")
    rows = []
    for name, (_, _, k, _, cpu_name) in impls.items():
        xs = per_agent[name]
        med = statistics.median(xs)
        span = f'{min(xs) * 1e3:.2f}-{max(xs) * 1e3:.2f}'
        vs_cpu = ratio(per_agent[cpu_name], xs) if cpu_name else ''
        print(f'{name:<{width}}{med * k * 1e3:>10.3f}{med * 1e3:>17.3f}{span:>14}'
              f'{1 / med:>13,.0f}{ratio(plain, xs):>10}{ratio(sb3_s, xs):>9}{vs_cpu:>9}',
              flush=True)
        rows.append({'name': name, 'agents': k, 'ms_per_update': med * k * 1e3,
                     'ms_per_agent_update': med * 1e3,
                     'ms_per_agent_update_rounds': [x * 1e3 for x in xs]})
    return rows
