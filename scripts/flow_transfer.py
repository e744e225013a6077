"""The transfer table (results/flows/): which sensing strategy survives a change of flow.

The shipped agents and the controllers on the same held-out test episodes (start and goal
pairs, paired across flows) in: the double gyre (preset paper draws); the double gyre with
(A, eps, omega) fixed at the gridded copy's values; that gridded copy (written from the closed
form on a 0.01 m grid, a frame every 0.1 s); and the turbulence files given (gyre flow generate).
The gridded copy against its closed form is the check of the flow interface: per agent an
exact McNemar test on the same episodes.

    python scripts/flow_transfer.py --turbulence T1.nc T2.nc --out results/flows

Writes transfer.json (every summary, the per-episode successes' McNemar tests) and prints
the table as markdown.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

import numpy as np

from gyre_agent.controllers import make_controller
from gyre_agent.policy import Policy, resolve_checkpoint
from gyre_sim.episodes import Episodes, heldout_episodes
from gyre_sim.flows import load_flow
from gyre_sim.flows.gridded import write_double_gyre
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.stats import mcnemar

AGENTS = ('naive', 'velocity', 'vorticity', 'velhist', 'vorthist')
CONTROLLERS = ('straight', 'flow_compensating')
FIXED = {'A': 0.1, 'eps': 0.25, 'omega': 1.5}


def actors():
    for name in AGENTS:
        yield name, lambda n=name: Policy.load(resolve_checkpoint(f'{n}.pt'))
    for name in CONTROLLERS + ('oracle',):
        yield name, lambda n=name: make_controller(n)


def pinned_to(episodes: Episodes, **values: float) -> Episodes:
    n = len(episodes)
    full = {k: np.full(n, v) for k, v in values.items()}
    return Episodes(episodes.start, episodes.goal, full.get('A', episodes.A),
                    full.get('eps', episodes.eps), full.get('omega', episodes.omega))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--turbulence', nargs='*', default=[], help='flow files (gyre flow generate)')
    p.add_argument('--episodes', type=int, default=1000)
    p.add_argument('--oracle-episodes', type=int, default=100,
                   help='the oracle plans by sampling: fewer episodes (the first of the set)')
    p.add_argument('--out', required=True)
    args = p.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    test = heldout_episodes(args.episodes, 'paper', name='test')
    tmp = tempfile.TemporaryDirectory()
    # 0.01 m cells and a frame per control step: the interpolation error is ~1e-4 m/s
    copy = write_double_gyre(pathlib.Path(tmp.name) / 'double_gyre_copy.nc', nx=201, ny=101,
                             frames=801, dt=0.1, **FIXED)
    flows = [('double_gyre', load_flow('double_gyre'), test),
             ('double_gyre fixed', load_flow('double_gyre'), pinned_to(test, **FIXED)),
             ('gridded copy', load_flow(str(copy)), test)]
    flows += [(pathlib.Path(f).stem, load_flow(f), test) for f in args.turbulence]
    rows, successes = [], {}
    for label, flow, episodes in flows:
        for name, make in actors():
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
                           successes[('gridded copy', name)]) for name, _ in actors()}
    (out / 'transfer.json').write_text(json.dumps(
        {'command': 'python ' + ' '.join(sys.argv), 'episodes': args.episodes,
         'oracle_episodes': args.oracle_episodes, 'fixed': FIXED, 'rows': rows,
         'gridded_copy_vs_closed_form_mcnemar': tests}, indent=1) + '\n')
    labels = [f[0] for f in flows]
    print('| agent | ' + ' | '.join(labels) + ' | copy vs closed form (McNemar p) |')
    print('|---' * (len(labels) + 2) + '|')
    for name, _ in actors():
        cells = [next(f'{r["success_rate"]:.3f}' for r in rows
                      if r['flow'] == lab and r['name'] == name) for lab in labels]
        print(f'| {name} | ' + ' | '.join(cells) + f' | {tests[name]["p"]:.3f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
