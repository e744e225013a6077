"""The experiment grid at the smoke budget (every stage, every output, resume) and the oracle."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from gyre_agent.controllers import make_controller
from gyre_trainer.closed_loop import ros_env
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiment import BUDGETS, grid_agents
from gyre_trainer.report import judge_claim

FIGURES = ['training_blind.png', 'training_params.png', 'blind_vs_params.png',
           'memory_sweep.png', 'robustness_velocity_noise.png', 'robustness_vorticity_noise.png',
           'robustness_A.png', 'robustness_omega.png', 'trajectory_velhist_vs_naive.png']


def gyre(*args):
    return subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                          capture_output=True, text=True, env=ros_env(), timeout=900)


def test_smoke_grid_runs_every_stage_and_resumes(tmp_path):
    out = tmp_path / 'smoke'
    r = gyre('experiment', 'paper', '--budget', 'smoke', '--out', out)
    assert r.returncode == 0, r.stderr
    agents = grid_agents(BUDGETS['smoke'], 'paper')
    assert len(agents) == 12  # 5 kinds x {blind, params} + the M=5 sweep of both histories
    for a in agents:
        assert (out / 'train' / a.label / 'policy.pt').exists()
        assert (out / 'eval' / f'{a.label}.json').exists()
        rob = json.loads((out / 'robustness' / f'{a.label}.json').read_text())
        assert {'velocity_noise=0.05', 'A=0.7', 'action_delay=1'} <= set(rob)
    for name in ('straight', 'flow_compensating', 'oracle'):
        assert (out / 'baselines' / f'{name}.json').exists()
        other = json.loads((out / 'baselines' / f'{name}@paper-literal.json').read_text())
        assert other['preset'] == 'paper-literal'
    walls = json.loads((out / 'stage_wall_s.json').read_text())
    assert set(walls) == {'train', 'evaluate_agents', 'baselines', 'other_preset', 'robustness'}
    for f in FIGURES:
        assert (out / 'figures' / f).stat().st_size > 10_000, f
    results = json.loads((out / 'results.json').read_text())
    assert {r['kind'] for r in results['agents']} == {'naive', 'velocity', 'vorticity',
                                                      'velocity_history', 'vorticity_history'}
    report = (out / 'report.md').read_text()
    assert 'Velocity history beats every other blind agent' in report and '| paper |' in report
    assert 'Preset `paper-literal`: the oracle reaches' in report
    assert '| policy | velocity_noise=0.0 |' in report  # the robustness table
    assert 'oracle' in (out / 'results.md').read_text()
    # resume: a lost output is redone, finished stages are skipped
    (out / 'eval' / f'{agents[0].label}.json').unlink()
    (out / 'robustness' / 'straight.json').unlink()
    again = gyre('experiment', 'paper', '--budget', 'smoke', '--out', out)
    assert again.returncode == 0, again.stderr
    assert 'train: done before, skipped' in again.stdout
    again_walls = json.loads((out / 'stage_wall_s.json').read_text())
    assert again_walls['train'] >= walls['train']  # summed over invocations, never reset
    assert (out / 'eval' / f'{agents[0].label}.json').exists()
    assert (out / 'robustness' / 'straight.json').exists()
    other = gyre('experiment', 'paper', '--budget', 'smoke', '--preset', 'paper-literal',
                 '--out', out)
    assert other.returncode == 2 and 'another budget, preset' in other.stderr


def test_estimate_projects_the_training_time(tmp_path):
    r = gyre('experiment', 'paper', '--budget', 'smoke', '--estimate', '--out', tmp_path / 'x')
    assert r.returncode == 0, r.stderr
    assert 'budget smoke: 12 agents' in r.stdout and 'h of training' in r.stdout
    assert not (tmp_path / 'x').exists()  # measuring writes nothing


class Recording:
    """Wraps the oracle and keeps every command it decides."""

    def __init__(self, actor) -> None:
        self.actor, self.spec, self.uses_readings = actor, actor.spec, True
        self.commands: list[np.ndarray] = []

    def reset(self) -> None:
        self.actor.reset()

    def act_readings(self, r):
        u = self.actor.act_readings(r)
        self.commands.append(u)
        return u


def test_oracle_beats_flow_compensation_within_the_saturation():
    oracle = Recording(make_controller('oracle'))
    o = evaluate(oracle, episodes=40, name='oracle').summary()
    f = evaluate(make_controller('flow_compensating'), episodes=40).summary()
    assert o['success_rate'] > f['success_rate'] + 0.05, (o, f)
    assert o['mean_return'] > f['mean_return']
    u = np.stack(oracle.commands)
    assert u.shape == (800, 40, 2) and np.abs(u).max() <= 0.2 + 1e-12


def test_oracle_rejects_observation_input():
    with pytest.raises(TypeError, match='readings'):
        make_controller('oracle').act(np.zeros((1, 3)))


def test_claims_are_judged_on_the_intervals():
    def row(kind, rate, lo, hi, params=False):
        return {'kind': kind, 'memory': 10, 'with_params': params, 'success_rate': rate,
                'success_ci95': [lo, hi], 'per_seed_success': [rate]}
    vh, v = row('velocity_history', 0.7, 0.65, 0.75), row('velocity', 0.5, 0.45, 0.55)
    assert '**confirmed**' in judge_claim('x', vh, v, 'higher')
    assert '**contradicted**' in judge_claim('x', v, vh, 'higher')
    close = row('velocity', 0.68, 0.63, 0.73)
    assert '**not resolved**' in judge_claim('x', vh, close, 'higher')
    assert '**confirmed**' in judge_claim('x', close, vh, 'not higher')
    assert '**contradicted**' in judge_claim('x', vh, v, 'not higher')
