"""Should a shipped checkpoint be replaced? Its success and the candidates' on the same
episodes of the *validation* set (never the test set), each candidate paired with it by the
exact McNemar test.

    python scripts/pick_on_validation.py checkpoints/velhist.pt \
        results/paper-blind/policies/velocity_history_m10_s{1,5,10}.pt --episodes 1000

Rule used for checkpoints/: the candidate with the highest validation success replaces the
shipped file when it beats it with McNemar p < 0.05; otherwise the shipped file stays.
"""
from __future__ import annotations

import argparse
import pathlib

from gyre_agent.policy import CheckpointError, Policy, resolve_checkpoint
from gyre_sim.episodes import PRESETS, heldout_episodes
from gyre_trainer.cli.common import int_at_least
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.stats import mcnemar

ALPHA = 0.05


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('shipped', help='the shipped checkpoint (a path or a shipped name)')
    ap.add_argument('candidates', nargs='+', help='checkpoints that might replace it')
    ap.add_argument('--episodes', type=int_at_least(1), default=1000,
                    help='validation episodes')
    ap.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    args = ap.parse_args()
    paths = [pathlib.Path(resolve_checkpoint(args.shipped))] + \
        [pathlib.Path(c) for c in args.candidates]
    for p in paths:
        if not p.is_file():
            ap.error(f'{p}: no such checkpoint')
    try:
        policies = [Policy.load(p) for p in paths]
    except CheckpointError as e:
        ap.error(str(e))
    episodes = heldout_episodes(args.episodes, args.preset, name='validation')
    results = [evaluate(policy, args.preset, pinned=episodes, name=p.name).success
               for policy, p in zip(policies, paths)]
    print(f'# validation set, first {args.episodes} episodes, preset {args.preset}')
    print(f'{"checkpoint":<60}{"success":>9}{"- shipped":>11}{"McNemar p":>11}')
    print(f'{str(paths[0]):<60}{results[0].mean():>9.3f}')
    tests = [mcnemar(s, results[0]) for s in results[1:]]
    for p, s, m in zip(paths[1:], results[1:], tests):
        print(f'{str(p):<60}{s.mean():>9.3f}{m["difference"]:>+11.3f}{m["p"]:>11.2g}')
    best = max(range(1, len(paths)), key=lambda i: results[i].mean())
    m = tests[best - 1]
    replace = m['difference'] > 0 and m['p'] < ALPHA
    print(f'# best candidate {paths[best]}: '
          + (f'replaces {paths[0].name}' if replace else f'{paths[0].name} stays')
          + f' (difference {m["difference"]:+.3f}, McNemar p {m["p"]:.2g}, rule p < {ALPHA})')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
