"""Print a study part's table: its agents' validation success and training moving average at
given episode counts beside the blind grid's agents of the same kind and seed
(results/paper-blind/train; an agent with parameters, velocity_params_s1, beside velocity_s1;
velocity_history_m5_s1 beside velocity_history_m10_s1),
paired by seed (per count and metric the differences, their mean with a t interval over the
seeds and, from three seeds, the verdicts), and the held-out figures of its evaluations.

    python scripts/velocity_study_table.py results/velocity-study/warm-start \
        --at 200 400 600 800 1000 1200 [--heldout 5000]

PART holds one folder per agent (a gyre train run folder, or a study's copy of its logs).
--also DIR ... lists the curves of DIR's agent of the same label too (a control run).
--heldout N (on a run folder) first evaluates each agent's validation-best (best.pt) and
final (policy.pt) actor on the first N test episodes into PART/eval/ (summary and
per-episode successes).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys

from gyre_agent.policy import Policy
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.claims import estimate_text
from gyre_trainer.experiments.results import learning_curves, success_of
from gyre_trainer.experiments.stats import (MIN_SEEDS, equivalence, mcnemar, superiority,
                                            t_interval)
from gyre_trainer.labels import group_label, seed_of

REPO = pathlib.Path(__file__).resolve().parents[1]
BLIND = REPO / 'results' / 'paper-blind'


def blind_label(agent: str) -> str:
    """The blind grid's agent of the same kind and seed (a history kind at its M = 10)."""
    return re.sub(r'_history_m\d+_', '_history_m10_', agent.replace('_params', ''))


def evaluate_actors(part: pathlib.Path, agents: list[str], episodes: int) -> None:
    (part / 'eval').mkdir(exist_ok=True)
    for agent in agents:
        for actor, file in (('best', 'best.pt'), ('final', 'policy.pt')):
            res = evaluate(Policy.load(part / agent / file), 'paper', episodes,
                           name=f'{agent}_{actor}')
            record = {**res.summary(), 'actor': file, 'set': {'name': 'test',
                                                              'episodes': episodes},
                      'success_bits': ''.join('1' if s else '0' for s in res.success)}
            (part / 'eval' / f'{agent}_{actor}.json').write_text(json.dumps(record) + '\n')
            print(f'{agent} {file}: {record["success_rate"]:.3f}', file=sys.stderr)


def print_differences(part: str, diffs: dict[int, list[dict[str, float]]]) -> None:
    """Per count and metric: this part minus the blind grid per agent (seed), the mean with a
    t interval over the seed pairs and, from MIN_SEEDS pairs, the verdicts (the report's
    rules) on "this part beats the blind grid" and "they differ by no more than 0.05"."""
    print(f'{part} minus the blind grid, paired by seed (mean [95% t over seeds]):\n')
    print('| metric | episodes | per seed | mean | beats | within +-0.05 |')
    print('|---|---|---|---|---|---|')
    for k, metric in enumerate(('validation', 'training moving average')):
        for n, by_metric in diffs.items():
            d = by_metric[k]
            if not d:
                continue
            est = t_interval(list(d.values())).to_dict()
            judged = len(d) >= MIN_SEEDS
            print(f'| {metric} | {n} | ' + ', '.join(f's{seed_of(a)} {x:+.3f}'
                                                     for a, x in d.items()) +
                  f' | {estimate_text(est)} | ' +
                  (f'{superiority(est)} | {equivalence(est)} |' if judged else
                   f'{len(d)} seed pair{"s" * (len(d) > 1)}, judged from {MIN_SEEDS} | |'))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('part', help='a folder of gyre train agent folders (e.g. velocity_s1/)')
    p.add_argument('--at', type=int, nargs='+', default=[200, 400, 600, 800, 1000, 1200])
    p.add_argument('--heldout', type=int, default=0, metavar='N',
                   help='evaluate best.pt and policy.pt on the first N test episodes first')
    p.add_argument('--also', type=pathlib.Path, nargs='*', default=[], metavar='DIR',
                   help="more folders whose agent of the same label is listed beside (such "
                        "as results/paper-params/control): curves only, not in the differences")
    args = p.parse_args()
    part = pathlib.Path(args.part)
    agents = sorted((d.name for d in part.iterdir() if (d / 'evals.jsonl').exists()),
                    key=lambda a: (group_label(a), seed_of(a) or 0))  # s5 before s10
    if not agents:
        p.error(f'{part}: no agent folder with an evals.jsonl')
    for d in args.also:
        if not d.is_dir():
            p.error(f'--also {d}: not a folder')
    if args.heldout:
        evaluate_actors(part, agents, args.heldout)
    curves = {a: (learning_curves(part / a), learning_curves(BLIND / 'train' / blind_label(a)))
              for a in agents}
    also = {a: [(d.name, learning_curves(d / a)) for d in args.also
                if (d / a / 'evals.jsonl').exists()] for a in agents}
    diffs: dict[int, list[dict[str, float]]] = {n: [{}, {}] for n in args.at}
    for title, k in (('Validation success (200 validation episodes, deterministic)', 0),
                     ('Training moving average (200 episodes, with exploration noise)', 1)):
        print(f'{title}, this part and the blind grid, same seed:\n')
        print('| agent | ' + ' | '.join(str(n) for n in args.at) + ' |')
        print('|---' * (len(args.at) + 1) + '|')
        for agent, (mine, blind) in curves.items():
            for label, c in ((f'{agent} {part.name}', mine[k]),
                             (f'{blind_label(agent)} paper-blind', blind[k]),
                             *((f'{agent} {name}', other[k]) for name, other in also[agent])):
                print(f'| {label} | ' + ' | '.join(
                    f'{c[n]:.3f}' if n in c else '-' for n in args.at) + ' |')
            for n in args.at:
                if n in mine[k] and n in blind[k]:
                    diffs[n][k][agent] = mine[k][n] - blind[k][n]
        print()
    print_differences(part.name, diffs)
    evals = sorted((part / 'eval').glob('*.json')) if (part / 'eval').exists() else []
    if evals:
        print('\nHeld-out (test set), each actor against the blind grid\'s validation-best '
              'actor of the same seed on the same episodes (exact McNemar):\n')
        print('| actor | episodes | success | blind grid, same seed | difference | p |')
        print('|---|---|---|---|---|---|')
    for f in evals:
        d = json.loads(f.read_text())
        agent = d['name'].removesuffix('_final').removesuffix('_best')
        blind = BLIND / 'eval' / f'{blind_label(agent)}.json'
        if not blind.exists():
            continue
        a = success_of(d)
        b = success_of(json.loads(blind.read_text()))[:len(a)]
        t = mcnemar(a, b)
        print(f"| {d['name']} | {len(a)} | {sum(a) / len(a):.3f} | {sum(b) / len(b):.3f} | "
              f"{t['difference']:+.3f} | {t['p']:.3g} |".replace('| 0 |', '| < 1e-300 |'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
