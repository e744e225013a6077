"""results/fleet: actors evaluated in fleets on the same held-out episodes, paired.

Each actor runs on the first N test episodes grouped into fleets of R robots (episodes
R f .. R f + R - 1 share one flow, the first one's parameters), deterministic; per robot its
success and its smallest distance to a fleet-mate over the episode. Compared pairwise on the
same robot-episodes: success by exact McNemar; the smallest separation by the mean paired
difference with a bootstrap interval over fleets (the robots of a fleet are not independent).
An actor without neighbours also runs alone (fleet 1) on the same episodes.

    python scripts/fleet_comparison.py --actor shared=A/best.pt --actor alone=B/best.pt \
        [--episodes 1000] [--fleet 4] [--json results/fleet/comparison.json]
"""
from __future__ import annotations

import argparse
import itertools
import json
import pathlib

import numpy as np

from gyre_agent.policy import Policy
from gyre_sim.reward import DELTA
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.stats import mcnemar, wilson_interval


def fleet_bootstrap(diff: np.ndarray, fleet: int, rng: np.random.Generator,
                    draws: int = 10_000) -> tuple[float, float]:
    """95% interval of the mean of per-robot differences, resampling whole fleets."""
    per_fleet = diff.reshape(-1, fleet).mean(axis=1)
    idx = rng.integers(0, len(per_fleet), (draws, len(per_fleet)))
    lo, hi = np.percentile(per_fleet[idx].mean(axis=1), [2.5, 97.5])
    return float(lo), float(hi)


def row(name: str, success: np.ndarray, returns: np.ndarray, sep: np.ndarray | None,
        fleet: int) -> dict:
    k, n = int(success.sum()), int(success.size)
    out = {'actor': name, 'fleet': fleet, 'episodes': n, 'success_rate': k / n,
           'success_ci95': list(wilson_interval(k, n)), 'mean_return': float(returns.mean())}
    if sep is not None:
        out.update(mean_min_separation=float(sep.mean()),
                   median_min_separation=float(np.median(sep)),
                   close_share=float((sep < DELTA).mean()),
                   within_0_1_m_share=float((sep < 0.1).mean()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--actor', action='append', required=True, metavar='LABEL=CKPT')
    ap.add_argument('--episodes', type=int, default=1000)
    ap.add_argument('--fleet', type=int, default=4)
    ap.add_argument('--json', type=pathlib.Path)
    args = ap.parse_args()
    if args.episodes % args.fleet:
        ap.error(f'--episodes {args.episodes} is not a multiple of --fleet {args.fleet}')
    actors = {}
    for item in args.actor:
        label, sep, path = item.partition('=')
        if not sep:
            ap.error(f'--actor {item!r}: give LABEL=CKPT')
        actors[label] = (path, Policy.load(path))
    rows, results = [], {}
    for label, (path, policy) in actors.items():
        res = evaluate(policy, episodes=args.episodes, fleet=args.fleet, name=label)
        results[label] = res
        rows.append({**row(label, res.success, res.returns, res.min_separation, args.fleet),
                     'checkpoint': path})
        if not policy.spec.neighbours:
            alone = evaluate(policy, episodes=args.episodes, name=label)
            rows.append({**row(label, alone.success, alone.returns, None, 1),
                         'checkpoint': path})
    rng = np.random.default_rng(0)
    pairs = []
    for a, b in itertools.combinations(results, 2):
        ra, rb = results[a], results[b]
        diff = ra.min_separation - rb.min_separation
        lo, hi = fleet_bootstrap(diff, args.fleet, rng)
        pairs.append({'a': a, 'b': b, 'success_mcnemar': mcnemar(ra.success, rb.success),
                      'min_separation_mean_difference_m': float(diff.mean()),
                      'min_separation_difference_ci95_fleet_bootstrap': [lo, hi]})
    print('| actor | fleet | success [95% Wilson] | mean return | mean / median min separation '
          '(m) | within 0.055 m | within 0.1 m |')
    print('|---|---|---|---|---|---|---|')
    for r in rows:
        lo, hi = r['success_ci95']
        sep = (f"{r['mean_min_separation']:.3f} / {r['median_min_separation']:.3f} | "
               f"{r['close_share']:.3f} | {r['within_0_1_m_share']:.3f}"
               if 'mean_min_separation' in r else '- | - | -')
        print(f"| {r['actor']} | {r['fleet']} | {r['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] | "
              f"{r['mean_return']:.1f} | {sep} |")
    for p in pairs:
        m = p['success_mcnemar']
        lo, hi = p['min_separation_difference_ci95_fleet_bootstrap']
        print(f"{p['a']} vs {p['b']}: success McNemar {m['only_a']} / {m['only_b']} discordant, "
              f"p {m['p']:.3g}; min separation {p['min_separation_mean_difference_m']:+.4f} m "
              f"[{lo:+.4f}, {hi:+.4f}] (fleet bootstrap)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'episodes': args.episodes, 'fleet': args.fleet,
                                         'set': 'heldout:test', 'rows': rows, 'pairs': pairs},
                                        indent=1) + '\n')
        print(f'# wrote {args.json}')


if __name__ == '__main__':
    main()
