"""`gyre experiment paper`: the paper's agent grid, trained as one batch, evaluated on one
held-out set beside the baselines (straight, flow_compensating, oracle), stressed for
robustness, and summarised in a table, figures and a short report.

Stages, each resumable (a stage whose output exists is skipped; training resumes from its
train_state.pt), in OUT:
  train/            the batched training run (gyre train layout: one folder per agent)
  eval/*.json       held-out summary of every final policy
  baselines/*.json  straight, flow_compensating, oracle on the same held-out set
  robustness/*.json sensor noise, flow parameters outside the training ranges, actuation delay
  results.json, results.md, report.md, figures/*.png
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import time
from typing import Any, Sequence

import numpy as np

from gyre_agent.controllers import make_controller
from gyre_agent.observations import KINDS, ObservationSpec
from gyre_agent.policy import Policy
from gyre_sim.episodes import get_preset, heldout_episodes
from gyre_trainer.evaluation import evaluate, wilson_interval
from gyre_trainer.td3 import TD3Config
from gyre_trainer.train import AgentSpec, RunConfig, Trainer

# Held-out success rates the paper reports (its Table / text), by (kind, with_params).
PAPER_SUCCESS = {('naive', False): 0.49, ('velocity', False): 0.60, ('vorticity', False): 0.58,
                 ('velocity_history', False): 0.71, ('vorticity_history', False): 0.60,
                 ('naive', True): 0.49, ('velocity', True): 0.49, ('vorticity', True): 0.54}
BASELINES = ('straight', 'flow_compensating', 'oracle')
HISTORY = ('velocity_history', 'vorticity_history')


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    episodes: int
    """Training episodes per agent."""
    warmup_episodes: int
    seeds: tuple[int, ...]
    memories: tuple[int, ...]
    """Memory sweep of the (blind) history agents; M = 10 is the grid's own."""
    eval_episodes: int
    """Held-out episodes for agents, straight and flow_compensating."""
    oracle_episodes: int
    robust_episodes: int
    hidden: int = 256
    batch_size: int = 256
    buffer_size: int = 1_000_000
    utd: float = 0.25
    bf16: bool = True
    velocity_noise: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1)
    vorticity_noise: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5)
    A_values: tuple[float, ...] = (0.1, 0.3, 0.5, 0.7)
    omega_ranges: tuple[tuple[float, float], ...] = ((0.2, 0.5), (0.5, 2 * math.pi / 3),
                                                     (2 * math.pi / 3, 3.5))


BUDGETS = {
    'paper': Budget('paper', 8000, 200, (1, 5, 10), (5, 10, 15), 1000, 1000, 500),
    # What fits a few hours here, all stages. Measured with `--threads 2` on this 2-core
    # machine: a round of the 42-agent batch (8 episodes each; 800 batched updates at UTD
    # 1/8) takes 130-190 s, so 600 episodes train in about 2.2 h and the evaluations add about
    # 15 min. UTD 1/4 would double the training; the paper budget (8000 episodes, UTD 1/4) is
    # about three days. `--estimate` (a 10k buffer, warm caches) reads low: 100-130 ms per
    # batched update against 160-230 ms in the run. A smaller buffer keeps 42 rings in memory.
    'cpu': Budget('cpu', 600, 200, (1, 5, 10), (5, 10, 15), 1000, 1000, 200,
                  buffer_size=250_000, utd=0.125),
    'smoke': Budget('smoke', 16, 8, (1,), (5, 10), 12, 4, 6, hidden=32, batch_size=64,
                    buffer_size=20_000, bf16=False, velocity_noise=(0.0, 0.05),
                    vorticity_noise=(0.0, 0.25),
                    A_values=(0.1, 0.7), omega_ranges=((0.2, 0.5),)),
}


def grid_agents(budget: Budget, preset: str) -> list[AgentSpec]:
    """Five kinds x {blind, with params} x seeds, plus the memory sweep (blind)."""
    varied = get_preset(preset).varied
    agents = []
    for kind in KINDS:
        for with_params in (False, True):
            memory = 10 if kind in HISTORY else 1
            agents += [AgentSpec(ObservationSpec(kind, memory, with_params, varied), s)
                       for s in budget.seeds]
    for kind in HISTORY:
        for m in budget.memories:
            if m != 10:
                agents += [AgentSpec(ObservationSpec(kind, m, False, varied), s)
                           for s in budget.seeds]
    return agents


