"""`gyre experiment {paper,blind}`: an agent grid trained as one batch, evaluated on one
held-out set beside the baselines (straight, flow_compensating, oracle), stressed for
robustness, and summarised with the seed as the statistical unit (gyre_trainer.stats) in
tables, figures and a report that judges the paper's claims (gyre_trainer.report).

Grids: `paper` is the paper's whole study (five kinds x blind / with params x seeds, plus the
memory sweep of both history agents: 42 agents at three seeds); `blind` is its five blind
kinds x seeds (15 agents).

Flows: the double gyre, or any flow gyre_sim.flows loads (--flow FILE). In a flow without
parameters the paper grid's agents with parameters are refused by name (use `blind`), and the
stages that vary the double gyre's parameters (the other preset's baselines, the A and omega
robustness conditions) are left out; sensor noise and actuation delay apply to any flow.

Stages, each resumable (an output that is there and still matches its inputs is kept;
training resumes from its train_state.pt), in OUT:
  train/            the batched training run (gyre train layout: one folder per agent), or a
                    copy of a run trained elsewhere (--train-from); with --ray one such run per
                    group of agents, train/<group>/ (gyre_trainer.experiments.cluster)
  eval/*.json       held-out result of every agent's evaluated actor, per-episode successes
  baselines/*.json  straight, flow_compensating, oracle on the same held-out set
  robustness/*.json sensor noise, flow parameters outside the training ranges, actuation delay
  policies/*.pt     the evaluated actor of every agent (checkpoint format of checkpoints/)
  results.json, results.md, report.md, figures/*.png
"""
from __future__ import annotations

import dataclasses
import hashlib
import pathlib
import shutil
import time
from typing import Any, Sequence

import numpy as np
import torch

from gyre_agent.controllers import make_controller
from gyre_agent.policy import Policy
from gyre_sim.episodes import get_preset, heldout_episodes
from gyre_sim.flows import DoubleGyre, load_flow
from gyre_trainer.configs import TD3Config
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.budgets import (BASELINES, BUDGETS, CONTROLLERS, TEST_SET,
                                              grid_agents, trainer_finished, training_groups)
from gyre_trainer.experiments.results import collect_results, read_json, write_json
from gyre_trainer.jsonl import read_records, write_records
from gyre_trainer.labels import AgentSpec
from gyre_trainer.locks import FolderLock
from gyre_trainer.progress import progress
from gyre_trainer.training.online import RunConfig, Trainer, changed_settings


def _sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _bits(success: np.ndarray) -> str:
    return ''.join('1' if s else '0' for s in np.asarray(success, bool))


def _log(msg: str) -> None:
    print(f'# {time.strftime("%H:%M:%S")} {msg}', flush=True)


