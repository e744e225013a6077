"""`gyre bench ros`: lockstep closed-loop steps/s through DDS (sim_node + policy_node as
processes) and policy latency (readings published -> command received, measured in sim_node)
beside the in-process rollout of the same policy, in the same run."""
from __future__ import annotations

import pathlib
import re
import subprocess
import tempfile
import time

import numpy as np

from gyre_agent.contract.constants import BUSY_POLL, HORIZON
from gyre_agent.controllers import make_controller
from gyre_agent.policy import Policy
from gyre_sim.env import DoubleGyreNavEnv
from gyre_trainer.closed_loop import (ClosedLoopError, exit_message, log_path, node_command,
                                      processes, ros_env, run_closed_loop)
from gyre_trainer.jsonl import read_records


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
              seed: int = 0, rounds: int = 2) -> dict:
    """Lockstep steps/s and latency with the nodes' default busy_poll and with busy_poll 0
    (sleep between steps), in interleaved rounds, beside the in-process rollout."""
    if ckpt:
        actor, args, name = Policy.load(ckpt), ['--ckpt', ckpt], ckpt
    else:
        controller = controller or 'flow_compensating'
        actor, args, name = make_controller(controller), ['--controller', controller], controller
    work = pathlib.Path(tempfile.mkdtemp(prefix='gyre-bench-ros-'))
    variants = {f'busy_poll {BUSY_POLL * 1e3:g} ms (default)': BUSY_POLL,
                'busy_poll 0 (sleep)': 0.0}
    steady: dict[str, list[dict]] = {label: [] for label in variants}
    for r in range(rounds):
        for i, (label, poll) in enumerate(variants.items()):
            rows = run_closed_loop(args + ['--ros-args', '-p', f'busy_poll:={poll}'], episodes,
                                   seed, sim_params={'busy_poll': poll},
                                   workdir=str(work / f'{i}_{r}'))
            # the first episode includes discovery; the steady state is the rest
            steady[label] += rows[1:] if len(rows) > 1 else rows
    local = in_process_steps_per_s(actor, seed, episodes)
    print(f'policy {name}; {rounds} interleaved rounds of {episodes} lockstep episodes of '
          f'{HORIZON} steps (first of each left out); latency: readings published -> command '
          'received')
    print(f"{'':<36}{'steps/s':>9}{'p50 ms':>9}{'p99 ms':>9}{'worst p99':>11}")
    out = {'in_process_steps_per_s': local}
    for label, rows in steady.items():
        rate = float(np.median([x['steps'] / x['wall_s'] for x in rows]))
        p50 = float(np.median([x['latency_p50_ms'] for x in rows]))
        p99 = float(np.median([x['latency_p99_ms'] for x in rows]))
        worst = float(np.max([x['latency_p99_ms'] for x in rows]))
        print(f'{"ROS 2 lockstep, " + label:<36}{rate:>9,.0f}{p50:>9.3f}{p99:>9.3f}{worst:>11.3f}')
        out[label] = {'steps_per_s': rate, 'latency_p50_ms': p50, 'latency_p99_ms': p99,
                      'worst_p99_ms': worst}
    first, second = (out[k]['steps_per_s'] for k in variants)
    print(f"{'in-process env rollout (N=1)':<36}{local:>9,.0f}")
    print(f'busy_poll default / 0: {first / second:.2f}x; in-process / ROS (default): '
          f'{local / first:.1f}x (medians over episodes)')
    return out


def loop_rates(args: list[str], episodes: int, rounds: int, seed: int, name: str,
               arms: dict) -> tuple[dict[str, list[float]], list[float]]:
    """Lockstep steps/s of several setups in interleaved rounds on the same machine (the
    ratio of two medians is the cost of their difference; the order reverses every other
    round). arms: label -> make(work, round)
    -> (extra node commands, the simulator's module, its flags). Also returns the CPU per
    step that the extra nodes' logs report."""
    work = pathlib.Path(tempfile.mkdtemp(prefix=f'gyre-bench-{name}-'))
    rates: dict[str, list[float]] = {label: [] for label in arms}
    for r in range(rounds):
        order = list(enumerate(arms.items()))
        for i, (label, make) in order if r % 2 == 0 else order[::-1]:  # drift cancels
            extra, module, flags = make(work, r)
            params = {'wait_subscribers': 1 + len(extra)}
            rows = run_closed_loop(args, episodes, seed, sim_params=params, extra=extra,
                                   workdir=str(work / f'{"with" if extra else "plain"}{r}_{i}'),
                                   sim_module=module, sim_args=flags)
            steady = rows[1:] if len(rows) > 1 else rows
            rates[label] += [x['steps'] / x['wall_s'] for x in steady]
    cpu = []
    for log in work.glob('with*/logs/*.log'):
        m = re.search(r'([0-9.]+) ms CPU per step', log.read_text())
        if m:
            cpu.append(float(m.group(1)))
    return rates, cpu