def _write_json(path: pathlib.Path, data: Any) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(data, indent=2) + '\n')
    os.replace(tmp, path)


def _log(msg: str) -> None:
    print(f'# {time.strftime("%H:%M:%S")} {msg}', flush=True)


class Experiment:
    def __init__(self, budget: str, out: str, preset: str = 'paper', command: str = '',
                 threads: int = 0) -> None:
        if budget not in BUDGETS:
            raise ValueError(f'budget {budget!r} is not one of {sorted(BUDGETS)}')
        self.budget = BUDGETS[budget]
        self.preset = get_preset(preset).name
        self.out = pathlib.Path(out)
        self.command = command
        self.threads = threads
        self.agents = grid_agents(self.budget, self.preset)
        self.timings: dict[str, float] = {}

    # ---------------------------------------------------------------- stages
    def run(self) -> dict:
        self.out.mkdir(parents=True, exist_ok=True)
        meta = self.out / 'experiment.json'
        spec = {'budget': dataclasses.asdict(self.budget), 'preset': self.preset,
                'agents': [a.label for a in self.agents]}
        if meta.exists():
            old = json.loads(meta.read_text())
            if {k: old.get(k) for k in spec} != json.loads(json.dumps(spec)):
                raise ValueError(f'{self.out} holds an experiment with another budget, preset '
                                 'or grid; choose another --out')
        else:
            _write_json(meta, {**spec, 'command': self.command})
        # wall time spent in each stage, summed over resumed invocations (a skipped stage adds
        # 0; an interrupted one adds what it ran)
        timings_path = self.out / 'stage_wall_s.json'
        self.timings = json.loads(timings_path.read_text()) if timings_path.exists() else {}
        for stage in (self.train, self.evaluate_agents, self.baselines, self.other_preset,
                      self.robustness):
            t0 = time.perf_counter()
            try:
                stage()
            finally:
                name = stage.__name__
                self.timings[name] = round(self.timings.get(name, 0.0)
                                           + time.perf_counter() - t0, 1)
                _write_json(timings_path, self.timings)
        results = self.collect()
        from gyre_trainer.report import write_outputs  # noqa: PLC0415 - matplotlib
        write_outputs(self, results)
        return results

    def train(self) -> None:
        b = self.budget
        run = RunConfig(out=str(self.out / 'train'), preset=self.preset, eval_every=0,
                        save_buffer=False, threads=self.threads, progress=False)
        cfg = TD3Config(episodes=b.episodes, warmup_episodes=b.warmup_episodes,
                        hidden=b.hidden, batch_size=b.batch_size, buffer_size=b.buffer_size,
                        updates_per_step=b.utd, bf16=b.bf16)
        resume = (self.out / 'train' / 'train_state.pt').exists()
        if resume and trainer_finished(self.out / 'train', self.agents, b.episodes):
            _log('train: done before, skipped')
            return
        trainer = Trainer(self.agents, cfg, run, self.command)  # allocates the replay rings
        _log(f'train: {len(self.agents)} agents x {b.episodes} episodes'
             f'{" (resumed)" if resume else ""}')
        trainer.train(resume=resume)

    def policy_path(self, a: AgentSpec) -> pathlib.Path:
        return self.out / 'train' / a.label / 'policy.pt'

    def evaluate_agents(self) -> None:
        (self.out / 'eval').mkdir(exist_ok=True)
        for a in self.agents:
            path = self.out / 'eval' / f'{a.label}.json'
            if path.exists():
                continue
            s = evaluate(Policy.load(self.policy_path(a)), self.preset, self.budget.eval_episodes,
                         name=a.label).summary()
            _write_json(path, {**s, 'kind': a.spec.kind, 'memory': a.spec.memory,
                               'with_params': a.spec.with_params, 'seed': a.seed})
        _log(f'eval: {len(self.agents)} agents on {self.budget.eval_episodes} held-out episodes')

    def baselines(self) -> None:
        (self.out / 'baselines').mkdir(exist_ok=True)
        for name in BASELINES:
            path = self.out / 'baselines' / f'{name}.json'
            if path.exists():
                continue
            n = self.budget.oracle_episodes if name == 'oracle' else self.budget.eval_episodes
            t0 = time.perf_counter()
            s = evaluate(make_controller(name), self.preset, n, name=name).summary()
            s['wall_s'] = round(time.perf_counter() - t0, 1)
            _write_json(path, s)
        _log('baselines: ' + ', '.join(BASELINES))

    @property
    def other(self) -> str:
        """The preset the grid is not run under: its baselines say which preset matches the
        paper's numbers (an oracle that knows the flow bounds what any agent can reach)."""
        return 'paper-literal' if self.preset == 'paper' else 'paper'

    def other_preset(self) -> None:
        for name in BASELINES:
            path = self.out / 'baselines' / f'{name}@{self.other}.json'
            if path.exists():
                continue
            n = self.budget.oracle_episodes if name == 'oracle' else self.budget.eval_episodes
            s = evaluate(make_controller(name), self.other, n, name=name).summary()
            _write_json(path, {**s, 'preset': self.other})
        _log(f'baselines under preset {self.other}: ' + ', '.join(BASELINES))

    def conditions(self) -> list[tuple[str, dict]]:
        """(label, evaluate() keyword arguments) of every robustness condition."""
        b, base = self.budget, get_preset(self.preset)
        n = b.robust_episodes
        out = []
        for v in b.velocity_noise:
            out.append((f'velocity_noise={v}', {'sensor_noise': (v, 0.0), 'episodes': n}))
        for z in b.vorticity_noise:
            out.append((f'vorticity_noise={z}', {'sensor_noise': (0.0, z), 'episodes': n}))
        for A in b.A_values:
            p = dataclasses.replace(base, name=f'{base.name}+A={A}', A=(A, A))
            out.append((f'A={A}', {'pinned': heldout_episodes(n, p, name='robustness'),
                                   'preset': p}))
        for lo, hi in b.omega_ranges:
            p = dataclasses.replace(base, name=f'{base.name}+omega', omega=(lo, hi))
            out.append((f'omega=[{lo:.2f},{hi:.2f}]',
                        {'pinned': heldout_episodes(n, p, name='robustness'), 'preset': p}))
        out.append(('action_delay=1', {'action_delay': 1, 'episodes': n}))
        return out

    def robustness(self) -> None:
        (self.out / 'robustness').mkdir(exist_ok=True)
        conds = self.conditions()
        actors = [(a.label, lambda a=a: Policy.load(self.policy_path(a))) for a in self.agents]
        actors += [(name, lambda name=name: make_controller(name))
                   for name in ('straight', 'flow_compensating')]
        for label, make in actors:
            path = self.out / 'robustness' / f'{label}.json'
            if path.exists():
                continue
            actor = make()
            res = {}
            for cond, kw in conds:
                kw = {'preset': self.preset, **kw}
                res[cond] = evaluate(actor, name=label, **kw).summary()
            _write_json(path, res)
        _log(f'robustness: {len(conds)} conditions x {len(actors)} policies')

    # ---------------------------------------------------------------- results
    def collect(self) -> dict:
        evals = {a.label: json.loads((self.out / 'eval' / f'{a.label}.json').read_text())
                 for a in self.agents}
        groups: dict[tuple, list[dict]] = {}
        for a in self.agents:
            groups.setdefault((a.spec.kind, a.spec.memory, a.spec.with_params), []) \
                .append(evals[a.label])
        rows = []
        for (kind, memory, wp), ss in groups.items():
            succ = sum(round(s['success_rate'] * s['episodes']) for s in ss)
            n = sum(s['episodes'] for s in ss)
            rows.append({'kind': kind, 'memory': memory, 'with_params': wp,
                         'seeds': [s['seed'] for s in ss],
                         'success_rate': float(np.mean([s['success_rate'] for s in ss])),
                         'success_ci95': list(wilson_interval(succ, n)),
                         'per_seed_success': [s['success_rate'] for s in ss],
                         'mean_return': float(np.mean([s['mean_return'] for s in ss])),
                         'mean_distance_cost': float(np.mean([s['mean_distance_cost']
                                                              for s in ss])),
                         'mean_control_cost': float(np.mean([s['mean_control_cost']
                                                             for s in ss])),
                         'paper_success': PAPER_SUCCESS.get((kind, wp)) if
                         kind not in HISTORY or memory == 10 else None})
        baselines = {n: json.loads((self.out / 'baselines' / f'{n}.json').read_text())
                     for n in BASELINES}
        other = {n: json.loads((self.out / 'baselines' / f'{n}@{self.other}.json').read_text())
                 for n in BASELINES}
        robust = {p.stem: json.loads(p.read_text())
                  for p in sorted((self.out / 'robustness').glob('*.json'))}
        results = {'budget': self.budget.name, 'preset': self.preset, 'agents': rows,
                   'per_agent': evals, 'baselines': baselines,
                   'other_preset': {'preset': self.other, 'baselines': other},
                   'robustness': robust, 'budget_spec': dataclasses.asdict(self.budget),
                   'stage_wall_s': self.timings, 'command': self.command}
        _write_json(self.out / 'results.json', results)
        return results


