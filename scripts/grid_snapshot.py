"""Carry a long `gyre train` run across machines that do not keep their disks: `save` copies
the run's logs, actors and its train state without the replay buffer (what git can hold) into a
folder; `restore` rebuilds a run folder from it that `gyre train ... --resume` continues (an
inexact resume: the replay is refilled for 2 collection rounds before updating again).

    python scripts/grid_snapshot.py save runs/paper-blind results/paper-blind/snapshot
    python scripts/grid_snapshot.py restore results/paper-blind/snapshot runs/paper-blind
    python scripts/grid_snapshot.py table results/paper-blind/snapshot   # progress, markdown

Logs are cut to the episodes the state has done, so the restored run continues exactly where
its state stopped. Take it right after the trainer saved its state (SIGSTOP it meanwhile): an
actor written after that save belongs to rounds the restored run will train again, so `save`
refuses a best.pt newer than the state.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys

import torch

STATE = 'train_state.pt'
SNAPSHOT_STATE = 'train_state_without_buffer.pt'  # not matched by .gitignore's train_state.pt


def _complete_lines(path: pathlib.Path, keep) -> str:
    out = []
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            break  # a torn last line of a running trainer
        if keep(rec):
            out.append(line + '\n')
    return ''.join(out)


def save(run: pathlib.Path, out: pathlib.Path) -> None:
    saved_at = (run / STATE).stat().st_mtime
    state = torch.load(run / STATE, weights_only=True, map_location='cpu')
    newer = [label for label in state['labels']
             if (run / label / 'best.pt').exists()
             and (run / label / 'best.pt').stat().st_mtime > saved_at]
    if newer:
        raise SystemExit(f'best.pt of {newer} is newer than {run / STATE}: snapshot right after '
                         'the next state save')
    state['buffer'] = None
    done = state['round'] * state['config']['envs_per_agent']
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (SNAPSHOT_STATE + '.tmp')
    torch.save(state, tmp)
    tmp.replace(out / SNAPSHOT_STATE)
    shutil.copyfile(run / 'run.json', out / 'run.json')
    for label in state['labels']:
        src, dst = run / label, out / label
        dst.mkdir(exist_ok=True)
        (dst / 'metrics.jsonl').write_text(
            _complete_lines(src / 'metrics.jsonl', lambda r: r['episode'] < done))
        (dst / 'evals.jsonl').write_text(
            _complete_lines(src / 'evals.jsonl', lambda r: r['train_episodes'] <= done))
        for name in ('policy.pt', 'best.pt'):
            if (src / name).exists():
                shutil.copyfile(src / name, dst / name)
    print(f'# {out}: {len(state["labels"])} agents at {done} episodes each '
          f'({(out / SNAPSHOT_STATE).stat().st_size / 1e6:.0f} MB of state, no replay buffer)')


def restore(snapshot: pathlib.Path, run: pathlib.Path) -> None:
    if (run / STATE).exists():
        raise SystemExit(f'{run} already holds a train state; resume that one')
    run.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(snapshot / SNAPSHOT_STATE, run / STATE)
    shutil.copyfile(snapshot / 'run.json', run / 'run.json')
    for agent in sorted(p for p in snapshot.iterdir() if p.is_dir()):
        shutil.copytree(agent, run / agent.name, dirs_exist_ok=True)
    print(f'# {run}: restored; continue with the command in {run / "run.json"} plus --resume')


def table(run: pathlib.Path, every: int = 1000) -> str:
    """A markdown table of a run's (or snapshot's) progress per agent: episodes done, the
    paper's metric (moving average of 200 training episodes) at the last episode, and the
    validation success (deterministic, on the validation episodes) every `every` episodes and
    at the last validation."""
    meta = json.loads((run / 'run.json').read_text())
    rows, points = [], set()
    for agent in meta['agents']:
        d = run / agent['label']
        metrics = [json.loads(x) for x in _complete_lines(d / 'metrics.jsonl', bool).splitlines()]
        evals = [json.loads(x) for x in _complete_lines(d / 'evals.jsonl', bool).splitlines()]
        curve = {r['train_episodes']: r['success_rate'] for r in evals}
        points |= set(curve)
        rows.append((agent['label'], len(metrics),
                     metrics[-1]['success_ma200'] if metrics else float('nan'), curve))
    points = sorted(points)
    points = [e for e in points if e % every == 0 or e == points[-1]]
    head = ('| agent | episodes | training MA200 (last) | best validation | '
            + ' | '.join(f'val@{e}' for e in points) + ' |')
    lines = [head, '|' + '---|' * (4 + len(points))]
    for label, n, ma, curve in rows:
        best = max(curve.values()) if curve else float('nan')
        lines.append(f'| {label} | {n} | {ma:.3f} | {best:.3f} | '
                     + ' | '.join(f'{curve[e]:.3f}' if e in curve else '' for e in points)
                     + ' |')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('action', choices=['save', 'restore', 'table'])
    ap.add_argument('source', type=pathlib.Path)
    ap.add_argument('dest', type=pathlib.Path, nargs='?')
    ap.add_argument('--every', type=int, default=1000,
                    help='table: validation columns every N training episodes (and the last)')
    args = ap.parse_args(argv)
    if args.action == 'table':
        print(table(args.source, args.every), end='')
        return 0
    if args.dest is None:
        ap.error(f'{args.action} needs a destination folder')
    (save if args.action == 'save' else restore)(args.source, args.dest)
    return 0


if __name__ == '__main__':
    sys.exit(main())
