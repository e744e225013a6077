import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import CheckpointError, Policy
from gyre_trainer.cli import distinct_labels
from gyre_trainer.evaluation import evaluate, format_table
from gyre_trainer.experiments.rerun_export import entity_name
from gyre_trainer.algo.td3 import TD3Config
from gyre_trainer.labels import AgentSpec
from gyre_trainer.training.online import REFILL_ROUNDS, RunConfig, Trainer, changed_settings


class RandomActor:
    def __init__(self, spec, seed=0):
        self.spec = spec
        self.rng = np.random.default_rng(seed)

    def act(self, obs):
        return self.rng.uniform(-0.2, 0.2, (obs.shape[0], 2))


def tiny_cfg(**kw):
    base = dict(hidden=64, batch_size=64, episodes=40, warmup_episodes=8, envs_per_agent=8,
                updates_per_step=0.25)
    base.update(kw)
    return TD3Config(**base)


@pytest.mark.slow  # trains
def test_td3_beats_random_policy_on_heldout(tmp_path):
    spec = ObservationSpec('velocity')
    trainer = Trainer([AgentSpec(spec, 3)], tiny_cfg(),
                      RunConfig(str(tmp_path / 'run'), eval_every=0, progress=False))
    trainer.train()
    policy = Policy.load(tmp_path / 'run' / 'velocity_s3' / 'policy.pt')
    trained = evaluate(policy, episodes=200).summary()
    random = evaluate(RandomActor(spec), episodes=200).summary()
    assert trained['mean_return'] > random['mean_return'] + 100, (trained, random)
    lines = (tmp_path / 'run' / 'velocity_s3' / 'metrics.jsonl').read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    assert [r['episode'] for r in recs] == list(range(40))
    assert set(recs[0]) >= {'return', 'distance_cost', 'control_cost', 'hits', 'success',
                            'success_ma200'}
    assert policy.metadata['episodes'] == 40 and policy.spec == spec


@pytest.mark.slow  # trains
def test_agent_trained_in_batch_equals_agent_trained_alone(tmp_path):
    cfg = tiny_cfg(episodes=16, updates_per_step=0.125, envs_per_agent=4, warmup_episodes=4,
                   hidden=32, batch_size=32)
    target = AgentSpec(ObservationSpec('velocity_history', 3), 5)
    others = [AgentSpec(ObservationSpec('naive'), 1), AgentSpec(ObservationSpec('vorticity'), 10)]
    alone = Trainer([target], cfg, RunConfig(str(tmp_path / 'a'), eval_every=0, progress=False))
    alone.train()
    batch = Trainer([others[0], target, others[1]], cfg,
                    RunConfig(str(tmp_path / 'b'), eval_every=0, progress=False))
    batch.train()
    ra = [json.loads(x) for x in (tmp_path / 'a' / target.label / 'metrics.jsonl').open()]
    rb = [json.loads(x) for x in (tmp_path / 'b' / target.label / 'metrics.jsonl').open()]
    np.testing.assert_allclose([r['return'] for r in ra], [r['return'] for r in rb], rtol=1e-4)
    sa = alone.td3.actor_member(0)
    sb = batch.td3.actor_member(1)
    for key in sa:
        torch.testing.assert_close(sa[key], sb[key], rtol=1e-3, atol=1e-5)


