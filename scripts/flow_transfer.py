"""The transfer table (results/flows/): which sensing strategy survives a change of flow.

The shipped agents and the controllers on the same held-out test episodes (start and goal
pairs, paired across flows) in: the double gyre (preset paper draws); the double gyre with
(A, eps, omega) fixed at the gridded copy's values; that gridded copy (written from the closed
form on a 0.01 m grid, a frame every 0.1 s); and the turbulence files given (gyre flow generate).
The gridded copy against its closed form is the check of the flow interface: per agent an
exact McNemar test on the same episodes.

    python scripts/flow_transfer.py --turbulence T1.nc T2.nc --out results/flows
    python scripts/flow_transfer.py --turbulence T1.nc T2.nc --out results/flows \
        --policy velhist_turbulence=runs/x/velocity_history_m10_s1/best.pt --only velhist \
        velhist_turbulence --pair velhist velhist_turbulence --json velhist_turbulence.json

    python scripts/flow_transfer.py --out results/flows --merge a.json b.json   # split runs

Writes transfer.json (or --json: every summary, the per-episode successes' McNemar tests)
and prints the table as markdown. --policy adds a trained actor; --only evaluates only the
named actors; --pair A B tests A against B in every flow (exact McNemar, same episodes).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

from gyre_agent.controllers import make_controller
from gyre_agent.policy import Policy, resolve_checkpoint
from gyre_sim.episodes import Episodes, heldout_episodes
from gyre_sim.flows import DoubleGyre, load_flow
from gyre_sim.flows.gridded import write_double_gyre
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.stats import mcnemar

AGENTS = ('naive', 'velocity', 'vorticity', 'velhist', 'vorthist')
CONTROLLERS = ('straight', 'flow_compensating')
FIXED = {'A': 0.1, 'eps': 0.25, 'omega': 1.5}


def actors(extra: dict[str, str], only: list[str] | None):
    every = [(name, lambda n=name: Policy.load(resolve_checkpoint(f'{n}.pt'))) for name in AGENTS]
    every += [(name, lambda n=name: make_controller(n)) for name in CONTROLLERS + ('oracle',)]
    for path in extra.values():
        Policy.load(path)  # refused here, by name, before any evaluation
    every += [(name, lambda p=path: Policy.load(p)) for name, path in extra.items()]
    unknown = set(only or ()) - {name for name, _ in every}
    if unknown:
        raise ValueError(f'--only: no actor {sorted(unknown)} (shipped: {AGENTS}, controllers: '
                         f'{CONTROLLERS + ("oracle",)}, --policy: {sorted(extra)})')
    return [(name, make) for name, make in every if only is None or name in only]


def pinned_to(episodes: Episodes, **values: float) -> Episodes:
    params = episodes.params.copy()
    for k, v in values.items():
        params[:, DoubleGyre.param_names.index(k)] = v
    return Episodes(episodes.start, episodes.goal, params)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--turbulence', nargs='*', default=[], help='flow files (gyre flow generate)')
    p.add_argument('--episodes', type=int, default=1000)
    p.add_argument('--oracle-episodes', type=int, default=100,
                   help='the oracle plans by sampling: fewer episodes (the first of the set)')
    p.add_argument('--out', required=True)
    p.add_argument('--merge', nargs='+', metavar='JSON',
                   help='evaluate nothing: merge the files of runs split by --only into '
                        'OUT/transfer.json and print the table')
    p.add_argument('--json', default='transfer.json', help='file name in --out')
    p.add_argument('--policy', action='append', default=[], metavar='NAME=CKPT',
                   help='a trained actor beside the shipped ones (repeatable)')
    p.add_argument('--only', nargs='+', metavar='NAME', help='evaluate only these actors')
    p.add_argument('--pair', nargs=2, metavar=('A', 'B'),
                   help='also test actor A against B in every flow (McNemar)')
    args = p.parse_args()
    try:
        if args.merge:
            return merge(args.merge, pathlib.Path(args.out))
        bad = [item for item in args.policy if '=' not in item]
        if bad:
            raise ValueError(f'--policy {bad[0]!r}: expected NAME=CHECKPOINT')
        extra = dict(item.split('=', 1) for item in args.policy)
        chosen = actors(extra, args.only)
        turbulence = [(pathlib.Path(f).stem, load_flow(f)) for f in args.turbulence]
    except (ValueError, OSError) as e:
        p.error(str(e))  # exit 2
    names = [name for name, _ in chosen]
    if args.pair and not set(args.pair) <= set(names):
        p.error(f'--pair {args.pair}: both must be among the actors {names}')
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    test = heldout_episodes(args.episodes, 'paper', name='test')
    tmp = tempfile.TemporaryDirectory()
    # 0.01 m cells and a frame per control step: speed error 2.5e-4 m/s RMS (7.2e-4 largest)
    copy = write_double_gyre(pathlib.Path(tmp.name) / 'double_gyre_copy.nc', nx=201, ny=101,
                             frames=801, dt=0.1, **FIXED)
    flows = [('double_gyre', load_flow('double_gyre'), test),
             ('double_gyre fixed', load_flow('double_gyre'), pinned_to(test, **FIXED)),
             ('gridded copy', load_flow(str(copy)), test)]
    flows += [(label, flow, test) for label, flow in turbulence]
    rows, successes = [], {}
    for label, flow, episodes in flows:
        for name, make in chosen:
            n = args.oracle_episodes if name == 'oracle' else args.episodes
            t0 = time.perf_counter()
            res = evaluate(make(), 'paper', pinned=episodes.select(slice(0, n)), name=name,
                           flow=flow)
            s = res.summary()
            s.update(flow=label, flow_id=flow.flow_id, flow_hash=flow.content_hash,
                     rms_speed=flow.characteristic_speed,
                     seconds=round(time.perf_counter() - t0, 1))
            rows.append(s)
            successes[(label, name)] = res.success
            print(f'{label:>20} {name:>18} {s["success_rate"]:.3f} ({s["seconds"]} s)',
                  file=sys.stderr, flush=True)
    tests = {name: mcnemar(successes[('double_gyre fixed', name)],
                           successes[('gridded copy', name)]) for name in names}
    pairs = {label: mcnemar(successes[(label, args.pair[0])], successes[(label, args.pair[1])])
             for label, _, _ in flows} if args.pair else None
    (out / args.json).write_text(json.dumps(
        {'command': 'python ' + ' '.join(sys.argv), 'episodes': args.episodes,
         'oracle_episodes': args.oracle_episodes, 'fixed': FIXED, 'rows': rows,
         'gridded_copy_vs_closed_form_mcnemar': tests,
         'pair': {'a': args.pair[0], 'b': args.pair[1], 'mcnemar': pairs} if pairs else None},
        indent=1) + '\n')
    print_table(rows, tests, pairs and {'a': args.pair[0], 'b': args.pair[1], 'mcnemar': pairs})
    return 0


def print_table(rows: list[dict], tests: dict, pair: dict | None) -> None:
    labels = list(dict.fromkeys(r['flow'] for r in rows))
    names = list(dict.fromkeys(r['name'] for r in rows))
    print('| agent | ' + ' | '.join(labels) + ' | copy vs closed form (McNemar p) |')
    print('|---' * (len(labels) + 2) + '|')
    for name in names:
        cells = [next((f'{r["success_rate"]:.3f}' for r in rows
                       if r['flow'] == lab and r['name'] == name), '-') for lab in labels]
        print(f'| {name} | ' + ' | '.join(cells) + f' | {tests[name]["p"]:.3f} |')
    if pair:
        print(f'\n{pair["a"]} against {pair["b"]} (exact McNemar p): ' + ', '.join(
            f'{label} {t["p"]:.3g}' for label, t in pair['mcnemar'].items()))


def merge(files: list[str], out: pathlib.Path) -> int:
    """One transfer.json from runs that split the actors between processes (--only); an actor
    evaluated in more than one file is taken from the last."""
    parts = []
    for f in files:
        try:
            parts.append(json.loads(pathlib.Path(f).read_text()))
        except json.JSONDecodeError as e:
            raise ValueError(f'--merge {f}: not a transfer file ({e})') from e
        if not {'episodes', 'rows', 'gridded_copy_vs_closed_form_mcnemar'} <= set(parts[-1]):
            raise ValueError(f'--merge {f}: not a transfer file (no rows)')
    if len({p['episodes'] for p in parts}) != 1:
        raise ValueError(f'--merge {files}: the runs used different --episodes')
    rows = {(r['flow'], r['name']): r for p in parts for r in p['rows']}
    tests = {k: v for p in parts for k, v in p['gridded_copy_vs_closed_form_mcnemar'].items()}
    merged = {'commands': [p['command'] for p in parts], 'episodes': parts[0]['episodes'],
              'fixed': FIXED, 'rows': list(rows.values()),
              'gridded_copy_vs_closed_form_mcnemar': tests}
    (out / 'transfer.json').write_text(json.dumps(merged, indent=1) + '\n')
    print_table(merged['rows'], tests, None)
    return 0

if __name__ == '__main__':
    sys.exit(main())
