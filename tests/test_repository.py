"""The repository stays small to clone: no training state, replay buffer or bulky
intermediate is tracked (results/README.md says where outputs go)."""
from __future__ import annotations

import pathlib
import posixpath
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAX_RESULT_BYTES = 5 * 1024 * 1024
"""The largest file a results folder may track: logs, reports, figures and small actors."""


def tracked_files() -> list[str]:
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True,
                             check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip('not a git checkout: nothing is tracked')
    return [p for p in out.decode().split('\0') if p]


def allowed_torch_file(path: str) -> bool:
    """A .pt file may be a shipped checkpoint or an actor in a study's policies/ folder."""
    parts = pathlib.PurePosixPath(path).parts
    return parts[0] == 'checkpoints' or (parts[0] == 'results' and 'policies' in parts[:-1])


def test_no_tracked_file_under_results_exceeds_5_mb():
    big = [(p, (ROOT / p).stat().st_size) for p in tracked_files()
           if p.startswith('results/') and (ROOT / p).is_file()
           and (ROOT / p).stat().st_size > MAX_RESULT_BYTES]
    assert not big, f'tracked files over 5 MB under results/: {big}'


def test_torch_files_only_as_checkpoints_or_study_policies():
    stray = [p for p in tracked_files() if p.endswith('.pt') and not allowed_torch_file(p)]
    assert not stray, f'.pt files outside checkpoints/ and results/*/policies/: {stray}'


STATE_SUFFIXES = ('.pt', '.pth', '.npz', '.npy', '.pkl', '.bin', '.tmp')


def test_no_train_state_replay_or_snapshot_is_tracked():
    names = [p for p in tracked_files()
             if '/snapshot/' in f'/{p}' or (p.endswith(STATE_SUFFIXES) and any(
                 w in pathlib.PurePosixPath(p).name for w in ('train_state', 'replay')))]
    assert not names, f'training states, replays or snapshots tracked: {names}'


@pytest.mark.parametrize('path, ok', [
    ('checkpoints/velhist.pt', True), ('results/paper-blind/policies/naive_s1.pt', True),
    ('results/archive/cpu-paper/policies/final/naive_s1.pt', True),
    ('results/paper-blind/train/naive_s1/best.pt', False), ('runs/x/policy.pt', False),
    ('results/policies.pt', False)])
def test_the_rule_for_torch_files(path, ok):
    assert allowed_torch_file(path) == ok


def test_every_relative_link_of_the_readmes_and_docs_resolves():
    """A moved study or doc leaves no dangling link behind (README, docs/, results/)."""
    tracked = set(tracked_files())
    folders = {'/'.join(p.split('/')[:i]) for p in tracked for i in range(1, p.count('/') + 1)}
    docs = [p for p in tracked if p.endswith('.md') and
            (p == 'README.md' or p.startswith(('docs/', 'results/', 'checkpoints/')))]
    broken = []
    for doc in docs:
        for target in re.findall(r'\]\(([^)\s]+)\)', (ROOT / doc).read_text()):
            if re.match(r'[a-z]+:', target) or target.startswith('#'):
                continue  # a web address or an anchor in the same page
            path = posixpath.normpath(
                posixpath.join(posixpath.dirname(doc), target.split('#')[0]))
            if path not in tracked and path.rstrip('/') not in folders:
                broken.append(f'{doc}: {target}')
    assert not broken, broken

