"""`gyre bench env`: env-steps per second of the batched vector env beside gymnasium's
SyncVectorEnv over the single env, same N, same observation kind, in the same run; with
--agents K, also the trainer's envs of K agents (the kinds of the paper grid in turn) x 8
episodes as one physics batch (AgentEnvs) beside K separate vector envs, interleaved."""
from __future__ import annotations

import statistics
import time

import gymnasium as gym
import numpy as np

from gyre_agent.contract.constants import U_MAX
from gyre_agent.observations import KINDS, ObservationSpec
from gyre_sim.env import AgentEnvs, DoubleGyreNavEnv, DoubleGyreNavVectorEnv


def _rate(env, n: int, seconds: float, repeats: int) -> float:
    """Median env-steps/s over `repeats` timed windows of about `seconds` each."""
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-U_MAX, U_MAX, (16, n, 2)).astype(np.float32)
    env.step(actions[0])  # warm-up
    rates = []
    for _ in range(repeats):
        steps = 0
        t0 = time.perf_counter()
        while True:
            env.step(actions[steps % 16])
            steps += 1
            dt = time.perf_counter() - t0
            if dt >= seconds:
                break
        rates.append(steps * n / dt)
    return statistics.median(rates)


def bench_env(ns=(1, 64, 1024, 8192), observation: str = 'velocity_history', memory: int = 10,
              seconds: float = 1.0, repeats: int = 3) -> list[dict]:
    rows = []
    print(f'env-steps/s, observation={observation} M={memory}, median of {repeats} windows '
          f'of {seconds:.1f} s')
    print(f"{'N':>6}{'gyre vector env':>18}{'SyncVectorEnv':>16}{'ratio':>9}")
    for n in ns:
        ours = _rate(DoubleGyreNavVectorEnv(n, observation, memory), n, seconds, repeats)
        sync = gym.vector.SyncVectorEnv(
            [lambda: DoubleGyreNavEnv(observation, memory) for _ in range(n)],
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        base = _rate(sync, n, seconds, repeats)
        rows.append({'N': n, 'gyre_steps_per_s': ours, 'sync_steps_per_s': base,
                     'ratio': ours / base})
        print(f'{n:>6}{ours:>18,.0f}{base:>16,.0f}{ours / base:>8.1f}x', flush=True)
    return rows


def bench_flow(flow: str, ns=(1024, 8192), observation: str = 'velocity', seconds: float = 1.0,
               rounds: int = 3) -> list[dict]:
    """The vector env in a flow from `flow` (a file) beside the same env in the closed-form
    double gyre, same N and observation, windows interleaved (closed form, file, ...)."""
    from gyre_sim.flows import load_flow  # noqa: PLC0415
    other = load_flow(flow)
    rows = []
    print(f'env-steps/s, observation={observation}, flow {other.flow_id} against the closed '
          f'form, median of {rounds} interleaved windows of {seconds:.1f} s')
    print(f"{'N':>6}{'closed form':>14}{'this flow':>14}{'cost ratio':>12}")
    for n in ns:
        closed = DoubleGyreNavVectorEnv(n, observation)
        gridded = DoubleGyreNavVectorEnv(n, observation, flow=other)
        a, b = [], []
        for _ in range(rounds):
            a.append(_rate(closed, n, seconds, 1))
            b.append(_rate(gridded, n, seconds, 1))
        ca, cb = statistics.median(a), statistics.median(b)
        rows.append({'N': n, 'closed_form_steps_per_s': ca, 'flow_steps_per_s': cb,
                     'cost_ratio': ca / cb})
        print(f'{n:>6}{ca:>14,.0f}{cb:>14,.0f}{ca / cb:>11.2f}x', flush=True)
    return rows


def bench_agent_envs(k: int, n: int = 8, seconds: float = 1.0, rounds: int = 5) -> dict:
    """ms per step of all K agents' envs: K DoubleGyreNavVectorEnv(n) stepped one after the
    other (the trainer before AgentEnvs) against one AgentEnvs of K x n episodes."""
    specs = [ObservationSpec(KINDS[i % len(KINDS)], 10) for i in range(k)]
    separate = [DoubleGyreNavVectorEnv(n, s) for s in specs]
    for i, env in enumerate(separate):
        env.reset(seed=[i * n + j for j in range(n)])
    fused = AgentEnvs(specs, n)
    fused.reset([[i * n + j for j in range(n)] for i in range(k)])
    actions = np.random.default_rng(0).uniform(-U_MAX, U_MAX, (16, k, n, 2))

    def window(step) -> float:
        calls = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            step(actions[calls % 16])
            calls += 1
        return (time.perf_counter() - t0) / calls

    def step_separate(a):
        for i, env in enumerate(separate):
            env.step(a[i])

    times: dict[str, list[float]] = {'separate': [], 'fused': []}
    for _ in range(rounds):
        times['separate'].append(window(step_separate))
        times['fused'].append(window(fused.step))
    sep, fus = (statistics.median(times[x]) for x in ('separate', 'fused'))
    ratio = statistics.median(a / b for a, b in zip(times['separate'], times['fused']))
    print(f'{k} agents x {n} envs, one step of all: {k} vector envs {1e3 * sep:.2f} ms, '
          f'AgentEnvs {1e3 * fus:.2f} ms (median of {rounds} interleaved rounds; '
          f'{ratio:.1f}x)', flush=True)
    return {'agents': k, 'envs_per_agent': n, 'separate_ms': 1e3 * sep, 'fused_ms': 1e3 * fus,
            'ratio': ratio}
