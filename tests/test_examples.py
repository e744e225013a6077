"""Every example in examples/ runs as its docstring says."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from gyre_trainer.closed_loop import node_command, processes, ros_env

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / 'examples'


def run(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=ros_env())


def test_evaluate_checkpoint_by_its_shipped_name():
    r = run(EXAMPLES / 'evaluate_checkpoint.py', 'velhist.pt', 20)
    assert r.returncode == 0, r.stderr
    assert 'velhist.pt: success' in r.stdout and 'straight: success' in r.stdout
    assert 'exact McNemar p =' in r.stdout


@pytest.mark.slow
def test_train_with_sb3_writes_a_gyre_checkpoint(tmp_path):
    r = run(EXAMPLES / 'train_with_sb3.py', 300, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / 'td3.pt').exists() and 'held-out success' in r.stdout


@pytest.mark.ros
def test_minimal_policy_node_drives_the_simulator(tmp_path, ros_domain):
    summary = tmp_path / 'summary.jsonl'
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 1, 'horizon': 200, 'lockstep_source': 'cmd_vel', 'seed': 3,
        'summary_path': str(summary), 'lockstep_timeout': 20.0})
    node = [sys.executable, str(EXAMPLES / 'minimal_policy_node.py')]
    with processes([node, sim], ros_domain[1], tmp_path / 'logs') as procs:
        assert procs[1].wait(timeout=120) == 0
    rows = [json.loads(line) for line in summary.read_text().splitlines()]
    assert len(rows) == 1 and rows[0]['steps'] == 200 and 'aborted' not in rows[0], rows
    assert rows[0]['control_cost'] > 0  # it commanded something