SIM_NODE = 'gyre_sim.sim_node'


def rates_with_and_without(args: list[str], episodes: int, rounds: int, seed: int,
                           name: str, make_extra) -> tuple[dict[str, list[float]], list[float]]:
    """loop_rates without and with extra nodes (make_extra(work, round) -> their commands)."""
    return loop_rates(args, episodes, rounds, seed, name, {
        f'without {name}': lambda w, r: ([], SIM_NODE, []),
        f'with {name}': lambda w, r: (make_extra(w, r), SIM_NODE, [])})


def print_cost(name: str, args: list[str], episodes: int, rounds: int,
               rates: dict[str, list[float]], cpu: list[float]) -> dict:
    med = {k: float(np.median(v)) for k, v in rates.items()}
    ratio = med[f'with {name}'] / med[f'without {name}']
    print(f'policy {args[1]}; {rounds} interleaved rounds of {episodes} lockstep episodes '
          '(first of each left out)')
    for k, v in med.items():
        print(f'{k:<34}{v:>10,.0f} steps/s (median of {len(rates[k])})')
    # the machine's noise: a bootstrap over the episodes of each side (95%)
    rng = np.random.default_rng(0)
    a, b = np.array(rates[f'with {name}']), np.array(rates[f'without {name}'])
    boot = [np.median(rng.choice(a, len(a))) / np.median(rng.choice(b, len(b)))
            for _ in range(2000)]
    lo, hi = np.percentile(boot, [2.5, 97.5])
    print(f'with / without: {ratio:.3f} (slowdown {100 * (1 - ratio):.1f}%; bootstrap 95% '
          f'interval of the slowdown {100 * (1 - hi):.1f}% to {100 * (1 - lo):.1f}%)')
    cpu_ms = float(np.median(cpu)) if cpu else float('nan')
    if cpu:
        print(f'{name} CPU per step: {cpu_ms:.3f} ms (median of {len(cpu)} runs) against '
              f'{1e3 / med[f"without {name}"]:.3f} ms of wall time per lockstep step')
    return {'steps_per_s': med, 'ratio': ratio, 'ratio_interval': (float(lo), float(hi)),
            'cpu_ms_per_step': cpu_ms}


def bench_viz(ckpt: str | None = None, controller: str | None = None, episodes: int = 3,
              rounds: int = 3, seed: int = 0) -> dict:
    """Lockstep steps/s with and without a live viz_node (saving an .rrd)."""
    args = ['--ckpt', ckpt] if ckpt else ['--controller', controller or 'flow_compensating']
    rates, cpu = rates_with_and_without(args, episodes, rounds, seed, 'viz_node', lambda w, r: [
        node_command('gyre_sim.viz_node', params={'sink': 'save',
                                                  'target': str(w / f'round{r}.rrd')})])
    return print_cost('viz_node', args, episodes, rounds, rates, cpu)


def _fleet_rates(policy_args: list[str], robots: int, episodes: int, horizon: int, seed: int,
                 work: pathlib.Path, fleet_topic: bool = False) -> list[float]:
    """Robot-steps/s of each episode after the first: one fleet sim_node + one fleet
    policy_node (with fleet_topic: readings and answers batched in one message per step)."""
    summary = work / 'summary.jsonl'
    cmds = [node_command('gyre_agent.policy_node', policy_args,
                         params={'robots': robots, 'fleet_wait': 0.01,
                                 'fleet_topic': fleet_topic}),
            node_command('gyre_sim.sim_node', params={
                'robots': robots, 'episodes': episodes, 'horizon': horizon, 'seed': seed,
                'summary_path': str(summary), 'fleet_topic': fleet_topic})]
    _run_until_sims_exit(cmds, 1, work)
    rows = read_records(summary)
    by_episode: dict[int, dict] = {}
    for row in rows:
        by_episode.setdefault(row['episode'], row)
    walls = [by_episode[e]['wall_s'] for e in sorted(by_episode)][1:] or \
        [by_episode[0]['wall_s']]
    return [robots * horizon / w for w in walls]


