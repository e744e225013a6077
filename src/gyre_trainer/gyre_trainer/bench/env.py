"""`gyre bench env`: env-steps per second of the batched vector env beside gymnasium's
SyncVectorEnv over the single env, same N, same observation kind, in the same run."""
from __future__ import annotations

import statistics
import time

import gymnasium as gym
import numpy as np

from gyre_agent.contract.constants import U_MAX
from gyre_sim.env import DoubleGyreNavEnv, DoubleGyreNavVectorEnv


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