class Experiment:
    def __init__(self, budget: str, out: str, preset: str = 'paper', command: str = '',
                 threads: int = 0, grid: str = 'paper', train_from: str | None = None,
                 device: str = 'cpu', ray: str | None = None, group_by: str = 'kind',
                 cpus_per_task: int = 1, ray_cpus: int | None = None,
                 flow: str = 'double_gyre') -> None:
        """ray: None (one process), 'local' (a Ray instance on this machine, of ray_cpus
        CPUs or all) or a cluster address; the groups (group_by) then train as separate Ray
        tasks. flow: double_gyre or a flow file (gyre_sim.flows.load_flow)."""
        if budget not in BUDGETS:
            raise ValueError(f'budget {budget!r} is not one of {sorted(BUDGETS)}')
        if ray is not None and train_from:
            raise ValueError('--ray trains the grid; --train-from takes it trained elsewhere: '
                             'give one of them')
        if ray_cpus is not None and ray != 'local':
            raise ValueError(f'--ray-cpus {ray_cpus} sizes a local Ray instance (--ray local); '
                             f'a cluster ({ray or "no --ray"}) has the CPUs its nodes started '
                             'with')
        self.budget = BUDGETS[budget]
        self.grid = grid
        self.preset = get_preset(preset).name
        self.out = pathlib.Path(out)
        self.command = command
        self.threads = threads
        if threads:
            # every stage, not only training: torch's default team of one thread per core
            # stalls whenever another process holds one of the cores
            torch.set_num_threads(threads)
        self.train_from = pathlib.Path(train_from) if train_from else None
        self.flow_spec = flow
        self.flow = load_flow(flow)
        self.agents = grid_agents(self.budget, self.preset, grid)
        if not self.flow.param_names and any(a.spec.with_params for a in self.agents):
            raise ValueError(f'grid {grid} trains agents with the flow\'s parameters; flow '
                             f'{self.flow.flow_id} ({flow}) has none: use the blind grid')
        self.device, self.ray, self.cpus_per_task = device, ray, cpus_per_task
        self.ray_cpus = ray_cpus
        self.group_by = group_by if ray is not None else None
        self.groups = training_groups(self.agents, group_by) if ray is not None else None
        self.timings: dict[str, float] = {}

    def task_args(self) -> dict:
        """Constructor arguments that rebuild this experiment in a Ray worker (one process:
        a worker runs the stage's code itself)."""
        return {'budget': self.budget.name, 'out': str(self.out), 'preset': self.preset,
                'command': self.command, 'threads': self.threads, 'grid': self.grid,
                'device': self.device, 'ray': self.ray, 'group_by': self.group_by or 'kind',
                'cpus_per_task': self.cpus_per_task, 'flow': self.flow_spec}

    @property
    def has_params(self) -> bool:
        """Whether the flow draws parameters per episode (the double gyre's A, eps, omega):
        the other preset and the parameter robustness conditions exist only then."""
        return bool(self.flow.param_names)

    @property
    def flow_record(self) -> dict | None:
        """The flow in experiment.json and results.json (None: the double gyre, as the
        records of earlier builds say by leaving it out)."""
        if self.flow.name == 'double_gyre':
            return None
        return {'id': self.flow.flow_id, 'hash': self.flow.content_hash, 'file': self.flow_spec}

    def run_dir(self, a: AgentSpec) -> pathlib.Path:
        """The gyre train folder that holds agent a: OUT/train, or OUT/train/<group>."""
        if self.groups is None:
            return self.out / 'train'
        return self.out / 'train' / next(g for g, m in self.groups.items() if a in m)

    def agent_dir(self, a: AgentSpec) -> pathlib.Path:
        return self.run_dir(a) / a.label

    # ---------------------------------------------------------------- stages
    def run(self, baselines_only: bool = False, report_only: bool = False) -> dict | None:
        """Every stage under a lock of the results folder (a second `gyre experiment` on it
        is refused)."""
        with FolderLock(self.out, 'gyre experiment'):
            return self._run(baselines_only, report_only)

    def _run(self, baselines_only: bool, report_only: bool) -> dict | None:
        """Every stage, each skipped where its outputs are there, then the results and
        the report. baselines_only: only the stages that need no agent (the baselines
        under both presets, the controllers' robustness), e.g. while the grid still
        trains elsewhere; the full run later takes their outputs as done. Returns the
        results (None with baselines_only)."""
        self.out.mkdir(parents=True, exist_ok=True)
        meta = self.out / 'experiment.json'
        spec = {'grid': self.grid, 'budget': self.budget.training(), 'preset': self.preset,
                'agents': [a.label for a in self.agents], 'flow': self.flow_record}
        old = read_json(meta)
        layout = {'ray_groups': self.group_by}
        if old is not None and old.get('ray_groups') != self.group_by:
            was, now = old.get('ray_groups'), self.group_by
            raise ValueError(
                f'{self.out} was trained {f"as Ray groups by {was}" if was else "in one process"}'
                f'; this run would train {f"as Ray groups by {now}" if now else "in one process"}'
                f' ({"--ray ... --group-by " + was if was else "leave out --ray"} resumes it)')
        if old is not None:
            old_budget = old.get('budget', {})
            was = {'grid': old.get('grid', 'paper'), 'preset': old.get('preset'),
                   'agents': old.get('agents'), 'flow': old.get('flow'),
                   'budget': {k: old_budget.get(k, 0 if k == 'eval_every' else
                                                200 if k == 'validation_episodes' else None)
                              for k in spec['budget']}}
            if was != spec:
                raise ValueError(f'{self.out} holds an experiment with another grid, budget, '
                                 'preset, agents or flow; choose another --out')
            old['budget_spec'] = dataclasses.asdict(self.budget)
            write_json(meta, old)
        else:
            write_json(meta, {**spec, **layout,
                               'budget_spec': dataclasses.asdict(self.budget),
                               'command': self.command,
                               'train_from': str(self.train_from) if self.train_from else None})
        # wall time spent in each stage, summed over resumed invocations (a skipped stage adds
        # 0; an interrupted one adds what it ran)
        timings_path = self.out / 'stage_wall_s.json'
        self.timings = read_json(timings_path) or {}
        if report_only:  # a committed results folder: its records, rendered again
            missing = [str(p) for a in self.agents for p in (
                self.out / 'eval' / f'{a.label}.json', self.agent_dir(a) / 'metrics.jsonl')
                if not p.exists()]
            if missing:
                raise FileNotFoundError(f'--report-only: {self.out} lacks {missing[:3]}'
                                        f'{" and more" if len(missing) > 3 else ""}')
            # the report describes the run that made the records, not this rendering of them
            made = read_json(self.out / 'results.json') or old
            if made is not None:
                self.command = made.get('command', self.command)
                self.train_from = pathlib.Path(made['train_from']) if made.get('train_from') \
                    else None
            results = self.collect()
            from gyre_trainer.experiments.report import write_outputs  # noqa: PLC0415
            write_outputs(self, results)
            return results
        stages = [('baselines', self.baselines)]
        if self.has_params:
            stages.append(('other_preset', self.other_preset))
        stages.append(('robustness', lambda: self.robustness(with_agents=not baselines_only)))
        if not baselines_only:
            stages[:0] = [('train', self.train), ('evaluate_agents', self.evaluate_agents)]
            stages.append(('trajectory', self.trajectory))
        for name, stage in stages:
            t0 = time.perf_counter()
            try:
                stage()
            finally:
                self.timings[name] = round(self.timings.get(name, 0.0)
                                           + time.perf_counter() - t0, 1)
                write_json(timings_path, self.timings)
        if baselines_only:
            return None
        results = self.collect()
        from gyre_trainer.experiments.report import write_outputs  # noqa: PLC0415 - matplotlib
        write_outputs(self, results)
        return results

    def train(self) -> None:
        if self.train_from is not None:
            self.copy_training()
        elif self.groups is not None:
            from gyre_trainer.experiments import cluster  # noqa: PLC0415 - imports ray
            cluster.train_groups(self)
        else:
            self.train_batch(self.agents, self.out / 'train')

    def td3_config(self) -> TD3Config:
        return self.budget.td3_config()

    def train_batch(self, agents: Sequence[AgentSpec], out: pathlib.Path) -> None:
        """Train `agents` as one batch in the gyre train folder `out` (resumed when its
        train_state.pt is there)."""
        b = self.budget
        run = RunConfig(out=str(out), preset=self.preset, eval_every=b.eval_every,
                        eval_episodes=b.validation_episodes, buffer_in_state=False,
                        threads=self.threads, progress=False, device=self.device,
                        flow=self.flow_spec)
        # a finished run is skipped even without its state (results folders leave it out)
        if trainer_finished(out, agents, b.episodes):
            _log(f'train {out.name}: done before, skipped')
            return
        resume = (out / 'train_state.pt').exists()
        trainer = Trainer(agents, self.td3_config(), run, self.command)  # allocates the rings
        _log(f'train {out.name}: {len(agents)} agents x {b.episodes} episodes on '
             f'{trainer.device}{" (resumed)" if resume else ""}')
        trainer.train(resume=resume)

    def train_group(self, group: str) -> str:
        """One Ray group's batch (a Ray task runs this)."""
        self.train_batch(self.groups[group], self.out / 'train' / group)
        return group

    def copy_training(self) -> None:
        """Take the agents of a `gyre train` run folder trained elsewhere (a worktree at a
        fixed commit, another machine): its run.json and per agent the logs and actors,
        complete lines only (the run may still be training)."""
        src = self.train_from
        missing = [a.label for a in self.agents if not (src / a.label / 'metrics.jsonl').exists()]
        if missing:
            raise FileNotFoundError(f'--train-from {src}: no metrics for agents {missing}')
        self._check_trained_as_budget(src)
        self._check_trained_in_flow(src)
        dst = self.out / 'train'
        dst.mkdir(parents=True, exist_ok=True)
        if (src / 'run.json').exists():
            shutil.copyfile(src / 'run.json', dst / 'run.json')
        for a in self.agents:
            (dst / a.label).mkdir(exist_ok=True)
            for name in ('metrics.jsonl', 'evals.jsonl'):
                write_records(dst / a.label / name, read_records(src / a.label / name))
            for name in ('policy.pt', 'best.pt'):
                if (src / a.label / name).exists():
                    shutil.copyfile(src / a.label / name, dst / a.label / name)
        done = min(len(read_records(dst / a.label / 'metrics.jsonl')) for a in self.agents)
        _log(f'train: copied {len(self.agents)} agents from {src} ({done} episodes each)')

    def _check_trained_as_budget(self, src: pathlib.Path) -> None:
        """--train-from: the run must have been trained with this budget's TD3 settings,
        preset and validation, or the report would describe another training."""
        meta = read_json(src / 'run.json')
        if meta is None:
            return  # a folder of actors and logs only: nothing to check against
        diffs = changed_settings(meta, {
            'config': dataclasses.asdict(self.td3_config()),
            'run': {'preset': self.preset, 'eval_every': self.budget.eval_every,
                    'eval_episodes': self.budget.validation_episodes}})
        if diffs:
            raise ValueError(f'--train-from {src}: trained with ' + '; '.join(
                f'{k} {h!r} (budget {self.budget.name}: {w!r})' for k, w, h in diffs))

    def _check_trained_in_flow(self, src: pathlib.Path) -> None:
        """--train-from: every agent's actor was trained in this experiment's flow (by its
        content hash; actors of earlier builds name none: the double gyre)."""
        dg = DoubleGyre().content_hash
        for a in self.agents:
            path = next((p for p in (src / a.label / 'best.pt', src / a.label / 'policy.pt')
                         if p.exists()), None)
            if path is None:
                continue
            meta = Policy.load(path).metadata
            if meta.get('flow_hash', dg) != self.flow.content_hash:
                raise ValueError(
                    f'--train-from {src}: {a.label}/{path.name} was trained in flow '
                    f'{meta.get("flow", "double_gyre")} ({meta.get("flow_hash", dg)}); this '
                    f'experiment runs in {self.flow.flow_id} ({self.flow.content_hash})')

    def policy_path(self, a: AgentSpec) -> pathlib.Path:
        """The agent's actor in its training folder (best.pt or policy.pt by budget)."""
        name = 'best.pt' if self.budget.actor == 'best' else 'policy.pt'
        return self.agent_dir(a) / name

    def kept_policy(self, a: AgentSpec) -> pathlib.Path:
        return self.out / 'policies' / f'{a.label}.pt'

    def actor_of(self, a: AgentSpec) -> tuple[pathlib.Path, str]:
        """The file to load for agent a and the sha256 of its training actor. A committed
        results folder keeps the evaluated actors in policies/ and not the training folders'
        copies: then policies/<label>.pt, with the sha its evaluation recorded."""
        ckpt = self.policy_path(a)
        if ckpt.exists():
            return ckpt, _sha256(ckpt)
        record = read_json(self.out / 'eval' / f'{a.label}.json') or {}
        if self.kept_policy(a).exists() and record.get('policy_sha256'):
            return self.kept_policy(a), record['policy_sha256']
        raise FileNotFoundError(f'{ckpt}: the agent has no {ckpt.name} to evaluate (and no '
                                f'evaluated copy in {self.kept_policy(a)})')

    def trained_episodes(self, a: AgentSpec) -> int:
        rows = read_records(self.agent_dir(a) / 'metrics.jsonl')
        return rows[-1]['episode'] + 1 if rows else 0

    def _map(self, method: str, items: Sequence) -> list:
        """self.<method>(item) for every item: here, or as Ray tasks with --ray."""
        if self.ray is None:
            bar = progress(len(items), method.replace('_', ' '), 'jobs')
            out = []
            for item in items:
                out.append(getattr(self, method)(item))
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
            return out
        from gyre_trainer.experiments import cluster  # noqa: PLC0415 - imports ray
        return cluster.map_tasks(self, method, items)

    def evaluate_agents(self) -> None:
        (self.out / 'eval').mkdir(exist_ok=True)
        (self.out / 'policies').mkdir(exist_ok=True)
        for a in self.agents:
            self.actor_of(a)  # every agent's actor is there before any is evaluated
        done = sum(self._map('evaluate_agent', [a.label for a in self.agents]))
        _log(f'eval: {len(self.agents)} agents on {self.budget.eval_episodes} held-out '
             f'episodes ({done} evaluated now)')

    def evaluate_agent(self, label: str) -> bool:
        """Agent `label` on the test set, unless its result is there for this actor file;
        True when it was evaluated now."""
        a = next(x for x in self.agents if x.label == label)
        n = self.budget.eval_episodes
        path = self.out / 'eval' / f'{a.label}.json'
        ckpt, sha = self.actor_of(a)
        old = read_json(path)
        if old and old.get('policy_sha256') == sha and old.get('episodes') == n and \
                'success_bits' in old and self.kept_policy(a).exists():
            return False
        policy = Policy.load(ckpt)
        res = evaluate(policy, self.preset, n, name=a.label, flow=self.flow)
        rec = {**res.summary(), 'kind': a.spec.kind, 'memory': a.spec.memory,
               'with_params': a.spec.with_params, 'seed': a.seed,
               'set': {'name': TEST_SET, 'episodes': n}, 'actor': ckpt.name,
               'policy_sha256': sha, 'actor_episodes': policy.metadata.get('episodes'),
               'trained_episodes': self.trained_episodes(a),
               'success_bits': _bits(res.success)}
        if old and old.get('episodes') == n and old.get('policy_sha256') is None and \
                abs(old['success_rate'] - rec['success_rate']) > 1e-12:
            _log(f'eval: {a.label} now {rec["success_rate"]:.4f}, was '
                 f'{old["success_rate"]:.4f} (same actor file and set)')
        write_json(path, rec)
        policy.metadata['trained_episodes'] = rec['trained_episodes']
        policy.metadata['evaluation'] = {'heldout_test': res.summary(),
                                         'set': rec['set'], 'command': self.command}
        policy.save(self.kept_policy(a))
        return True

    def baseline(self, job: tuple[str, str]) -> None:
        """Baseline `name` under `preset` on the test set: baselines/name[@preset].json."""
        name, preset = job
        suffix = '' if preset == self.preset else f'@{preset}'
        self._baseline(name, preset, self.out / 'baselines' / f'{name}{suffix}.json')

    def _baseline(self, name: str, preset: str, path: pathlib.Path) -> None:
        n = self.budget.oracle_episodes if name == 'oracle' else self.budget.eval_episodes
        actor = make_controller(name)
        config = dataclasses.asdict(actor.cfg) if name == 'oracle' else {}
        old = read_json(path)
        if old and old.get('episodes') == n and old.get('config', {}) == config and \
                'success_bits' in old:
            return
        t0 = time.perf_counter()
        res = evaluate(actor, preset, n, name=name, flow=self.flow)
        write_json(path, {**res.summary(), 'preset': preset, 'config': config,
                           'set': {'name': TEST_SET, 'episodes': n},
                           'wall_s': round(time.perf_counter() - t0, 1),
                           'success_bits': _bits(res.success)})

    def baselines(self) -> None:
        (self.out / 'baselines').mkdir(exist_ok=True)
        self._map('baseline', [(name, self.preset) for name in BASELINES])
        _log('baselines: ' + ', '.join(BASELINES))

    @property
    def other(self) -> str:
        """The preset the grid is not run under: its baselines say which preset matches the
        paper's numbers."""
        return 'paper-literal' if self.preset == 'paper' else 'paper'

    def other_preset(self) -> None:
        self._map('baseline', [(name, self.other) for name in BASELINES])
        _log(f'baselines under preset {self.other}: ' + ', '.join(BASELINES))

    def conditions(self) -> list[tuple[str, dict]]:
        """(label, evaluate() keyword arguments) of every robustness condition."""
        b, base = self.budget, get_preset(self.preset)
        n = b.robust_episodes
        out = []
        for v in b.velocity_noise:
            out.append((f'velocity_noise={v}', {'sensor_noise': {'velocity': v},
                                                'episodes': n}))
        for z in b.vorticity_noise:
            out.append((f'vorticity_noise={z}', {'sensor_noise': {'vorticity': z},
                                                 'episodes': n}))
        for name, (lo, hi) in b.param_conditions if self.has_params else ():
            label = f'{name}={lo}' if lo == hi else f'{name}=[{lo:.2f},{hi:.2f}]'
            p = dataclasses.replace(base.with_ranges(**{name: (lo, hi)}),
                                    name=f'{base.name}+{label if lo == hi else name}')
            out.append((label, {'pinned': heldout_episodes(n, p, name='robustness'),
                                'preset': p}))
        out.append(('action_delay=1', {'action_delay': 1, 'episodes': n}))
        return out

    def robustness(self, with_agents: bool = True) -> None:
        (self.out / 'robustness').mkdir(exist_ok=True)
        labels = [a.label for a in self.agents] if with_agents else []
        labels += list(CONTROLLERS)
        self._map('robust_policy', labels)
        _log(f'robustness: {len(self.conditions())} conditions x {len(labels)} policies')

    def robust_policy(self, label: str) -> None:
        """Every robustness condition for agent or controller `label`, unless its result is
        there for this actor file."""
        agent = next((a for a in self.agents if a.label == label), None)
        ckpt, sha = self.actor_of(agent) if agent is not None else (None, None)
        path = self.out / 'robustness' / f'{label}.json'
        old = read_json(path)
        if old is not None and old.get('policy_sha256') == sha:  # None: a controller
            return
        actor = Policy.load(ckpt) if ckpt is not None else make_controller(label)
        res: dict[str, Any] = {}
        for cond, kw in self.conditions():
            kw = {'preset': self.preset, **kw}
            res[cond] = evaluate(actor, name=label, flow=self.flow, **kw).summary()
        if sha is not None:
            res['policy_sha256'] = sha
        write_json(path, res)

    def trajectory(self) -> None:
        """figures/trajectory_velhist_vs_naive.png: the first test episode of the first
        velocity-history and naive agents (blind, M = 10) over the flow, unless it is there
        for these actors."""
        first = {a.spec.kind: a for a in reversed(self.agents) if not a.spec.with_params
                 and (not a.spec.is_history or a.spec.memory == 10)}
        shown = [first[k] for k in ('velocity_history', 'naive') if k in first]
        if not shown:
            return
        (self.out / 'figures').mkdir(exist_ok=True)
        figure = self.out / 'figures' / 'trajectory_velhist_vs_naive.png'
        stamp = self.out / 'figures' / 'trajectory.json'
        shas = {a.label: self.actor_of(a)[1] for a in shown}
        if figure.exists() and read_json(stamp) == shas:
            return
        from gyre_trainer.experiments import plots  # noqa: PLC0415 - matplotlib
        traces = [evaluate(Policy.load(self.actor_of(a)[0]), self.preset, 1, name=a.label,
                           keep_trace=True, flow=self.flow) for a in shown]
        plots.plot_trajectories(figure, traces, 0, flow=self.flow)
        write_json(stamp, shas)

    def collect(self) -> dict:
        """results.json from the stages' records (experiments.results)."""
        return collect_results(self)
