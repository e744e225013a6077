"""Verdicts on the paper's parameter and memory claims at a training-episode count: a study's
agents (results/paper-params, results/paper-memory) against the blind grid's agents of the same
seeds (results/paper-blind/train), both read on their validation curves and on the paper's
metric (training moving average of 200 episodes) at the same episode count; differences paired
by seed with a t interval over the seed pairs, judged by experiments.claims under the report's
rules. Held-out (test set) successes of the study's validation-best actors over seeds beside.

    python scripts/study_verdicts.py results/paper-params [--at 2000] [--json FILE]

STUDY holds one folder per agent (evals.jsonl, metrics.jsonl; named by its label, such as
velocity_params_s1 or velocity_history_m5_s10) and eval/<label>_best.json for held-out.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys
from typing import NamedTuple

from gyre_trainer.experiments import stats
from gyre_trainer.experiments.claims import (CLAIMS, LABELS, NOT_JUDGED, at_episodes, combine,
                                             display, estimate_text, judge_claims, metric_text)
from gyre_trainer.experiments.results import learning_curves, success_of
from gyre_trainer.labels import SEEDED_LABEL, kind_label

REPO = pathlib.Path(__file__).resolve().parents[1]
BLIND = REPO / 'results' / 'paper-blind' / 'train'
GROUP = re.compile(r'^(?P<kind>[a-z_]+?)(?:_m(?P<memory>\d+))?(?P<params>_params)?$')
METRICS = ('validation', 'training_ma200')
LESS_SENSITIVE = (('velocity_history', 'velocity'), ('vorticity_history', 'vorticity'))
"""The paper: 'agents with memory are less sensitive to the presence of mu'."""


class Group(NamedTuple):
    kind: str
    memory: int
    with_params: bool

    @property
    def name(self) -> str:
        return kind_label(self.kind, self.memory, self.with_params)

    def row(self) -> dict:
        return {'group': self.name, 'kind': self.kind, 'memory': self.memory,
                'with_params': self.with_params}


def parse_group(name: str) -> Group | None:
    m = GROUP.match(name)
    if not m or m['kind'] not in LABELS:
        return None
    history = m['kind'].endswith('_history')
    if history != (m['memory'] is not None):
        return None
    return Group(m['kind'], int(m['memory'] or 1), bool(m['params']))


def read_agents(folder: pathlib.Path, episodes: int) -> dict[Group, dict[int, dict[str, float]]]:
    """Per group, per seed: the validation success and training moving average at
    `episodes` (an agent that did not train that far is left out)."""
    out: dict[Group, dict[int, dict[str, float]]] = {}
    for d in sorted(folder.iterdir()):
        m = SEEDED_LABEL.match(d.name)
        group = parse_group(m['group']) if m else None
        if group is None or not (d / 'evals.jsonl').exists():
            continue
        val, ma = learning_curves(d)
        if episodes not in val or episodes not in ma:
            print(f'{d.name}: not trained to {episodes} episodes (validation at '
                  f'{max(val, default=0)}, {max(ma, default=0)} training episodes): left out',
                  file=sys.stderr)
            continue
        out.setdefault(group, {})[int(m['seed'])] = {
            'validation': float(val[episodes]), 'training_ma200': float(ma[episodes])}
    return out


def counterpart(g: Group) -> Group:
    """The blind grid's group a study group is compared with: the same kind without
    parameters at M = 10."""
    return Group(g.kind, 10 if g.kind.endswith('_history') else 1, False)


def paired(a: dict[int, dict], b: dict[int, dict], metric: str) -> dict:
    seeds = sorted(set(a) & set(b))
    est = stats.difference_of_means(seeds, [a[s][metric] for s in seeds],
                                    seeds, [b[s][metric] for s in seeds])
    return {**est.to_dict(), 'per_seed': {s: a[s][metric] - b[s][metric] for s in seeds}}


def study_group(name: str) -> bool:
    """A group the studies train, not the blind grid: with parameters or M other than 10."""
    g = parse_group(name)
    return g.with_params or g.memory not in (1, 10)


def verdicts(study: pathlib.Path, episodes: int) -> dict:
    mine, blind = read_agents(study, episodes), read_agents(BLIND, episodes)
    if not mine:
        raise ValueError(f'{study}: no agent folder trained to {episodes} episodes')
    groups = {**blind, **mine}
    comparisons = {}
    for g in mine:
        ref = counterpart(g)
        if ref == g or ref not in blind:
            continue
        # memory: M = 10 is A (the claim reads "M = 10 beats M"); parameters: with is A
        a, b = (ref, g) if not g.with_params else (g, ref)
        comparisons[f'{a.name} vs {b.name}'] = {
            'a': a.name, 'b': b.name,
            **{f'{m}@{episodes}': paired(groups[a], groups[b], m) for m in METRICS}}
    results = {'agents': [g.row() for g in groups], 'comparisons': comparisons,
               'equivalence_margin': stats.EQUIVALENCE_MARGIN}
    mentioned = {c['a'] for c in comparisons.values()} | {c['b'] for c in comparisons.values()}
    studied = [c for c in CLAIMS if any(study_group(t.a) or study_group(t.b) for t in c.tests)]
    chosen = [c for c in studied if all(t.a in mentioned and t.b in mentioned for t in c.tests)]
    waiting = {c.text: sorted({g for t in c.tests for g in (t.a, t.b) if g not in mentioned})
               for c in studied if c not in chosen
               and any(g in mentioned and study_group(g) for t in c.tests for g in (t.a, t.b))}
    claims = {m: judge_claims(results, tuple(at_episodes(c, m, episodes) for c in chosen))
              + less_sensitive(comparisons, f'{m}@{episodes}') for m in METRICS}
    for m in METRICS:
        for c in claims[m]:
            require_seeds(c, comparisons)
    return {'study': study.name, 'episodes': episodes, 'comparisons': comparisons,
            'claims': claims, 'waiting': waiting, 'heldout': heldout(study, list(mine))}


def seed_differences(test: dict, comparisons: dict) -> list[float]:
    """The per-seed differences a judged test rests on."""
    if 'per_seed' in test:
        return test['per_seed']
    for key in (f'{test["a"]} vs {test["b"]}', f'{test["b"]} vs {test["a"]}'):
        if key in comparisons:
            return list(comparisons[key][test['metric']]['per_seed'].values())
    return []


def require_seeds(claim: dict, comparisons: dict) -> None:
    """Tests on fewer than stats.MIN_SEEDS seed pairs are not judged; a test whose seed pairs all
    differ by the same amount says so (its t interval has no width)."""
    for t in claim['tests']:
        diffs = seed_differences(t, comparisons)
        if t['verdict'] != NOT_JUDGED and len(diffs) < stats.MIN_SEEDS:
            t['verdict'] = NOT_JUDGED
            t['evidence'] += f'; {len(diffs)} seed pairs, judged from {stats.MIN_SEEDS}'
        elif len(diffs) > 1 and len(set(diffs)) == 1:
            t['evidence'] += '; every seed pair differs by the same amount: no spread'
    claim['verdict'] = combine([t['verdict'] for t in claim['tests']])


def less_sensitive(comparisons: dict, metric: str) -> list[dict]:
    """'Agents with memory are less sensitive to the parameters': per seed, the memory
    agent's effect of parameters (with minus without) above its memoryless kind's."""
    tests = []
    for hist, plain in LESS_SENSITIVE:
        h = comparisons.get(f'{kind_label(hist, 10, True)} vs {kind_label(hist, 10, False)}')
        p = comparisons.get(f'{plain}_params vs {plain}')
        if h is None or p is None:
            continue
        eh, ep = h[metric]['per_seed'], p[metric]['per_seed']
        seeds = sorted(set(eh) & set(ep))
        d = stats.difference_of_means(seeds, [eh[s] for s in seeds],
                                      seeds, [ep[s] for s in seeds]).to_dict()
        tests.append({'test': 'beats', 'a': h['a'], 'b': p['a'], 'metric': metric,
                      'per_seed': [eh[s] - ep[s] for s in seeds],
                      'verdict': stats.superiority(d),
                      'evidence': f'effect of parameters on {metric_text(metric)}, '
                                  f'{LABELS[hist]} minus {LABELS[plain]}: '
                                  f'{estimate_text(d)} ({d["method"]})'})
    if not tests:
        return []
    return [{'claim': 'Agents with memory are less sensitive to the parameters (the effect of '
                      'parameters on velocity history and vorticity history smaller than on '
                      'velocity and vorticity)',
             'verdict': combine([t['verdict'] for t in tests]), 'tests': tests}]


def heldout(study: pathlib.Path, groups: list[Group]) -> dict:
    """Held-out success of each group's validation-best actors over its seeds."""
    out = {}
    for g in groups:
        by_seed = {int(SEEDED_LABEL.match(f.name.removesuffix('_best.json'))['seed']): f
                   for f in (study / 'eval').glob(f'{g.name}_s*_best.json')}
        seeds = sorted(by_seed)
        files = [by_seed[s] for s in seeds]
        if files:
            out[g.name] = stats.seed_summary(
                seeds, [success_of(json.loads(f.read_text())) for f in files])
    return out


