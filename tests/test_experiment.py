"""The experiment grid at the smoke budget (every stage, every output, resume) and the oracle."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from gyre_agent.controllers import ReadingsController, make_controller
from gyre_trainer.closed_loop import ros_env
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments import stats
from gyre_trainer.experiments.budgets import BUDGETS, grid_agents
from gyre_trainer.experiments.claims import judge_claims
from gyre_trainer.experiments.report import comparisons_table

pytestmark = pytest.mark.slow

FIGURES = ['training_blind.png', 'training_params.png', 'heldout_success.png', 'costs.png',
           'memory_sweep.png', 'robustness_velocity_noise.png', 'robustness_vorticity_noise.png',
           'robustness_A.png', 'robustness_omega.png', 'trajectory_velhist_vs_naive.png']


def gyre(*args):
    return subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                          capture_output=True, text=True, env=ros_env(), timeout=900)


@pytest.fixture(scope='module')
def smoke_grid(tmp_path_factory):
    out = tmp_path_factory.mktemp('grid') / 'smoke'
    r = gyre('experiment', 'paper', '--budget', 'smoke', '--out', out)
    assert r.returncode == 0, r.stderr
    return out


def test_smoke_grid_runs_every_stage_and_resumes(smoke_grid):
    out = smoke_grid
    agents = grid_agents(BUDGETS['smoke'], 'paper')
    assert len(agents) == 12  # 5 kinds x {blind, params} + the M=5 sweep of both histories
    for a in agents:
        assert (out / 'train' / a.label / 'best.pt').exists()  # the smoke budget validates
        ev = json.loads((out / 'eval' / f'{a.label}.json').read_text())
        assert ev['actor'] == 'best.pt' and ev['set'] == {'name': 'test', 'episodes': 12}
        assert len(ev['success_bits']) == 12 and ev['trained_episodes'] == 16
        assert (out / 'policies' / f'{a.label}.pt').exists()
        rob = json.loads((out / 'robustness' / f'{a.label}.json').read_text())
        assert {'velocity_noise=0.05', 'A=0.7', 'action_delay=1'} <= set(rob)
    for name in ('straight', 'flow_compensating', 'oracle'):
        assert (out / 'baselines' / f'{name}.json').exists()
        other = json.loads((out / 'baselines' / f'{name}@paper-literal.json').read_text())
        assert other['preset'] == 'paper-literal'
    oracle = json.loads((out / 'baselines' / 'oracle.json').read_text())
    assert oracle['config']['substeps'] == 5
    walls = json.loads((out / 'stage_wall_s.json').read_text())
    assert set(walls) == {'train', 'evaluate_agents', 'baselines', 'other_preset', 'robustness',
                          'trajectory'}
    for f in FIGURES:
        assert (out / 'figures' / f).stat().st_size > 10_000, f
    results = json.loads((out / 'results.json').read_text())
    assert {r['kind'] for r in results['agents']} == {'naive', 'velocity', 'vorticity',
                                                      'velocity_history', 'vorticity_history'}
    row = next(r for r in results['agents'] if r['group'] == 'velocity_history_m10')
    assert row['heldout']['per_seed'][0]['seed'] == 1 and 'pooled_wilson95' in row['heldout']
    assert row['training_ma200']['end']['episode'] == 16
    assert 'velocity_history_m10 vs velocity_history_m5' in results['comparisons']
    assert {c['verdict'] for c in results['claims']} <= {'confirmed', 'contradicted',
                                                         'not resolved', 'not judged'}
    report = (out / 'report.md').read_text()
    assert 'Velocity history beats every other blind agent' in report
    assert 'test set `test`, 12 episodes' in report and 'paper (8,000 episodes)' in report
    assert 'lower bound on what full knowledge allows' in report
    assert 'Preset `paper-literal`: the oracle reaches' in report
    assert '| policy | velocity_noise=0.05 |' in report  # the robustness table
    assert 'oracle' in (out / 'results.md').read_text()
    # resume: a lost output is redone, finished stages are skipped
    (out / 'eval' / f'{agents[0].label}.json').unlink()
    (out / 'policies' / f'{agents[1].label}.pt').unlink()
    (out / 'robustness' / 'straight.json').unlink()
    again = gyre('experiment', 'paper', '--budget', 'smoke', '--out', out)
    assert again.returncode == 0, again.stderr
    assert 'train: done before, skipped' in again.stdout
    assert '(2 evaluated now)' in again.stdout
    again_walls = json.loads((out / 'stage_wall_s.json').read_text())
    assert again_walls['train'] >= walls['train']  # summed over invocations, never reset
    assert (out / 'eval' / f'{agents[0].label}.json').exists()
    assert (out / 'policies' / f'{agents[1].label}.pt').exists()
    assert (out / 'robustness' / 'straight.json').exists()
    other = gyre('experiment', 'paper', '--budget', 'smoke', '--preset', 'paper-literal',
                 '--out', out)
    assert other.returncode == 2 and 'another grid, budget' in other.stderr


def test_report_only_renders_a_committed_folder_the_same_without_evaluating(smoke_grid,
                                                                           tmp_path):
    out = tmp_path / 'committed'
    shutil.copytree(smoke_grid, out)
    for f in [*(out / 'train').glob('*/*.pt'), *(out / 'train').glob('*.pt')]:
        f.unlink()  # as results/ keeps it: the evaluated actors in policies/ only
    before = (out / 'report.md').read_text()
    (out / 'report.md').unlink()
    stamps = {p: p.stat().st_mtime_ns for p in (out / 'eval').iterdir()}
    r = gyre('experiment', 'paper', '--budget', 'smoke', '--out', out, '--report-only')
    assert r.returncode == 0, r.stderr
    assert (out / 'report.md').read_text() == before
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # nothing evaluated
    assert not list((out / 'train').glob('*/*.pt'))  # nothing trained
    (out / 'eval' / 'naive_s1.json').unlink()
    missing = gyre('experiment', 'paper', '--budget', 'smoke', '--out', out, '--report-only')
    assert missing.returncode == 2 and 'naive_s1.json' in missing.stderr


def test_blind_grid_from_a_run_trained_elsewhere(smoke_grid, tmp_path):
    out = tmp_path / 'blind'
    # the stages that need no agent first, as while the grid still trains
    early = gyre('experiment', 'blind', '--budget', 'smoke', '--train-from',
                 smoke_grid / 'train', '--out', out, '--baselines-only')
    assert early.returncode == 0, early.stderr
    assert 'oracle@paper-literal: success' in early.stdout
    assert not (out / 'train').exists() and not (out / 'eval').exists()
    assert sorted(p.name for p in (out / 'robustness').iterdir()) == [
        'flow_compensating.json', 'straight.json']
    done_early = {p: p.stat().st_mtime_ns for p in [*(out / 'baselines').iterdir(),
                                                   *(out / 'robustness').iterdir()]}
    assert len(done_early) == 8
    r = gyre('experiment', 'blind', '--budget', 'smoke', '--train-from', smoke_grid / 'train',
             '--out', out)
    assert r.returncode == 0, r.stderr
    for path, written in done_early.items():
        assert path.stat().st_mtime_ns == written, f'{path.name} was written again'
    assert (out / 'robustness' / 'naive_s1.json').exists()
    walls = json.loads((out / 'stage_wall_s.json').read_text())
    assert set(walls) == {'train', 'evaluate_agents', 'baselines', 'other_preset', 'robustness',
                          'trajectory'}
    assert 'train: copied 5 agents' in r.stdout
    labels = sorted(p.name for p in (out / 'train').iterdir() if p.is_dir())
    assert labels == ['naive_s1', 'velocity_history_m10_s1', 'velocity_s1',
                      'vorticity_history_m10_s1', 'vorticity_s1']
    assert not (out / 'train' / 'train_state.pt').exists()
    results = json.loads((out / 'results.json').read_text())
    assert results['grid'] == 'blind' and len(results['agents']) == 5
    assert results['train_from'] == str(smoke_grid / 'train')
    same = json.loads((smoke_grid / 'eval' / 'naive_s1.json').read_text())
    here = json.loads((out / 'eval' / 'naive_s1.json').read_text())
    assert here['success_bits'] == same['success_bits']  # the same actor on the same set
    report = (out / 'report.md').read_text()
    assert 'Trained elsewhere' in report and 'velocity_history_m5 not in this grid' in report
    missing = gyre('experiment', 'blind', '--budget', 'smoke', '--train-from', tmp_path / 'none',
                   '--out', tmp_path / 'x')
    assert missing.returncode == 2 and 'no metrics for agents' in missing.stderr
    other = tmp_path / 'other'
    shutil.copytree(smoke_grid / 'train', other, ignore=shutil.ignore_patterns('*.pt'))
    meta = json.loads((other / 'run.json').read_text())
    meta['config']['updates_per_step'] = 0.125
    (other / 'run.json').write_text(json.dumps(meta))
    wrong = gyre('experiment', 'blind', '--budget', 'smoke', '--train-from', other,
                 '--out', tmp_path / 'y')
    assert wrong.returncode == 2
    assert 'trained with updates_per_step 0.125 (budget smoke: 0.25)' in wrong.stderr
    assert not (tmp_path / 'y' / 'train').exists()


def test_estimate_projects_the_training_time(tmp_path):
    r = gyre('experiment', 'paper', '--budget', 'smoke', '--estimate', '--out', tmp_path / 'x')
    assert r.returncode == 0, r.stderr
    assert 'budget smoke: 12 agents' in r.stdout and 'of training' in r.stdout
    assert 'cpu: Ray, 12 groups by kind' in r.stdout and 'cpu: Ray, 1 groups by seed' in r.stdout
    assert not (tmp_path / 'x').exists()  # measuring writes nothing


def test_train_estimate_projects_one_run_and_writes_nothing(tmp_path):
    r = gyre('train', '--observation', 'naive', 'velocity', '--seeds', '1', '2', '--hidden',
             '16', '--batch-size', '32', '--episodes', '64', '--warmup-episodes', '16', '--utd',
             '1', '--eval-every', '32', '--out', tmp_path / 'x', '--estimate')
    assert r.returncode == 0, r.stderr
    assert '# 4 agents x 64 episodes, UTD 1' in r.stdout
    assert 'training about' in r.stdout and 'total about' in r.stdout
    assert not (tmp_path / 'x').exists()


class Recording(ReadingsController):
    """Wraps the oracle and keeps every command it decides."""

    def __init__(self, actor) -> None:
        self.actor, self.spec = actor, actor.spec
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


def _results(diffs: dict[tuple[str, str], tuple[float, float, float]]) -> dict:
    """A results dict with the groups and success differences (mean, lo, hi) given."""
    groups = {g for pair in diffs for g in pair}
    rows = []
    for g in groups:
        params = g.endswith('_params')
        base = g[:-len('_params')] if params else g
        kind, memory = (base[:-4], int(base[-2:])) if '_m' in base else (base, 1)
        rows.append({'group': g, 'kind': kind, 'memory': memory, 'with_params': params})
    comparisons = {f'{a} vs {b}': {'a': a, 'b': b, 'success': {'difference': {
        'mean': m, 'lo': lo, 'hi': hi, 'n': 3, 'method': 'paired t over 3 seed pairs'}}}
        for (a, b), (m, lo, hi) in diffs.items()}
    return {'agents': rows, 'comparisons': comparisons, 'equivalence_margin': 0.05}


def test_claims_follow_from_the_intervals_and_ignorance_never_confirms():
    vh, n = 'velocity_history_m10', 'naive'
    others = {(vh, o): (0.2, 0.1, 0.3) for o in ('velocity', 'vorticity',
                                                  'vorticity_history_m10', n)}
    # naive with parameters falls from 0.28 to 0.07, seeds disagreeing: never "unaffected"
    res = _results({**others, ('naive_params', n): (-0.21, -0.43, 0.01)})
    claims = {c['claim']: c for c in judge_claims(res)}
    assert claims['Velocity history beats every other blind agent (paper: 0.71 against '
                  '0.49-0.60)']['verdict'] == 'confirmed'
    unaffected = claims['Global parameters leave the naive agent unaffected (0.49 both)']
    assert unaffected['verdict'] == 'not resolved'
    res = _results({**others, ('naive_params', n): (-0.21, -0.25, -0.17)})
    unaffected = {c['claim']: c for c in judge_claims(res)}[
        'Global parameters leave the naive agent unaffected (0.49 both)']
    assert unaffected['verdict'] == 'contradicted'
    # one part not separated: the claim "beats every other" is not resolved
    res = _results({**others, (vh, 'vorticity_history_m10'): (0.02, -0.03, 0.07)})
    assert judge_claims(res)[0]['verdict'] == 'not resolved'
    res = _results({**others, (vh, 'vorticity_history_m10'): (-0.05, -0.08, -0.02)})
    assert judge_claims(res)[0]['verdict'] == 'contradicted'
    # the reverse orientation of a stored comparison is read with the sign flipped
    res = _results({**others, ('vorticity', 'velocity'): (0.01, -0.02, 0.04)})
    comparable = {c['claim']: c for c in judge_claims(res)}[
        'Vorticity and velocity agents succeed comparably (0.58 vs 0.60)']
    assert comparable['verdict'] == 'confirmed'
    # a memory sweep that was not run is not judged, not "not resolved"
    best_m = {c['claim']: c for c in judge_claims(res)}[
        'M = 10 is the best memory of velocity history (against M = 5 and 15)']
    assert best_m['verdict'] == 'not judged'


def test_a_learning_speed_claim_with_a_seed_that_never_reached_the_level_is_not_resolved():
    res = _results({('velocity', 'vorticity'): (-0.1, -0.2, 0.0)})
    seeds, budget = [1, 5, 10], [8000] * 3
    # stored as velocity vs vorticity; the claim reads vorticity - velocity
    res['comparisons']['velocity vs vorticity']['episodes_to_0.5'] = stats.episodes_difference(
        seeds, [None, 3000, None], budget, seeds, [600, 800, 1000], budget)
    claim = {c['claim']: c for c in judge_claims(res)}[
        'Vorticity learns faster than velocity (fewer episodes to 0.5 validation success)']
    assert claim['verdict'] == 'not resolved'
    evidence = claim['tests'][0]['evidence']
    assert 'at most -5,533' in evidence, evidence
    assert 'velocity seeds 1, 10 never reached 0.5 in 8,000 episodes' in evidence, evidence


def test_the_comparisons_table_gives_a_p_below_the_smallest_float_as_a_bound():
    # 5,000 paired episodes of agents far apart: the exact McNemar p underflows to 0.0
    res = _results({('naive', 'velocity'): (0.3, 0.2, 0.4)})
    a, b = np.zeros(5000, bool), np.zeros(5000, bool)
    a[:3300], b[:600] = True, True
    pair = {'seed': 1, 'a': float(a.mean()), 'b': float(b.mean()), **stats.mcnemar(a, b)}
    assert pair['p'] == 0.0
    res['comparisons']['naive vs velocity']['success']['pairs'] = [
        pair, {**pair, 'seed': 5, 'p': 0.031}]
    table = comparisons_table(res)
    assert 's1: +0.540 (p < 1e-300)' in table and 's5: +0.540 (p 0.031)' in table, table


def test_a_claim_read_on_a_training_curve_judges_that_curve_with_higher_better():
    from gyre_trainer.experiments.claims import CLAIMS, at_episodes
    claim = next(c for c in CLAIMS if c.text.startswith("Global parameters decrease the "
                                                         "velocity agent's"))
    curve = at_episodes(claim, 'validation', 2000)
    assert [t.metric for t in curve.tests] == ['validation@2000']
    res = _results({})
    res['agents'] = [{'group': g, 'kind': 'velocity', 'memory': 1, 'with_params': p}
                     for g, p in (('velocity', False), ('velocity_params', True))]
    # stored as with - without parameters: -0.2 [-0.3, -0.1]; the claim reads without - with
    res['comparisons'] = {'velocity_params vs velocity': {'validation@2000': {
        'mean': -0.2, 'lo': -0.3, 'hi': -0.1, 'n': 3, 'method': 'paired t over 3 seed pairs'}}}
    judged = judge_claims(res, (curve,))[0]
    assert judged['verdict'] == 'confirmed', judged
    assert 'validation success at 2,000 training episodes 0.200 [0.100, 0.300]' in \
        judged['tests'][0]['evidence']
    with pytest.raises(ValueError, match='validation or training_ma200'):
        at_episodes(claim, 'control_cost', 2000)
