"""gyre_trainer.experiments.plots: which metrics files a `gyre plot curves` call draws, under
which label, and the bands over seeds it draws."""
from __future__ import annotations

import numpy as np
import pytest

from gyre_trainer.experiments.plots import metrics_files, seed_band, seed_groups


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


def test_seed_groups_join_labels_that_differ_in_the_seed_only():
    labels = ['naive_s1', 'velocity_history_m10_s1', 'naive_s10', 'velocity_history_m10_s5',
              'utd_1/naive_s1', 'best_run', 'velocity_history_m10_params_s1']
    assert seed_groups(labels) == {
        'naive': ['naive_s1', 'naive_s10'],
        'velocity_history_m10': ['velocity_history_m10_s1', 'velocity_history_m10_s5'],
        'utd_1/naive': ['utd_1/naive_s1'], 'best_run': ['best_run'],
        'velocity_history_m10_params': ['velocity_history_m10_params_s1']}


def test_seed_band_over_the_episodes_every_seed_has():
    def run(values):
        y = np.asarray(values, dtype=np.float64)
        return {'episode': np.arange(len(y), dtype=np.float64), 'return': y,
                'success_ma200': y / 10}
    short, long = run([0, 2, 4]), run([2, 4, 6, 8, 10])
    x, mean, lo, hi = seed_band([short, long], 'success_ma200', 2)
    np.testing.assert_array_equal(x, [1, 2, 3])  # episodes counted from 1, the shorter run
    np.testing.assert_allclose(mean, [0.1, 0.3, 0.5])  # success_ma200 as it is
    np.testing.assert_allclose(lo, [0.0, 0.2, 0.4])
    np.testing.assert_allclose(hi, [0.2, 0.4, 0.6])
    _, mean, lo, hi = seed_band([short, long], 'return', 2)
    np.testing.assert_allclose(lo, [0.0, 1.0, 3.0])  # smoothed: trailing mean of 2
    np.testing.assert_allclose(hi, [2.0, 3.0, 5.0])
    np.testing.assert_allclose(mean, [1.0, 2.0, 4.0])