def markdown(v: dict) -> list[str]:
    n = v['episodes']
    lines = [f'Differences at {n:,} training episodes, paired by seed (A - B):', '',
             '| A - B | metric | per seed | mean [95% t over seeds] |',
             '|---|---|---|---|']
    for key, c in v['comparisons'].items():
        for m in METRICS:
            d = c[f'{m}@{n}']
            per = ', '.join(f's{s} {x:+.3f}' for s, x in d['per_seed'].items())
            lines.append(f'| {key} | {m} | {per} | {estimate_text(d)} |')
    for m in METRICS:
        lines += ['', f'Claims on {metric_text(f"{m}@{n}")}:', '']
        for c in v['claims'][m]:
            lines.append(f'- "{c["claim"]}": **{c["verdict"]}**')
            lines += [f'  - {t["evidence"]}: {t["verdict"]}' for t in c['tests']]
        lines += [f'- "{claim}": not judged, no agent of {", ".join(groups)} at {n:,}'
                  for claim, groups in v['waiting'].items()]
    if v['heldout']:
        lines += ['', 'Held-out success of the validation-best actors (test set, mean over '
                      'seeds [95% t]):', '']
        for g, s in v['heldout'].items():
            seeds = ', '.join(f's{p["seed"]} {p["success"]:.3f}' for p in s['per_seed'])
            lines.append(f'- {display(parse_group(g).row())}: '
                         f'{estimate_text(s["mean"])} ({seeds})')
    return lines


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('study', type=pathlib.Path, help='a folder of agent folders')
    p.add_argument('--at', type=int, default=2000, metavar='EPISODES')
    p.add_argument('--json', type=pathlib.Path, help='also write the verdicts here')
    args = p.parse_args()
    if not args.study.is_dir():
        p.error(f'{args.study}: not a folder')
    try:
        v = verdicts(args.study, args.at)
    except ValueError as e:
        p.error(str(e))
    print('\n'.join(markdown(v)))
    if args.json:
        args.json.write_text(json.dumps(v, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
