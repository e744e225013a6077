"""scripts/velocity_study_table.py on committed results: the figures its README quotes come out
of the committed logs and evaluations, and bad input is named."""
from __future__ import annotations

import json
import pathlib
import re
import shutil

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def table(script):
    return script('velocity_study_table.py')


def test_the_warm_start_table_is_the_one_its_readme_quotes(table):
    r = table(REPO / 'results' / 'velocity-study' / 'warm-start')
    out = r.stdout
    assert r.returncode == 0
    # validation at 200..1,200, the warm start and the blind grid's agent of the same seed
    assert '| velocity_s1 warm-start | 0.600 | 0.145 | 0.210 | 0.340 | 0.300 | 0.270 |' in out
    assert '| velocity_s10 paper-blind | 0.000 | 0.030 | 0.065 | 0.090 | 0.120 | 0.110 |' in out
    # held-out, paired with the blind grid's actor on the same 5,000 test episodes
    assert '| velocity_s1_final | 5000 | 0.315 | 0.387 | -0.072 | 8.26e-24 |' in out
    readme = (REPO / 'results' / 'velocity-study' / 'README.md').read_text()
    assert '| seed 1, warm start | 0.600 | 0.145 | 0.210 | 0.340 | 0.300 | 0.270 |' in readme


def test_also_lists_another_folder_s_agent_of_the_same_label(table, tmp_path):
    control = REPO / 'results' / 'paper-params' / 'control'
    r = table(REPO / 'results' / 'velocity-study' / 'warm-start', '--also', control)
    assert r.returncode == 0, r.stderr
    # the control has velocity_s1 (its curve quoted in paper-params' README), not velocity_s10
    assert '| velocity_s1 control | 0.000 | 0.045 | 0.060 | 0.115 | 0.165 | 0.225 |' in r.stdout
    assert 'velocity_s10 control' not in r.stdout
    r = table(REPO / 'results' / 'velocity-study' / 'warm-start', '--also', tmp_path / 'no')
    assert r.returncode == 2 and f'--also {tmp_path / "no"}: not a folder' in r.stderr


def test_the_utd1_table_is_the_one_its_readme_quotes(table):
    counts = [str(n) for n in range(200, 1601, 200)]
    r = table(REPO / 'results' / 'velocity-study' / 'utd1', '--at', *counts,
              '--also', REPO / 'results' / 'paper-params' / 'control')
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert ('| velocity_s1 utd1 | 0.000 | 0.050 | 0.035 | 0.135 | 0.155 | 0.235 | 0.250 | 0.240 |'
            in out)
    assert ('| velocity_s1 control | 0.000 | 0.045 | 0.060 | 0.115 | 0.165 | 0.225 | 0.215 '
            '| 0.185 |' in out)
    assert '| velocity_s1_best | 5000 | 0.264 | 0.387 | -0.123 | 2.27e-65 |' in out
    assert '| velocity_s1_final | 5000 | 0.290 | 0.387 | -0.097 | 8.14e-40 |' in out
    assert ('| velocity_s5 utd1 | 0.000 | 0.030 | 0.075 | 0.180 | 0.190 | 0.205 | 0.175 | 0.135 |'
            in out)
    assert '| velocity_s5_best | 5000 | 0.270 | 0.314 | -0.044 | 7.38e-09 |' in out
    assert '| velocity_s10_best | 5000 | 0.362 | 0.301 | +0.060 | 5.54e-16 |' in out
    # three seed pairs: UTD 1 ahead at 1,200 in every seed, not resolved at 1,600
    assert ('| validation | 1200 | s1 +0.145, s5 +0.110, s10 +0.150 | 0.135 [0.081, 0.189] '
            '| confirmed | contradicted |') in out
    assert ('| validation | 1600 | s1 -0.105, s5 -0.105, s10 +0.250 | 0.013 [-0.496, 0.522] '
            '| not resolved | not resolved |') in out
    readme = (REPO / 'results' / 'velocity-study' / 'README.md').read_text()
    assert ('| seed 1, UTD 1 | 0.000 | 0.050 | 0.035 | 0.135 | 0.155 | 0.235 | 0.250 | 0.240 |'
            in readme)
    assert ('| seed 5, UTD 1 | 0.000 | 0.030 | 0.075 | 0.180 | 0.190 | 0.205 | 0.175 | 0.135 |'
            in readme)
    assert ('| seed 10, UTD 1 | 0.000 | 0.010 | 0.075 | 0.085 | 0.120 | 0.260 | 0.350 | 0.320 |'
            in readme)
    assert '| 1,200 | +0.145 / +0.110 / +0.150 | **+0.135 [0.081, 0.189]** |' in readme
    # each run trained what it says: 1,600 episodes, one update per environment step
    for agent in ('velocity_s1', 'velocity_s5', 'velocity_s10'):
        metrics = REPO / 'results' / 'velocity-study' / 'utd1' / agent / 'metrics.jsonl'
        last = json.loads(metrics.read_text().splitlines()[-1])
        assert last['episode'] == 1599 and last['updates'] == 1_120_000


