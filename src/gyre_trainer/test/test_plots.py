"""gyre_trainer.experiments.plots: which metrics files a `gyre plot curves` call draws, under
which label."""
from __future__ import annotations

import pytest

from gyre_trainer.experiments.plots import metrics_files


def test_same_agent_in_two_runs_gets_two_labels(tmp_path):
    for run in ('utd_1', 'utd_0.25'):
        for agent in ('velocity_s1', 'naive_s1'):
            (tmp_path / run / agent).mkdir(parents=True)
            (tmp_path / run / agent / 'metrics.jsonl').write_text('')
    alone = metrics_files([tmp_path / 'utd_1'])
    assert list(alone) == ['naive_s1', 'velocity_s1']
    both = metrics_files([tmp_path / 'utd_1', tmp_path / 'utd_0.25' / 'velocity_s1'])
    assert list(both) == ['utd_1/naive_s1', 'utd_1/velocity_s1', 'utd_0.25/velocity_s1']
    assert both['utd_0.25/velocity_s1'] == tmp_path / 'utd_0.25' / 'velocity_s1' / 'metrics.jsonl'
    with pytest.raises(FileNotFoundError, match='no metrics.jsonl here'):
        metrics_files([tmp_path / 'nothing'])