def _pair_rates(policy_args: list[str], robots: int, episodes: int, horizon: int, seed: int,
                work: pathlib.Path) -> list[float]:
    """Robot-steps/s of N separate sim_node + policy_node pairs running side by side (one
    namespace each, as two robots are run today): per episode after the first, the sum over
    the pairs of each pair's steps/s."""
    cmds = []
    for i in range(robots):
        ns = ['-r', f'__ns:=/robot_{i}']
        cmds.append(node_command('gyre_agent.policy_node', [*policy_args, '--ros-args', *ns]))
    for i in range(robots):
        cmds.append(node_command('gyre_sim.sim_node', params={
            'episodes': episodes, 'horizon': horizon, 'seed': seed + i,
            'publish_clock': i == 0, 'summary_path': str(work / f'summary{i}.jsonl')},
            ros_args=['-r', f'__ns:=/robot_{i}']))
    _run_until_sims_exit(cmds, robots, work)
    per_pair = [[r['steps'] / r['wall_s'] for r in read_records(work / f'summary{i}.jsonl')]
                for i in range(robots)]
    return [float(sum(p[e] for p in per_pair)) for e in range(1, episodes)] or \
        [float(sum(p[0] for p in per_pair))]


def _run_until_sims_exit(cmds: list[list[str]], sims: int, work: pathlib.Path,
                         timeout: float = 600.0) -> None:
    """Run the commands; the last `sims` of them are simulators that exit when done."""
    with processes(cmds, ros_env(), work / 'logs') as procs:
        deadline = time.monotonic() + timeout
        for i, proc in enumerate(procs[-sims:], start=len(cmds) - sims):
            left = max(1.0, deadline - time.monotonic())
            try:
                rc = proc.wait(timeout=left)
            except subprocess.TimeoutExpired:
                raise ClosedLoopError(f'a simulator did not finish in {timeout:.0f} s (logs in '
                                      f'{work / "logs"})') from None
            if rc != 0:
                raise ClosedLoopError(exit_message(cmds[i], proc, log_path(work / 'logs', i,
                                                                      cmds[i])))


PAIRS_UP_TO = 20
"""N separate pairs are 2N processes: run for N up to this only."""


def bench_fleet(ckpt: str | None = None, controller: str | None = None,
                robots: tuple[int, ...] = (1, 10), episodes: int = 3, rounds: int = 1,
                horizon: int = HORIZON, seed: int = 0) -> dict:
    """Lockstep robot-steps/s of a fleet (one sim_node and one policy_node for N robots), the
    same with fleet_topic (one message per step each way), and N separate sim_node +
    policy_node pairs (N <= PAIRS_UP_TO), interleaved, for each N."""
    args = ['--ckpt', ckpt] if ckpt else ['--controller', controller or 'flow_compensating']
    work = pathlib.Path(tempfile.mkdtemp(prefix='gyre-bench-fleet-'))
    out = {}
    print(f'policy {args[1]}; lockstep, {episodes} episodes of {horizon} steps per run (the '
          f'first left out: discovery), {rounds} interleaved round(s); robot-steps/s')
    print(f"{'robots':>7}{'fleet':>12}{'fleet_topic':>13}{'N pairs':>12}{'fleet / pairs':>15}"
          f"{'fleet_topic / fleet':>21}")
    for n in robots:
        fleet, batched, pairs = [], [], []
        for r in range(rounds):
            fleet += _fleet_rates(args, n, episodes, horizon, seed, work / f'fleet{n}_{r}')
            batched += _fleet_rates(args, n, episodes, horizon, seed, work / f'batch{n}_{r}',
                                    fleet_topic=True)
            if n <= PAIRS_UP_TO:
                pairs += _pair_rates(args, n, episodes, horizon, seed, work / f'pairs{n}_{r}')
        f, b = float(np.median(fleet)), float(np.median(batched))
        p = float(np.median(pairs)) if pairs else float('nan')
        shown = f'{p:>12,.0f}{f / p:>14.2f}x' if pairs else f"{'not run':>12}{'':>15}"
        print(f'{n:>7}{f:>12,.0f}{b:>13,.0f}{shown}{b / f:>20.2f}x')
        out[n] = {'fleet': f, 'fleet_topic': b, 'pairs': p, 'ratio': f / p,
                  'fleet_topic_ratio': b / f}
    return out
