"""scripts/pick_on_validation.py, the rule by which shipped checkpoints are replaced: a
candidate must beat the shipped file on the validation set (McNemar p < 0.05)."""
from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # evaluates 1,000 validation episodes per checkpoint

REPO = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = REPO / 'scripts' / 'pick_on_validation.py'


def pick(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=REPO)


def test_a_clearly_better_candidate_replaces_and_a_tie_keeps_the_shipped_file():
    weak, strong = 'checkpoints/velocity.pt', 'checkpoints/velhist.pt'
    out = pick(weak, strong, weak, '--episodes', 60)
    assert out.returncode == 0, out.stderr
    assert 'validation set, first 60 episodes' in out.stdout
    assert f'best candidate {strong}: replaces velocity.pt' in out.stdout
    # the same actor as a candidate: no discordant episode, p = 1, the shipped file stays
    tie = pick(strong, strong, '--episodes', 20)
    assert tie.returncode == 0, tie.stderr
    assert 'velhist.pt stays (difference +0.000, McNemar p 1' in tie.stdout


def test_bad_input_is_named(tmp_path):
    out = pick('checkpoints/velhist.pt', 'nowhere/x.pt', '--episodes', 5)
    assert out.returncode == 2 and 'nowhere/x.pt: no such checkpoint' in out.stderr
    broken = tmp_path / 'broken.pt'
    broken.write_bytes(b'not a checkpoint')
    out = pick('checkpoints/velhist.pt', broken, '--episodes', 5)
    assert out.returncode == 2 and 'broken.pt' in out.stderr and 'Traceback' not in out.stderr
    out = pick('checkpoints/velhist.pt', 'checkpoints/naive.pt', '--episodes', 0)
    assert out.returncode == 2 and '--episodes' in out.stderr and '>= 1' in out.stderr
