"""Online training of K TD3 agents in one process (`gyre train`).

Each agent has its own envs (envs_per_agent episodes in parallel, stepped with every other
agent's as one physics batch: gyre_sim.env.AgentEnvs), RNG streams, replay ring and Adam
moments; all agents' networks update together as one batched computation
(td3.BatchedTD3). Episodes of all agents end together (fixed horizon), so a *round* is one
horizon of steps; checkpoints are taken at round boundaries, which makes resume exact.

Layout of an output folder runs/NAME:
  run.json                    agents, config, command (written once)
  <label>/metrics.jsonl       one line per finished training episode
  <label>/evals.jsonl         periodic evaluations on the validation set
  <label>/policy.pt           latest actor (the checkpoint format of docs/design.md)
  <label>/best.pt             actor of the best validation success so far
  train_state.pt              full state for --resume (networks, targets, optimisers, RNGs,
                              counters, replay buffer)
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import shutil
import sys
import time
from collections import deque
from typing import Any, Sequence

import numpy as np
import torch

from gyre_agent.contract.constants import HORIZON, U_MAX
from gyre_agent.policy import Policy, atomic_torch_save, load_torch_file
from gyre_sim.env import AgentEnvs, Separation
from gyre_sim.flows import load_flow
from gyre_sim.episodes import Episodes, get_preset, heldout_episodes
from gyre_sim.reward import is_success
from gyre_trainer.algo.device import resolve_device
from gyre_trainer.algo.graphs import UpdateStep
from gyre_trainer.algo.replay import ReplayBuffer
from gyre_trainer.algo.td3 import BatchedTD3, scale_action
from gyre_trainer.configs import RunConfig, TD3Config
from gyre_trainer.evaluation import evaluate
from gyre_trainer.jsonl import read_records, write_records
from gyre_trainer.locks import FolderLock
from gyre_trainer.progress import progress
from gyre_trainer.labels import AgentSpec
from gyre_trainer.training.agents import agent_normalisation, env_seeds, export_policy, normalise

STATE_FORMAT = 'gyre.train_state/1'
MA_WINDOW = 200
RUN_FIXED = ('preset', 'eval_every', 'eval_episodes')
"""Run options a resume must not change (they change the episodes or the validation)."""


class ResumeMismatch(ValueError):
    """--resume with settings that differ from the run's, naming each flag and both values."""


REFILL_ROUNDS = 2
"""Collection rounds after a resume without replay buffer before updates start again."""


def changed_settings(recorded: dict, wanted: dict) -> list[tuple[str, Any, Any]]:
    """(name, wanted value, recorded value) of each setting that differs between a run's
    record and the settings wanted now: the TD3Config fields under 'config' but the number of
    episodes (more episodes extend a run) and the RUN_FIXED options under 'run'. A setting
    the record lacks (an older run) is not a difference."""
    diffs = []
    for part, names in (('config', None), ('run', RUN_FIXED)):
        was, now = recorded.get(part) or {}, wanted.get(part) or {}
        diffs += [(k, now[k], was[k]) for k in (names or now)
                  if k != 'episodes' and k in now and k in was and now[k] != was[k]]
    return diffs


def warm_start_controller(cfg: TD3Config, agents: Sequence[AgentSpec]):
    """The controller of cfg.warm_start (None without one), checked against the agents: it
    must act on observations each agent has, and there must be a warm-up to clone from."""
    if not cfg.warm_start:
        return None
    from gyre_agent.controllers import make_controller, uses_readings  # noqa: PLC0415
    ctl = make_controller(cfg.warm_start)  # ValueError names the installed ones
    if uses_readings(ctl):
        raise ValueError(f'--warm-start {cfg.warm_start} acts on raw readings, not on an '
                         'observation an agent has')
    other = [a.label for a in agents if a.spec != ctl.spec]
    if other:
        raise ValueError(f'--warm-start {cfg.warm_start} reads {ctl.spec.kind} observations '
                         f'(M = {ctl.spec.memory}); the agents {other} observe otherwise')
    if cfg.warmup_episodes == 0:
        raise ValueError(f'--warm-start {cfg.warm_start} needs --warmup-episodes > 0: the '
                         'controller acts in the warm-up, and the actor is cloned from it')
    return ctl


