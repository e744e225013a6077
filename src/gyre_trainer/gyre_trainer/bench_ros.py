"""`gyre bench ros`: lockstep closed-loop steps/s through DDS (sim_node + policy_node as
processes) and policy latency (readings published -> command received, measured in sim_node)
beside the in-process rollout of the same policy, in the same run."""
from __future__ import annotations

import pathlib
import re
import tempfile
import time

import numpy as np

from gyre_agent.controllers import make_controller
from gyre_agent.policy import Policy
from gyre_sim.env import DoubleGyreNavEnv
from gyre_trainer.closed_loop import node_command, run_closed_loop


def in_process_steps_per_s(actor, seed: int, episodes: int) -> float:
    env = DoubleGyreNavEnv(actor.spec)
    steps = 0
    t0 = time.perf_counter()
    for e in range(episodes):
        obs, _ = env.reset(seed=seed if e == 0 else None)
        for _ in range(env.core.horizon):
            obs, *_ = env.step(actor.act(obs[None].astype(np.float32))[0])
            steps += 1
    return steps / (time.perf_counter() - t0)


def bench_ros(ckpt: str | None = None, controller: str | None = None, episodes: int = 3,
              seed: int = 0) -> dict:
    if ckpt:
        actor, args, name = Policy.load(ckpt), ['--ckpt', ckpt], ckpt
    else:
        controller = controller or 'flow_compensating'
        actor, args, name = make_controller(controller), ['--controller', controller], controller
    work = pathlib.Path(tempfile.mkdtemp(prefix='gyre-bench-ros-'))
    rows = run_closed_loop(args, episodes, seed, workdir=str(work))
    # the first episode includes discovery; the steady state is the rest
    steady = rows[1:] if len(rows) > 1 else rows
    ros = float(np.median([800 / r['wall_s'] for r in steady]))
    p50 = float(np.median([r['latency_p50_ms'] for r in steady]))
    p99 = float(np.max([r['latency_p99_ms'] for r in steady]))
    local = in_process_steps_per_s(actor, seed, episodes)
    print(f'policy {name}; {episodes} lockstep episodes of 800 steps (first one left out)')
    print(f"{'':<34}{'steps/s':>10}")
    print(f"{'ROS 2 lockstep (sim_node+policy)':<34}{ros:>10,.0f}")
    print(f"{'in-process env rollout (N=1)':<34}{local:>10,.0f}")
    print(f'ratio in-process / ROS: {local / ros:.1f}x;  policy latency p50 {p50:.3f} ms, '
          f'p99 {p99:.3f} ms (worst episode)')
    return {'ros_steps_per_s': ros, 'in_process_steps_per_s': local, 'latency_p50_ms': p50,
            'latency_p99_ms': p99}


def rates_with_and_without(args: list[str], episodes: int, rounds: int, seed: int,
                           name: str, make_extra) -> tuple[dict[str, list[float]], list[float]]:
    """Lockstep steps/s without and with extra nodes, in interleaved rounds on the same
    machine (the ratio of the medians is their cost). make_extra(work, round) -> the extra
    node commands. Also returns the CPU per step that each extra node's log reports."""
    work = pathlib.Path(tempfile.mkdtemp(prefix=f'gyre-bench-{name}-'))
    rates: dict[str, list[float]] = {f'without {name}': [], f'with {name}': []}
    for r in range(rounds):
        for label in rates:
            extra = make_extra(work, r) if label.startswith('with ') else []
            params = {'wait_subscribers': 1 + len(extra)}
            rows = run_closed_loop(args, episodes, seed, sim_params=params, extra=extra,
                                   workdir=str(work / f'{"with" if extra else "plain"}{r}'))
            steady = rows[1:] if len(rows) > 1 else rows
            rates[label] += [800 / x['wall_s'] for x in steady]
    cpu = []
    for log in work.glob('with*/logs/*.log'):
        m = re.search(r'([0-9.]+) ms CPU per step', log.read_text())
        if m:
            cpu.append(float(m.group(1)))
    return rates, cpu


def print_cost(name: str, args: list[str], episodes: int, rounds: int,
               rates: dict[str, list[float]], cpu: list[float]) -> dict:
    med = {k: float(np.median(v)) for k, v in rates.items()}
    ratio = med[f'with {name}'] / med[f'without {name}']
    print(f'policy {args[1]}; {rounds} interleaved rounds of {episodes} lockstep episodes '
          '(first of each left out)')
    for k, v in med.items():
        print(f'{k:<34}{v:>10,.0f} steps/s (median of {len(rates[k])})')
    print(f'with / without: {ratio:.3f} (slowdown {100 * (1 - ratio):.1f}%)')
    cpu_ms = float(np.median(cpu)) if cpu else float('nan')
    print(f'{name} CPU per step: {cpu_ms:.3f} ms (median of {len(cpu)} runs) against '
          f'{1e3 / med[f"without {name}"]:.3f} ms of wall time per lockstep step')
    return {'steps_per_s': med, 'ratio': ratio, 'cpu_ms_per_step': cpu_ms}


def bench_viz(ckpt: str | None = None, controller: str | None = None, episodes: int = 3,
              rounds: int = 3, seed: int = 0) -> dict:
    """Lockstep steps/s with and without a live viz_node (saving an .rrd)."""
    args = ['--ckpt', ckpt] if ckpt else ['--controller', controller or 'flow_compensating']
    rates, cpu = rates_with_and_without(args, episodes, rounds, seed, 'viz_node', lambda w, r: [
        node_command('gyre_sim.viz_node', params={'sink': 'save',
                                                  'target': str(w / f'round{r}.rrd')})])
    return print_cost('viz_node', args, episodes, rounds, rates, cpu)
