"""scripts/velocity_study_table.py on committed results: the figures its README quotes come out
of the committed logs and evaluations, and bad input is named."""
from __future__ import annotations

import pathlib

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


def test_a_folder_without_agents_is_refused_by_name(table, tmp_path):
    r = table(tmp_path)
    assert r.returncode == 2 and f'{tmp_path}: no agent folder with an evals.jsonl' in r.stderr