def test_from_three_seeds_the_differences_are_judged(table, tmp_path):
    # a part whose agents are the blind grid's of seeds 1, 5, 10 with validation success raised
    # by 0.10, 0.12, 0.14 and the training log unchanged
    blind = REPO / 'results' / 'paper-blind' / 'train'
    for seed, lift in ((1, 0.10), (5, 0.12), (10, 0.14)):
        agent = tmp_path / f'velocity_s{seed}'
        agent.mkdir()
        shutil.copy(blind / agent.name / 'metrics.jsonl', agent)
        rows = [json.loads(line) for line in
                (blind / agent.name / 'evals.jsonl').read_text().splitlines()]
        (agent / 'evals.jsonl').write_text(''.join(
            json.dumps({**r, 'success_rate': r['success_rate'] + lift}) + '\n' for r in rows))
    r = table(tmp_path, '--at', 1000)
    assert r.returncode == 0, r.stderr
    assert ('| validation | 1000 | s1 +0.100, s5 +0.120, s10 +0.140 | 0.120 [0.070, 0.170] '
            '| confirmed | contradicted |') in r.stdout
    assert ('| training moving average | 1000 | s1 +0.000, s5 +0.000, s10 +0.000 '
            '| 0.000 [0.000, 0.000] | not resolved | confirmed |') in r.stdout
    # two seeds: differences shown, not judged
    shutil.rmtree(tmp_path / 'velocity_s10')
    r = table(tmp_path, '--at', 1000)
    assert '| validation | 1000 | s1 +0.100, s5 +0.120 | 0.110 [' in r.stdout
    assert '2 seed pairs, judged from 3 | |' in r.stdout


def test_a_folder_without_agents_is_refused_by_name(table, tmp_path):
    r = table(tmp_path)
    assert r.returncode == 2 and f'{tmp_path}: no agent folder with an evals.jsonl' in r.stderr


def test_study_verdicts_pair_each_seed_with_the_blind_agent_at_the_same_count(script, tmp_path):
    r = script('study_verdicts.py')(REPO / 'results' / 'paper-params', '--at', '2000',
                                    '--json', tmp_path / 'v.json')
    assert r.returncode == 0, r.stderr
    # velocity with parameters seed 1 at 2,000: validation 0.070 against the blind 0.340
    assert '| velocity_params vs velocity | validation | s1 -0.270' in r.stdout
    v = json.loads((tmp_path / 'v.json').read_text())
    claims = {c['claim']: c for c in v['claims']['validation']}
    unaffected = claims['Global parameters leave the naive agent unaffected (0.49 both)']
    assert unaffected['tests'][0]['metric'] == 'validation@2000'
    assert 'validation success at 2,000 training episodes' in unaffected['tests'][0]['evidence']
    assert any(c['claim'].startswith('Agents with memory are less sensitive')
               for c in v['claims']['training_ma200'])


# the seeds each group's held-out line lists: every group has seeds 1, 5 and 10
@pytest.mark.parametrize('study, seeds', [('paper-params', {'1 5 10'}),
                                          ('paper-memory', {'1 5 10'})])
def test_a_study_s_committed_verdicts_are_what_its_logs_give(script, study, seeds):
    r = script('study_verdicts.py')(REPO / 'results' / study)
    assert r.returncode == 0, r.stderr
    committed = (REPO / 'results' / study / 'verdicts.md').read_text()
    assert r.stdout.strip() in committed, 'regenerate verdicts.md (its first lines say how)'
    heldout = [line for line in r.stdout.splitlines() if line.startswith('- ') and ' (s1 ' in line]
    listed = [' '.join(re.findall(r's(\d+) [\d.]+', line.rsplit('(', 1)[1])) for line in heldout]
    assert listed and set(listed) == seeds, listed  # the committed seeds, in numeric order


def test_a_claim_with_an_untrained_group_is_named_as_waiting(script, tmp_path):
    shutil.copytree(REPO / 'results' / 'paper-memory' / 'velocity_history_m5_s1',
                    tmp_path / 'velocity_history_m5_s1')
    r = script('study_verdicts.py')(tmp_path)
    assert r.returncode == 0, r.stderr
    assert ('"M = 10 is the best memory of velocity history (against M = 5 and 15)": not '
            'judged, no agent of velocity_history_m15 at 2,000') in r.stdout, r.stdout
    assert 'memory of vorticity history' not in r.stdout  # no vorticity agent here


def test_study_verdicts_judge_a_test_only_on_three_seed_pairs(script, tmp_path):
    # seed 1's logs of velocity with parameters, standing for seeds 1, 5 and 10 in turn
    source = REPO / 'results' / 'paper-params' / 'velocity_params_s1'
    run = script('study_verdicts.py')
    for seeds in ((1, 5), (1, 5, 10)):
        for s in seeds:
            shutil.copytree(source, tmp_path / f'{seeds}' / f'velocity_params_s{s}')
        r = run(tmp_path / f'{seeds}', '--json', tmp_path / 'v.json')
        assert r.returncode == 0, r.stderr
        claim = next(c for c in json.loads((tmp_path / 'v.json').read_text())[
            'claims']['validation'] if c['claim'].startswith('Global parameters decrease '
                                                              "the velocity agent's"))
        evidence = claim['tests'][0]['evidence']
        if len(seeds) == 2:
            assert claim['verdict'] == 'not judged' and '2 seed pairs, judged from 3' in evidence
        else:  # 0.070 with parameters against the blind 0.340, 0.240 and 0.130 at 2,000
            assert claim['verdict'] == 'not resolved', evidence
            assert '0.167 [-0.094, 0.428] (paired t over 3 seed pairs)' in evidence, evidence


def test_study_verdicts_name_a_count_no_agent_reached(script):
    r = script('study_verdicts.py')(REPO / 'results' / 'paper-params', '--at', '9000')
    assert r.returncode != 0
    assert 'no agent folder trained to 9000 episodes' in r.stderr