def run_cli(*args, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen([sys.executable, '-m', 'gyre_trainer.cli', *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


TRAIN_ARGS = ['train', '--observation', 'naive', '--seeds', '4', '--episodes', '12',
              '--warmup-episodes', '2', '--envs-per-agent', '2', '--utd', '0.25',
              '--hidden', '64', '--batch-size', '64', '--eval-every', '4',
              '--eval-episodes', '20', '--checkpoint-minutes', '0', '--no-progress']


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_uninterrupted_run(tmp_path):
    ref = run_cli(*TRAIN_ARGS, '--out', str(tmp_path / 'ref'))
    victim = run_cli(*TRAIN_ARGS, '--out', str(tmp_path / 'run'))
    metrics = tmp_path / 'run' / 'naive_s4' / 'metrics.jsonl'
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 6:
            break
        time.sleep(0.05)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    assert victim.returncode == -signal.SIGKILL
    resumed = run_cli(*TRAIN_ARGS, '--out', str(tmp_path / 'run'), '--resume')
    out, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, out
    ref_out, _ = ref.communicate(timeout=300)
    assert ref.returncode == 0, ref_out
    recs = [json.loads(x) for x in metrics.read_text().splitlines()]
    assert [r['episode'] for r in recs] == list(range(12))  # no gap, no duplicate
    ref_recs = [json.loads(x) for x in
                (tmp_path / 'ref' / 'naive_s4' / 'metrics.jsonl').read_text().splitlines()]
    assert [r['return'] for r in recs] == [r['return'] for r in ref_recs]
    evals = [json.loads(x)['train_episodes'] for x in
             (tmp_path / 'run' / 'naive_s4' / 'evals.jsonl').read_text().splitlines()]
    assert evals == [4, 8, 12]


@pytest.mark.slow
@pytest.mark.parametrize('signum, code, said', [
    (signal.SIGINT, 130, 'gyre train: interrupted'),
    (signal.SIGTERM, 143, 'gyre train: terminated (SIGTERM)')])
def test_a_signal_stops_training_with_a_message_not_a_traceback(tmp_path, signum, code, said):
    # SIGINT as a terminal delivers it, also where this runs with SIGINT ignored (a
    # background job), which a child would inherit; SIGTERM as kill or docker stop send it
    victim = run_cli(*TRAIN_ARGS[:6], '400', *TRAIN_ARGS[7:], '--out', str(tmp_path / 'run'),
                     preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    metrics = tmp_path / 'run' / 'naive_s4' / 'metrics.jsonl'
    deadline = time.monotonic() + 240
    while not (metrics.exists() and len(metrics.read_text().splitlines()) >= 4):
        assert time.monotonic() < deadline and victim.poll() is None
        time.sleep(0.05)
    victim.send_signal(signum)
    out, _ = victim.communicate(timeout=60)
    assert victim.returncode == code and said in out, out
    assert 'Traceback' not in out, out
    # the logs were flushed and closed: every line whole
    for line in metrics.read_text().splitlines():
        json.loads(line)


@pytest.mark.slow  # trains
def test_resume_without_buffer_refills_before_updating(tmp_path):
    """A state saved without its replay buffer resumes with a refill of REFILL_ROUNDS
    collection rounds (not the whole warm-up), not with updates on the first few
    transitions."""
    run = RunConfig(str(tmp_path / 'run'), eval_every=0, progress=False, buffer_in_state=False,
                    checkpoint_minutes=0)
    agent = AgentSpec(ObservationSpec('naive'), 3)
    sizes = {'warmup_episodes': 6, 'envs_per_agent': 2, 'hidden': 32, 'batch_size': 32}
    first = Trainer([agent], tiny_cfg(episodes=8, **sizes), run)  # 3 warm-up rounds, 1 more
    first.train()
    updates_at_cut = first.td3.updates
    assert updates_at_cut > 0
    resumed = Trainer([agent], tiny_cfg(episodes=14, **sizes), run)
    resumed.train(resume=True)
    assert REFILL_ROUNDS == 2 and resumed.refill_to == 2 * 800 * 2  # 2 rounds of 2 envs
    recs = [json.loads(x) for x in (tmp_path / 'run' / agent.label / 'metrics.jsonl').open()]
    assert [r['episode'] for r in recs] == list(range(14))
    by_episode = {r['episode']: r['updates'] for r in recs}
    assert by_episode[11] == updates_at_cut  # the 2 refill rounds made no update
    assert by_episode[13] > updates_at_cut  # then learning goes on


def test_changed_settings_names_each_difference_but_the_episode_count():
    recorded = {'config': {'hidden': 256, 'updates_per_step': 0.125, 'episodes': 400},
                'run': {'preset': 'paper', 'eval_every': 200, 'eval_episodes': 200,
                        'threads': 1}}
    wanted = {'config': {'hidden': 256, 'updates_per_step': 0.25, 'episodes': 8000,
                         'bf16': False},
              'run': {'preset': 'paper-literal', 'eval_every': 200, 'eval_episodes': 200,
                      'threads': 2}}
    # threads may change between resumes; bf16 is absent from the (older) record
    assert changed_settings(recorded, wanted) == [('updates_per_step', 0.25, 0.125),
                                                  ('preset', 'paper-literal', 'paper')]
    assert changed_settings({}, wanted) == []
    assert changed_settings(recorded, recorded) == []


def test_cli_rejects_bad_input(tmp_path, cli):
    r = cli('train', '--observation', 'sonar', '--out', tmp_path / 'x')
    assert r.returncode == 2 and "invalid choice: 'sonar'" in r.stderr
    r = cli('train', '--memory', '0', '--out', tmp_path / 'x')
    assert r.returncode == 2 and 'argument --memory: 0 must be >= 1' in r.stderr
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint at all')
    r = cli('eval', '--ckpt', bad)
    assert r.returncode == 2 and str(bad) in r.stderr
    r = cli('eval', '--ckpt', tmp_path / 'missing.pt')
    assert r.returncode == 2 and 'no such file' in r.stderr


@pytest.mark.slow  # trains
def test_eval_on_the_validation_set_is_the_set_training_validates_on(tmp_path):
    """gyre eval --set validation: the episodes of RunConfig.eval_every's validation, so that
    checkpoints are chosen without touching the test set."""
    from gyre_agent.controllers import make_controller
    from gyre_sim.episodes import heldout_episodes
    out = tmp_path / 'val.json'
    p = run_cli('eval', '--controller', 'flow_compensating', '--set', 'validation',
                '--episodes', '6', '--no-progress', '--json', str(out))
    text, _ = p.communicate(timeout=120)
    assert p.returncode == 0, text
    assert 'held-out set `validation`' in text
    got = json.loads(out.read_text())[0]
    assert got['set'] == 'heldout:validation'
    actor = make_controller('flow_compensating')
    want = evaluate(actor, 'paper', pinned=heldout_episodes(6, 'paper', name='validation'))
    test = evaluate(actor, 'paper', 6)
    assert got['mean_distance_cost'] == pytest.approx(want.summary()['mean_distance_cost'])
    assert got['mean_distance_cost'] != pytest.approx(test.summary()['mean_distance_cost'])
    for extra, msg in ((['--seed', '3'], 'give one of them'),
                       (['--store'], 'held-out test set only')):
        p = run_cli('eval', '--controller', 'straight', '--set', 'validation', *extra)
        text, _ = p.communicate(timeout=60)
        assert p.returncode == 2 and msg in text and 'Traceback' not in text, text


def test_checkpoint_format_errors_and_dimension_check(tmp_path):
    other = tmp_path / 'other.pt'
    torch.save({'format': 'someone.else/3', 'weights': torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match=r'other.pt.*format'):
        Policy.load(other)
    plain = tmp_path / 'plain.pt'
    torch.save({'a': 1}, plain)
    with pytest.raises(CheckpointError, match='no format tag'):
        Policy.load(plain)
    trainer = Trainer([AgentSpec(ObservationSpec('vorticity_history', 4), 0)],
                      tiny_cfg(episodes=8, warmup_episodes=8),
                      RunConfig(str(tmp_path / 'r'), eval_every=0, progress=False))
    policy = trainer.policy_of(0)
    path = tmp_path / 'p.pt'
    policy.save(path)
    ckpt = torch.load(path, weights_only=True)
    assert ckpt['format'] == 'gyre.policy/1' and ckpt['spec']['memory'] == 4
    loaded = Policy.load(path)
    obs = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)
    np.testing.assert_array_equal(loaded.act(obs), policy.act(obs))
    assert np.all(np.abs(loaded.act(obs * 100)) <= 0.2)
    with pytest.raises(ValueError, match=r'\(N, 6\).*got \(5, 7\)'):
        loaded.act(np.zeros((5, 7)))
    truncated = tmp_path / 'trunc.pt'
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(CheckpointError, match='trunc.pt'):
        Policy.load(truncated)


def test_eval_table_tells_checkpoints_of_the_same_file_name_apart():
    paths = ['results/run/naive_s1/best.pt', 'results/run/velocity_s1/best.pt',
             'checkpoints/velhist.pt']
    assert distinct_labels(paths) == ['naive_s1/best.pt', 'velocity_s1/best.pt',
                                      'checkpoints/velhist.pt']
    assert distinct_labels(['a/x.pt', 'b/y.pt']) == ['x.pt', 'y.pt']
    assert distinct_labels(['a/x.pt', 'a/x.pt']) == ['a/x.pt', 'a/x.pt']
    long = 'vorticity_history_m10_s1/best.pt'
    summary = {'name': long, 'episodes': 10, 'success_rate': 0.5, 'success_ci95': (0.2, 0.8),
               'mean_return': 1.0, 'mean_distance_cost': 2.0, 'mean_control_cost': 3.0,
               'mean_hits': 4.0}
    head, _, row = format_table([summary]).splitlines()
    assert row.startswith(long + '  ') and len(row) == len(head)  # columns stay aligned
    # and the rerun tracks of `gyre eval --rerun` keep them apart the same way
    taken: set[str] = set()
    assert [entity_name(n, taken) for n in distinct_labels(paths) + ['straight']] == [
        'naive_s1_best', 'velocity_s1_best', 'checkpoints_velhist', 'straight']


@pytest.mark.slow
def test_train_help_config_file_and_tensorboard(tmp_path):
    p = run_cli('train', '--help')
    out, _ = p.communicate(timeout=60)
    out = ' '.join(out.split('TD3 hyperparameters', 1)[1].split())  # the options, one line
    assert '(default: None)' not in out
    for name, default in (('--learning-rate', '0.0003'), ('--gamma', '0.99'), ('--tau', '0.005'),
                          ('--policy-noise', '0.2'), ('--noise-clip', '0.5'),
                          ('--policy-delay', '2'), ('--exploration-noise', '0.2'),
                          ('--huber-delta', '1.0'), ('--episodes', '8000'),
                          ('--warmup-episodes', '200'), ('--utd', '0.25')):
        assert f'(default: {default})' in out.split(name, 1)[1][:300], name
    cfg = tmp_path / 'td3.toml'
    cfg.write_text('[td3]\nlearning_rate = 0.001\nhidden = 16\nbatch_size = 16\n'
                   'episodes = 8\nwarmup_episodes = 4\nenvs_per_agent = 4\n[run]\n'
                   'eval_every = 4\neval_episodes = 4\n')
    tb = tmp_path / 'tb'
    p = run_cli('train', '--observation', 'naive', '--config', str(cfg), '--hidden', '8',
                '--no-progress', '--tensorboard', str(tb), '--out', str(tmp_path / 'run'))
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out
    run = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert run['config']['learning_rate'] == 0.001 and run['config']['hidden'] == 8  # flag wins
    assert run['run']['eval_every'] == 4
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    ea = EventAccumulator(str(tb / 'naive_s1'))
    ea.Reload()
    tags = set(ea.Tags()['scalars'])
    assert {'train/return', 'train/success_ma200', 'validation/success', 'loss/critic',
            'loss/actor', 'q/q1_mean', 'speed/updates_per_s'} <= tags, tags
    bad = tmp_path / 'bad.yaml'
    bad.write_text('learning_rat: 0.1\n')
    p = run_cli('train', '--config', str(bad), '--out', str(tmp_path / 'x'))
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2 and "unknown settings ['learning_rat']" in out
    p = run_cli('train', '--episodes', '16', '--out', str(tmp_path / 'y'))
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2 and '--warmup-episodes 200 >= --episodes 16' in out


@pytest.mark.slow  # trains
def test_warm_start_clones_the_controller_before_td3(tmp_path):
    from gyre_agent.controllers import make_controller
    from gyre_sim.env import DoubleGyreNavVectorEnv
    spec = ObservationSpec('velocity')
    cfg = TD3Config(hidden=64, batch_size=128, episodes=24, warmup_episodes=16,
                    envs_per_agent=8, warm_start='flow_compensating', warm_start_updates=3000)
    tr = Trainer([AgentSpec(spec, 3)], cfg, RunConfig(str(tmp_path / 'r'), eval_every=0,
                                                      progress=False))
    untrained = tr.policy_of(0)
    venv = DoubleGyreNavVectorEnv(64, spec)
    obs, _ = venv.reset(seed=5)
    for _ in range(100):  # observations along the controller's own trajectories
        obs, *_ = venv.step(make_controller('flow_compensating').act(obs))
    want = make_controller('flow_compensating').act(obs)
    tr.cfg = dataclasses.replace(cfg, episodes=16)  # the warm-up alone, then the clone
    tr.rounds = 2
    tr.train()
    cloned = tr.policy_of(0)
    err = lambda p: float(np.mean((p.act(obs.astype(np.float32)) - want) ** 2))  # noqa: E731
    assert err(cloned) < 0.5 * err(untrained), (err(cloned), err(untrained))
    with pytest.raises(ValueError, match='reads velocity observations'):
        Trainer([AgentSpec(ObservationSpec('naive'), 3)], cfg,
                RunConfig(str(tmp_path / 'x'), eval_every=0, progress=False))
    with pytest.raises(ValueError, match='needs --warmup-episodes > 0'):
        Trainer([AgentSpec(spec, 3)], dataclasses.replace(cfg, warmup_episodes=0),
                RunConfig(str(tmp_path / 'y'), eval_every=0, progress=False))


def test_a_shared_actor_trains_in_fleets_with_neighbours_and_separation(tmp_path, cli):
    """gyre train --fleet: an agent's envs are fleets of robots in one flow acting with its
    one actor; its observations hold the nearest fleet-mates; validation reports the
    separation; the checkpoint evaluates in fleets only."""
    import json

    from gyre_agent.policy import Policy
    run = tmp_path / 'run'
    r = cli('train', '--observation', 'velocity', '--neighbours', '1', '--fleet', '4',
            '--separation-weight', '1.0', '--separation-radius', '0.2', '--seeds', '2',
            '--episodes', '16', '--warmup-episodes', '8', '--envs-per-agent', '8',
            '--hidden', '16', '--batch-size', '32', '--eval-every', '8', '--eval-episodes',
            '8', '--no-progress', '--threads', '1', '--out', run)
    assert r.returncode == 0, r.stderr
    est = cli('train', '--observation', 'velocity', '--neighbours', '1', '--fleet', '4',
              '--hidden', '16', '--batch-size', '32', '--out', tmp_path / 'est', '--estimate')
    assert est.returncode == 0 and 'total about' in est.stdout, est.stderr
    agent = run / 'velocity_n1_s2'
    evals = [json.loads(line) for line in (agent / 'evals.jsonl').read_text().splitlines()]
    assert len(evals) == 2 and all(0 < e['mean_min_separation'] < 2.3 and
                                   0 <= e['close_share'] <= 1 for e in evals)
    policy = Policy.load(agent / 'policy.pt')
    assert policy.spec.neighbours == 1 and policy.spec.dim == 6
    ok = cli('eval', '--ckpt', agent / 'policy.pt', '--episodes', '8', '--fleet', '4',
             '--no-progress')
    assert ok.returncode == 0 and 'min sep m' in ok.stdout, ok.stderr
    alone = cli('eval', '--ckpt', agent / 'policy.pt', '--episodes', '8', '--no-progress')
    assert alone.returncode == 2 and 'need fleets of at least 2 robots' in alone.stderr
    bad = cli('train', '--observation', 'naive', '--fleet', '3', '--envs-per-agent', '8',
              '--episodes', '16', '--out', tmp_path / 'bad')
    assert bad.returncode == 2 and 'eval-episodes 200: must be a multiple of fleet (3)' \
        in bad.stderr, bad.stderr
    bad = cli('train', '--observation', 'naive', '--fleet', '3', '--envs-per-agent', '8',
              '--eval-episodes', '9', '--episodes', '16', '--warmup-episodes', '8', '--out',
              tmp_path / 'bad')
    assert bad.returncode == 2 and 'cannot be fleets of 3' in bad.stderr, bad.stderr
