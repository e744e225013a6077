"""scripts/grid_snapshot.py carries a run across machines: save without the replay buffer,
restore, resume (inexact: a refill before updating again), and its progress table."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest
import torch

from gyre_agent.observations import ObservationSpec
from gyre_trainer.algo.td3 import TD3Config
from gyre_trainer.training.agents import AgentSpec
from gyre_trainer.training.online import RunConfig, Trainer

pytestmark = pytest.mark.slow  # trains two tiny agents, runs the script

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / 'scripts' / 'grid_snapshot.py'
AGENTS = [AgentSpec(ObservationSpec('naive'), 3), AgentSpec(ObservationSpec('vorticity'), 3)]


def snapshot(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def cfg(episodes: int) -> TD3Config:
    return TD3Config(hidden=32, batch_size=32, episodes=episodes, warmup_episodes=4,
                     envs_per_agent=2, updates_per_step=0.25)


def run_config(out: pathlib.Path) -> RunConfig:
    return RunConfig(str(out), eval_every=4, eval_episodes=4, progress=False,
                     checkpoint_minutes=0)


def lines(path: pathlib.Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


@pytest.fixture(scope='module')
def trained(tmp_path_factory) -> pathlib.Path:
    run = tmp_path_factory.mktemp('snap') / 'run'
    Trainer(AGENTS, cfg(8), run_config(run), command='gyre train (test)').train()
    return run


def test_save_restore_resume(trained, tmp_path):
    state = torch.load(trained / 'train_state.pt', weights_only=True)
    assert state['buffer'] is not None  # the run's own state holds its replay
    # a trainer stopped after its save wrote one more episode and a torn line: not carried
    metrics = trained / AGENTS[0].label / 'metrics.jsonl'
    whole = metrics.read_text()
    extra = {**lines(metrics)[-1], 'episode': 8}
    metrics.write_text(whole + json.dumps(extra) + '\n' + '{"episode": 9, "ret')
    snap = tmp_path / 'snapshot'
    r = snapshot('save', trained, snap)
    metrics.write_text(whole)
    assert r.returncode == 0, r.stderr
    assert '2 agents at 8 episodes each' in r.stdout
    assert not (snap / 'train_state.pt').exists()  # .gitignore'd name: never in a snapshot
    carried = torch.load(snap / 'train_state_without_buffer.pt', weights_only=True)
    assert carried['buffer'] is None and carried['round'] == state['round']
    for a in AGENTS:
        assert [m['episode'] for m in lines(snap / a.label / 'metrics.jsonl')] == list(range(8))
        assert [e['train_episodes'] for e in lines(snap / a.label / 'evals.jsonl')] == [4, 8]
        assert (snap / a.label / 'best.pt').exists() and (snap / a.label / 'policy.pt').exists()

    table = snapshot('table', snap, '--every', '4').stdout.splitlines()
    assert table[0].startswith('| agent | episodes | training MA200 (last) | best validation |')
    assert table[0].endswith('| val@4 | val@8 |')
    assert [row.split(' | ')[1] for row in table[2:]] == ['8', '8']

    run = tmp_path / 'restored'
    r = snapshot('restore', snap, run)
    assert r.returncode == 0, r.stderr
    again = snapshot('restore', snap, run)
    assert again.returncode != 0 and 'already holds a train state' in again.stderr
    resumed = Trainer(AGENTS, cfg(14), run_config(run), command='gyre train (test)')
    resumed.train(resume=True)
    assert resumed.refill_to > 0  # inexact: the replay was refilled before updating
    for a in AGENTS:
        assert [m['episode'] for m in lines(run / a.label / 'metrics.jsonl')] == list(range(14))


def test_save_refuses_an_actor_newer_than_the_state(trained, tmp_path):
    best = trained / AGENTS[1].label / 'best.pt'
    st = (trained / 'train_state.pt').stat()
    os.utime(best, (st.st_atime, st.st_mtime + 60))
    try:
        r = snapshot('save', trained, tmp_path / 'snapshot')
    finally:
        os.utime(best, (st.st_atime, st.st_mtime))
    assert r.returncode != 0
    assert f"best.pt of ['{AGENTS[1].label}'] is newer than" in r.stderr
    assert not (tmp_path / 'snapshot').exists()