def estimate_wall_time(budget: str, preset: str = 'paper', updates: int = 10,
                       steps: int = 50, threads: int = 0) -> dict:
    """Time a few batched updates and env steps of the budget's whole grid and project the
    training wall time (updates dominate: 8 envs x 800 steps x utd updates per round)."""
    import torch  # noqa: PLC0415
    if threads:
        torch.set_num_threads(threads)
    b = BUDGETS[budget]
    agents = grid_agents(b, preset)
    cfg = TD3Config(episodes=b.episodes, warmup_episodes=b.warmup_episodes, hidden=b.hidden,
                    batch_size=b.batch_size, buffer_size=max(b.batch_size, 10_000),
                    updates_per_step=b.utd, bf16=b.bf16)
    tr = Trainer(agents, cfg, RunConfig(out='/nonexistent', preset=preset, eval_every=0,
                                        progress=False))
    tr.buffer.size = tr.buffer.capacity  # zeros are as fast to learn from as data
    idx = tr.buffer.sample_indices(tr.td3.generators, cfg.batch_size, updates + 1)
    noise = tr.td3.smoothing_noise(cfg.batch_size, updates + 1)
    tr.td3.update(tr.buffer.gather(idx[0]), noise[0])  # warm-up of the kernels
    t0 = time.perf_counter()
    for u in range(1, updates + 1):
        tr.td3.update(tr.buffer.gather(idx[u]), noise[u])
    per_update = (time.perf_counter() - t0) / updates
    for a, env in zip(agents, tr.envs):
        env.reset(seed=[a.seed] * cfg.envs_per_agent)
    obs = tr._normalise([env.core.builder.observe(env.core.readings()).astype(np.float32)
                         for env in tr.envs])
    t0 = time.perf_counter()
    for _ in range(steps):
        with torch.no_grad():
            acts = tr.td3.act(obs).numpy()
        outs = [env.step(acts[i] * 0.2) for i, env in enumerate(tr.envs)]
        obs = tr._normalise([o[0] for o in outs])
    per_step = (time.perf_counter() - t0) / steps
    rounds = b.episodes // cfg.envs_per_agent
    train_rounds = rounds - b.warmup_episodes // cfg.envs_per_agent
    steps_per_round = 800
    hours = (rounds * steps_per_round * per_step + train_rounds * steps_per_round *
             cfg.envs_per_agent * b.utd * per_update) / 3600
    return {'agents': len(agents), 'ms_per_batched_update': 1e3 * per_update,
            'ms_per_agent_update': 1e3 * per_update / len(agents),
            'ms_per_env_step_all_agents': 1e3 * per_step, 'training_hours': hours}


def trainer_finished(run_dir: pathlib.Path, agents: Sequence[AgentSpec], episodes: int) -> bool:
    """True when every agent's metrics reach the last episode (the run completed)."""
    for a in agents:
        path = run_dir / a.label / 'metrics.jsonl'
        if not path.exists() or not (run_dir / a.label / 'policy.pt').exists():
            return False
        lines = path.read_text().splitlines()
        try:
            if not lines or json.loads(lines[-1])['episode'] != episodes - 1:
                return False
        except (json.JSONDecodeError, KeyError):
            return False
    return True
