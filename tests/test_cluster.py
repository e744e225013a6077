"""`gyre experiment --ray local`: the blind grid (smoke budget) as Ray tasks on a local
instance bound to 127.0.0.1 (dashboard and usage statistics off); its results have the form of
a one-process run, and a group trained as a Ray task equals the same group trained alone."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest
import torch

pytestmark = pytest.mark.slow

ENV = {**os.environ, 'RAY_USAGE_STATS_ENABLED': '0', 'RAY_DEDUP_LOGS': '0'}
RESULT_KEYS = {'grid', 'budget', 'preset', 'test_set', 'validation', 'actor', 'agents',
               'per_agent', 'comparisons', 'baselines', 'other_preset', 'robustness',
               'claims', 'ray_groups'}


def gyre(*args, timeout=900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=ENV)


@pytest.fixture(scope='module')
def ray_run(tmp_path_factory) -> pathlib.Path:
    # A Ray instance starts a worker process per task (torch imported in each): about 4
    # minutes on an idle 2-core machine, more beside other work
    out = tmp_path_factory.mktemp('ray') / 'smoke'
    r = gyre('experiment', 'blind', '--budget', 'smoke', '--ray', 'local', '--ray-cpus', 2,
             '--out', out)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'train: 5 Ray tasks (groups by kind' in r.stdout
    return out


@pytest.mark.timeout(1500)
def test_the_grid_runs_as_ray_tasks(ray_run):
    results = json.loads((ray_run / 'results.json').read_text())
    assert RESULT_KEYS <= set(results)
    assert len(results['per_agent']) == 5 and all(results['per_agent'].values())
    assert len(results['ray_groups']) == 5
    assert all((ray_run / 'train' / g / 'train_state.pt').exists()
               for g in results['ray_groups'])
    assert len(list((ray_run / 'robustness').glob('*.json'))) == 7  # 5 agents + 2 baselines
    assert (ray_run / 'report.md').exists() and (ray_run / 'figures' / 'costs.png').exists()


def test_a_ray_group_equals_the_group_trained_alone(ray_run, tmp_path):
    alone = tmp_path / 'alone'
    r = gyre('train', '--observation', 'velocity_history', '--memory', '10', '--seeds', '1',
             '--episodes', 16, '--warmup-episodes', 8, '--hidden', 32, '--batch-size', 64,
             '--buffer-size', 20000, '--utd', 0.25, '--eval-every', 8, '--eval-episodes', 6,
             '--threads', 1, '--device', 'cpu', '--no-progress', '--out', alone)
    assert r.returncode == 0, r.stderr[-2000:]
    label = 'velocity_history_m10_s1'
    task = ray_run / 'train' / 'velocity_history_m10' / label

    def episodes(path):
        return [{k: v for k, v in json.loads(line).items()}
                for line in (path / 'metrics.jsonl').read_text().splitlines()]
    assert episodes(task) == episodes(alone / label)
    a = torch.load(task / 'policy.pt', weights_only=True)['actor_state_dict']
    b = torch.load(alone / label / 'policy.pt', weights_only=True)['actor_state_dict']
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_rerun_resumes_and_the_layout_is_kept(ray_run):
    (ray_run / 'eval' / 'naive_s1.json').unlink()
    r = gyre('experiment', 'blind', '--budget', 'smoke', '--ray', 'local', '--ray-cpus', 2,
             '--out', ray_run)
    assert r.returncode == 0, r.stderr[-3000:]
    assert 'train naive: done before, skipped' in r.stdout + r.stderr
    assert '(1 evaluated now)' in r.stdout
    one = gyre('experiment', 'blind', '--budget', 'smoke', '--out', ray_run)
    assert one.returncode == 2 and 'was trained as Ray groups by kind' in one.stderr