def _tensors(obj, name: str = 'td3'):
    """(path, tensor) of every floating tensor in a nested state (the learner's weights,
    targets and Adam moments)."""
    if isinstance(obj, torch.Tensor):
        if obj.is_floating_point():
            yield name, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _tensors(v, f'{name}.{k}')
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _tensors(v, f'{name}[{i}]')


class Trainer:
    def __init__(self, agents: Sequence[AgentSpec], cfg: TD3Config, run: RunConfig,
                 command: str = '') -> None:
        if not agents:
            raise ValueError('need at least one agent to train')
        labels = [a.label for a in agents]
        if len(set(labels)) != len(labels):
            raise ValueError(f'duplicate agents in one run: {labels}')
        self.agents, self.cfg, self.run = list(agents), cfg, run
        self.preset = get_preset(run.preset)
        self.command = command
        self.out = pathlib.Path(run.out)
        self.k = len(agents)
        n = cfg.envs_per_agent
        if cfg.episodes % n or cfg.warmup_episodes % n:
            raise ValueError(f'episodes ({cfg.episodes}) and warmup_episodes '
                             f'({cfg.warmup_episodes}) must be multiples of envs_per_agent ({n})')
        self.rounds = cfg.episodes // n
        self.warmup_rounds = cfg.warmup_episodes // n
        self.refill_to = 0  # transitions to collect before updating (resume without buffer)
        self.flow = load_flow(run.flow)
        self.separation = Separation(run.separation_radius, run.separation_weight)
        self.envs = AgentEnvs([a.spec for a in agents], n, self.preset, flow=self.flow,
                              fleet=run.fleet, separation=self.separation)
        dims = [a.spec.dim for a in agents]
        self.width = max(dims)
        self.loc, self.scale = agent_normalisation([a.spec for a in agents], self.preset)
        self.device = resolve_device(run.device)
        graph = self.device.type == 'cuda' and run.cuda_graph
        self.td3 = BatchedTD3(cfg, dims, [a.seed for a in agents], self.device,
                              capturable=graph)
        self.buffer = ReplayBuffer(self.k, min(cfg.buffer_size, cfg.episodes * HORIZON),
                                   self.width, self.device)
        self.update = UpdateStep(self.td3, self.buffer, graph)
        self.warm_start = warm_start_controller(cfg, self.agents)
        self.round = 0
        self.env_steps = 0
        self.update_credit = 0.0
        self.best = [-1.0] * self.k
        self.recent = [deque(maxlen=MA_WINDOW) for _ in agents]
        self.validation: Episodes | None = None
        self.writers: list = []  # TensorBoard, one per agent
        self.round_seconds: list[tuple[bool, float]] = []
        """(warm-up round?, wall seconds of its collection and updates) of every round run."""
        self._sums: dict[str, torch.Tensor] = {}
        self._counts: dict[str, int] = {}
        if run.eval_every:
            self.validation = heldout_episodes(run.eval_episodes, self.preset, name='validation')

    # ------------------------------------------------------------------ helpers
    def _normalise(self, obs_list: Sequence[np.ndarray]) -> torch.Tensor:
        return normalise(obs_list, self.loc, self.scale).to(self.device)

    def policy_of(self, i: int) -> Policy:
        a = self.agents[i]
        meta = {'name': a.label, 'seed': a.seed, 'preset': self.preset.name,
                'flow': self.flow.flow_id, 'flow_hash': self.flow.content_hash,
                'config': dataclasses.asdict(self.cfg), 'env_steps': self.env_steps // self.k,
                'episodes': self.round * self.cfg.envs_per_agent, 'updates': self.td3.updates,
                'command': self.command}
        return export_policy(self.td3, i, a.spec, self.loc[i], self.scale[i], meta)

    def _agent_dir(self, i: int) -> pathlib.Path:
        return self.out / self.agents[i].label

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        envs = [{'rngs': [json.dumps(r) for r in rngs],
                 'episodes': [torch.from_numpy(np.array(f)) for f in episodes]}
                for rngs, episodes in self.envs.get_state()]
        return {'format': STATE_FORMAT, 'labels': [a.label for a in self.agents],
                'config': dataclasses.asdict(self.cfg), 'round': self.round,
                'env_steps': self.env_steps, 'update_credit': self.update_credit,
                'best': self.best, 'recent': [list(r) for r in self.recent],
                'td3': self.td3.state_dict(), 'envs': envs,
                'buffer': self.buffer.state_dict() if self.run.buffer_in_state else None,
                'run': {k: getattr(self.run, k) for k in RUN_FIXED},
                'torch_rng': torch.get_rng_state()}

    def check_resume(self, s: dict[str, Any]) -> None:
        """Refuse (ResumeMismatch, naming every flag with both values) a resume whose
        settings would change the run: the agents, any TD3Config field but the number of
        episodes (more episodes extend the run), the preset and the validation settings."""
        if s.get('format') != STATE_FORMAT:
            raise ResumeMismatch(f'train state format {s.get("format")!r} is not '
                                 f'{STATE_FORMAT!r}')
        if s['labels'] != [a.label for a in self.agents]:
            raise ResumeMismatch(f"--resume: the run trains {s['labels']}, these flags give "
                                 f'{[a.label for a in self.agents]}')
        was = dict(s['config'])
        diffs = changed_settings(
            {'config': was, 'run': s.get('run') or self._run_json().get('run', {})},
            {'config': dataclasses.asdict(self.cfg),
             'run': {k: getattr(self.run, k) for k in RUN_FIXED}})
        if diffs:
            raise ResumeMismatch('--resume would change the run: ' + '; '.join(
                f'--{k.replace("_", "-")} {new!r} (the run has {old!r})'
                for k, new, old in diffs))
        for key, kind in (('round', int), ('env_steps', int), ('update_credit', float)):
            v = s[key]
            if isinstance(v, bool) or not isinstance(v, (int, float) if kind is float else int) \
                    or v < 0 or not math.isfinite(v):
                raise ValueError(f'{key} = {v!r} is not a count')
        if len(s['best']) != self.k or len(s['recent']) != self.k or len(s['envs']) != self.k:
            raise ValueError(f"best, recent and envs must hold one entry per agent ({self.k})")
        if not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in s['best']):
            raise ValueError(f"best = {s['best']!r} is not a list of success rates")
        bad = [name for name, t in _tensors(s['td3']) if not torch.isfinite(t).all()]
        if bad:
            raise ValueError(f'non-finite values in {bad[:3]}: the run diverged or the file '
                             'is corrupt; --restart starts it again')
        done = s['round'] * self.cfg.envs_per_agent
        if self.cfg.episodes < done:
            raise ResumeMismatch(f'--resume: --episodes {self.cfg.episodes} is fewer than the '
                                 f'{done} episodes the run has done')
        if s['buffer'] is not None and s['buffer']['size'] > self.buffer.capacity:
            raise ResumeMismatch(f'--resume: the saved replay holds {s["buffer"]["size"]} '
                                 f'transitions per agent, more than --episodes '
                                 f'{self.cfg.episodes} can hold ({self.buffer.capacity})')
        if self.cfg.episodes != was['episodes']:
            print(f'# --resume: extending the run from {was["episodes"]} to '
                  f'{self.cfg.episodes} episodes per agent', file=sys.stderr, flush=True)

    def _run_json(self) -> dict:
        try:
            return json.loads((self.out / 'run.json').read_text())
        except (OSError, json.JSONDecodeError):
            return {}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.check_resume(s)
        self.round, self.env_steps = s['round'], s['env_steps']
        self.update_credit, self.best = s['update_credit'], list(s['best'])
        self.recent = [deque(r, maxlen=MA_WINDOW) for r in s['recent']]
        self.td3.load_state_dict(s['td3'])
        self.envs.set_state([([json.loads(st) for st in es['rngs']],
                              Episodes.from_arrays(t.numpy() for t in es['episodes']))
                             for es in s['envs']])
        if s['buffer'] is not None:
            self.buffer.load_state_dict(s['buffer'])
        else:
            # an inexact resume: collect REFILL_ROUNDS rounds (at most the warm-up's
            # transitions) with the current policy before updating again, rather than fitting
            # the first few batches over and over; like warm-up steps, these earn no updates.
            # Not the whole warm-up: a grid resumed 136 episodes before its end spent them all
            # refilling 160,000 transitions and never updated again.
            rounds = min(self.warmup_rounds, REFILL_ROUNDS)
            self.refill_to = min(self.buffer.capacity,
                                 rounds * HORIZON * self.cfg.envs_per_agent)
            print(f'# resumed without a replay buffer: refilling {self.refill_to} transitions '
                  'per agent before the next update', file=sys.stderr, flush=True)
        torch.set_rng_state(s['torch_rng'])

    def save_state(self) -> None:
        atomic_torch_save(self.state_dict(), self.out / 'train_state.pt')

    def _truncate_logs(self) -> None:
        """On resume, drop log lines written after the checkpoint (no duplicates, no gaps)."""
        done = self.round * self.cfg.envs_per_agent
        for i in range(self.k):
            for name, key in (('metrics.jsonl', 'episode'), ('evals.jsonl', 'train_episodes')):
                path = self._agent_dir(i) / name
                if path.exists():  # a torn last line of a killed run is dropped with the rest
                    write_records(path, [r for r in read_records(path) if (
                        r[key] < done if key == 'episode' else r[key] <= done)])

    # ------------------------------------------------------------------ loop
    def start(self, resume: bool, restart: bool = False) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        state_path = self.out / 'train_state.pt'
        if resume:
            if not state_path.exists():
                raise FileNotFoundError(
                    f'--resume: no {state_path} to resume from (the run stopped before its '
                    'first save); --restart starts it again from scratch')
            state = load_torch_file(state_path, 'train state')
            try:
                self.load_state_dict(state)
            except ResumeMismatch:
                raise
            except (KeyError, TypeError, ValueError, RuntimeError, IndexError,
                    AttributeError) as e:  # a state that is a dict but not a whole one
                raise ValueError(f'{state_path}: not a usable train state '
                                 f'({type(e).__name__}: {e})') from None
            self._truncate_logs()
        else:
            held = [p for p in [state_path, self.out / 'run.json',
                                *(self.out / a.label for a in self.agents)] if p.exists()]
            if held and restart:
                for p in held:
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
            elif held:
                raise FileExistsError(f'{self.out} already holds a run; --resume continues it, '
                                      '--restart starts it again (deleting what is there), or '
                                      'choose another --out')
            for i in range(self.k):
                self._agent_dir(i).mkdir(parents=True)
            self.envs.reset([env_seeds(a.seed, self.cfg.envs_per_agent) for a in self.agents])
            meta = {'agents': [{'label': a.label, 'seed': a.seed, 'spec': a.spec.to_dict()}
                               for a in self.agents],
                    'config': dataclasses.asdict(self.cfg), 'run': dataclasses.asdict(self.run),
                    'command': self.command}
            (self.out / 'run.json').write_text(json.dumps(meta, indent=2) + '\n')

    def train(self, resume: bool = False, restart: bool = False) -> None:
        """Train to cfg.episodes (resume: from the state in the run folder; restart: from
        scratch, deleting what it holds), the folder locked against a second writer."""
        with FolderLock(self.out, 'gyre train'):
            self._train(resume, restart)

    def _train(self, resume: bool, restart: bool) -> None:
        if self.run.threads:
            torch.set_num_threads(self.run.threads)
        self.start(resume, restart)
        if self.run.tensorboard:
            from torch.utils.tensorboard import SummaryWriter  # noqa: PLC0415 - only if asked
            self.writers = [SummaryWriter(str(pathlib.Path(self.run.tensorboard) / a.label))
                            for a in self.agents]
        cfg, n = self.cfg, self.cfg.envs_per_agent
        raw = self.envs.observe()
        obs = self._normalise(raw)
        logs = [open(self._agent_dir(i) / 'metrics.jsonl', 'a') for i in range(self.k)]
        bar = progress(self.rounds * n, 'train', 'episodes', self.run.progress,
                       initial=self.round * n)
        last_save = t_round = time.monotonic()
        updates_before = self.td3.updates
        try:
            while self.round < self.rounds:
                ret = np.zeros((self.k, n))
                dist = np.zeros((self.k, n))
                ctrl = np.zeros((self.k, n))
                warm = self.round < self.warmup_rounds
                for _ in range(HORIZON):
                    with torch.no_grad():
                        if warm and self.warm_start is not None:
                            action = self._warm_start_actions(raw)
                        elif warm:
                            action = self.td3.uniform_actions(n)
                        else:
                            noise = self.td3.exploration(n) * cfg.exploration_noise
                            action = (self.td3.act(obs) + noise).clamp(-1.0, 1.0)
                    command = scale_action(action, U_MAX).double().cpu().numpy()
                    next_raw, reward, terminated, truncated, info = self.envs.step(command)
                    next_obs = self._normalise(next_raw)
                    final = self._normalise(info['final_obs']) if truncated.any() else next_obs
                    term = torch.from_numpy(terminated.astype(np.float32))
                    self.buffer.add(obs, action, torch.from_numpy(reward.astype(np.float32)),
                                    final, term)
                    obs, raw = next_obs, next_raw
                    self.env_steps += self.k * n
                    ret += reward
                    dist += info['distance_cost']
                    ctrl += info['control_cost']
                    if not warm:
                        self._learn(n)
                hits = info['hits']
                now = time.monotonic()
                self.round_seconds.append((warm, now - t_round))
                self._log_round(logs, ret, dist, ctrl, hits)
                self.round += 1
                if self.warm_start is not None and self.round == self.warmup_rounds:
                    self._clone_warm_start()
                ups = (self.td3.updates - updates_before) / max(now - t_round, 1e-9)
                t_round, updates_before = now, self.td3.updates
                self._log_tensorboard(ret, hits, ups)
                if bar is not None:
                    ma = ' '.join(f'{np.mean(r):.2f}' for r in self.recent[:6] if r)
                    bar.set_postfix_str(f'{ups:,.0f} updates/s, success(ma200) {ma}')
                    bar.update(n)
                if self.run.eval_every and (self.round * n) % self.run.eval_every == 0:
                    self._evaluate()
                for i in range(self.k):
                    self.policy_of(i).save(self._agent_dir(i) / 'policy.pt')
                due = time.monotonic() - last_save >= 60.0 * self.run.checkpoint_minutes
                if due or self.round == self.rounds:
                    for f in logs:
                        f.flush()
                        os.fsync(f.fileno())
                    self.save_state()
                    last_save = time.monotonic()
        finally:
            for f in logs:
                f.close()
            if bar is not None:
                bar.close()
            for w in self.writers:
                w.close()

    def _scalars(self, name: str, values: torch.Tensor) -> None:
        """Sum a per-agent (K,) quantity of the updates of this round (TensorBoard)."""
        if self.writers:
            self._sums[name] = self._sums.get(name, 0.0) + values.double()
            self._counts[name] = self._counts.get(name, 0) + 1

    def _log_tensorboard(self, ret, hits, ups: float) -> None:
        if not self.writers:
            return
        episodes = self.round * self.cfg.envs_per_agent
        means = {k: (v / self._counts[k]).tolist() for k, v in self._sums.items()}
        self._sums, self._counts = {}, {}
        for i, w in enumerate(self.writers):
            w.add_scalar('train/return', float(np.mean(ret[i])), episodes)
            w.add_scalar('train/success', float(np.mean(is_success(hits[i]))), episodes)
            w.add_scalar('train/success_ma200', float(np.mean(self.recent[i])), episodes)
            w.add_scalar('speed/updates_per_s', ups, episodes)
            for key, tag in (('critic_loss', 'loss/critic'), ('actor_loss', 'loss/actor'),
                             ('q', 'q/q1_mean')):
                if key in means:
                    w.add_scalar(tag, means[key][i], episodes)
            w.flush()

    def _warm_start_actions(self, raw: Sequence[np.ndarray]) -> torch.Tensor:
        """(K, n, 2) normalised actions of the warm-start controller on every agent's raw
        observations."""
        u = np.stack([self.warm_start.act(o) for o in raw]) / U_MAX
        return torch.from_numpy(u.astype(np.float32)).clamp(-1.0, 1.0).to(self.device)

    def _clone_warm_start(self) -> None:
        """The end of a warm start's warm-up: warm_start_updates updates in which the actor
        fits the controller's actions in the replay (squared error) and the critics learn
        their values by TD, then the targets are set to the networks."""
        cfg = self.cfg
        self.td3.cloning = True
        losses = None
        try:
            left = cfg.warm_start_updates
            while left:
                chunk = min(left, 1024)
                idx = self.buffer.sample_indices(self.td3.generators, cfg.batch_size, chunk)
                noise = self.td3.smoothing_noise(cfg.batch_size, chunk)
                for u in range(chunk):
                    out = self.td3.update(self.buffer.gather(idx[u]), noise[u])
                    losses = out.get('actor_loss', losses)
                left -= chunk
        finally:
            self.td3.cloning = False
        self.td3.sync_targets()
        mse = ', '.join(f'{x:.4f}' for x in losses.tolist()) if losses is not None else '-'
        print(f'# warm start: the actors cloned from {cfg.warm_start} on '
              f'{self.buffer.size:,} transitions each, {cfg.warm_start_updates:,} updates; '
              f'squared error to its actions (normalised) {mse}', file=sys.stderr, flush=True)

    def _learn(self, n: int) -> None:
        if self.buffer.size < self.refill_to:
            return
        self.update_credit += self.cfg.updates_per_step * n
        updates = int(self.update_credit)
        if updates == 0 or self.buffer.size < self.cfg.batch_size:
            return
        self.update_credit -= updates
        idx = self.buffer.sample_indices(self.td3.generators, self.cfg.batch_size, updates)
        noise = self.td3.smoothing_noise(self.cfg.batch_size, updates)
        for u in range(updates):
            out = self.update(idx[u], noise[u])
            for key, values in out.items():
                self._scalars(key, values)

    def _log_round(self, logs, ret, dist, ctrl, hits) -> None:
        n = self.cfg.envs_per_agent
        base = self.round * n
        for i in range(self.k):
            lines = []
            for j in range(n):
                success = bool(is_success(hits[i, j]))
                self.recent[i].append(success)
                lines.append(json.dumps({
                    'episode': base + j, 'return': round(float(ret[i, j]), 6),
                    'distance_cost': round(float(dist[i, j]), 6),
                    'control_cost': round(float(ctrl[i, j]), 6), 'hits': int(hits[i, j]),
                    'success': success,
                    'success_ma200': round(float(np.mean(self.recent[i])), 6),
                    'env_steps': (base + j + 1) * HORIZON, 'updates': self.td3.updates,
                    'warmup': self.round < self.warmup_rounds}))
            logs[i].write('\n'.join(lines) + '\n')

    def _evaluate(self) -> None:
        episodes = self.round * self.cfg.envs_per_agent
        for i in range(self.k):
            policy = self.policy_of(i)
            s = evaluate(policy, self.preset, pinned=self.validation,
                         name=self.agents[i].label, flow=self.flow, fleet=self.run.fleet,
                         separation=self.separation).summary()
            s['train_episodes'] = episodes
            s['set'] = 'validation'
            if self.writers:
                self.writers[i].add_scalar('validation/success', s['success_rate'], episodes)
                self.writers[i].add_scalar('validation/return', s['mean_return'], episodes)
            with open(self._agent_dir(i) / 'evals.jsonl', 'a') as f:
                f.write(json.dumps(s) + '\n')
            if s['success_rate'] > self.best[i]:
                self.best[i] = s['success_rate']
                policy.metadata['validation'] = s
                policy.save(self._agent_dir(i) / 'best.pt')
