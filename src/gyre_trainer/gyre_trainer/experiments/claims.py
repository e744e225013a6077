"""The paper's claims (and ours) as a data table, and the one function that judges them.

A claim is a sentence and the pairwise tests it rests on: `beats` (A has the higher held-out
success, or the lower cost or number of episodes) judged by stats.superiority, `equivalent`
(success within the equivalence margin) by stats.equivalence. A claim of several tests is
confirmed when all are, contradicted when one is, else not resolved; a test whose agents are
not in the grid is not judged. The comparisons come from results.json (experiments.results).
"""
from __future__ import annotations

import dataclasses
import math

from gyre_trainer.experiments import stats

NOT_JUDGED = 'not judged'
LABELS = {'naive': 'naive', 'velocity': 'velocity', 'vorticity': 'vorticity',
          'velocity_history': 'velocity history', 'vorticity_history': 'vorticity history'}
METRIC_TEXT = {'success': 'held-out success', 'control_cost': 'control cost',
               'distance_cost': 'distance cost', 'episodes_to_0.5': 'episodes to 0.5 validation',
               'episodes_to_0.7': 'episodes to 0.7 validation',
               'validation': 'validation success',
               'training_ma200': "the paper's metric (training moving average of 200)"}
HIGHER_IS_BETTER = ('success', 'validation', 'training_ma200')
"""Metrics where A beats B by a higher value (costs and episode counts: by a lower one)."""


def group_name(kind: str, memory: int | None = None, params: bool = False) -> str:
    """The group label of an agent kind (labels.spec_label; history kinds at M = 10 unless
    memory is given)."""
    from gyre_trainer.labels import kind_label  # noqa: PLC0415
    memory = memory or (10 if kind.endswith('_history') else 1)
    return kind_label(kind, memory, params)


@dataclasses.dataclass(frozen=True)
class Test:
    test: str
    """'beats' or 'equivalent'."""
    a: str
    """Group label of agent kind A."""
    b: str
    metric: str
    """success, control_cost, distance_cost, episodes_to_0.5 or episodes_to_0.7 (held-out or
    over the whole training), or validation@N / training_ma200@N (a curve at N episodes)."""


@dataclasses.dataclass(frozen=True)
class Claim:
    text: str
    tests: tuple[Test, ...]


def _claims() -> tuple[Claim, ...]:
    g = group_name
    vh, zh, v, z, n = (g('velocity_history'), g('vorticity_history'), g('velocity'),
                       g('vorticity'), g('naive'))
    blind = (vh, zh, v, z, n)

    def beats(a, b, metric='success'):
        return Test('beats', a, b, metric)

    def equivalent(a, b):
        return Test('equivalent', a, b, 'success')

    return (
        Claim('Velocity history beats every other blind agent (paper: 0.71 against 0.49-0.60)',
              tuple(beats(vh, o) for o in blind if o != vh)),
        Claim('Memory helps velocity sensing: velocity history beats velocity (0.71 vs 0.60)',
              (beats(vh, v),)),
        Claim('Memory gives vorticity sensing no edge: vorticity history and vorticity are '
              'equivalent (0.60 vs 0.58)', (equivalent(zh, z),)),
        Claim('Vorticity and velocity agents succeed comparably (0.58 vs 0.60)',
              (equivalent(z, v),)),
        Claim('The naive agent is the worst blind agent (0.49)',
              tuple(beats(o, n) for o in blind if o != n)),
        Claim('Sensing the flow beats the naive agent: velocity history beats naive',
              (beats(vh, n),)),
        Claim('Velocity sensing is more energy-efficient: lower control cost than vorticity '
              'sensing (velocity vs vorticity, velocity history vs vorticity history)',
              (beats(v, z, 'control_cost'), beats(vh, zh, 'control_cost'))),
        Claim('Vorticity sensing gets closer to the target: lower distance cost than velocity '
              'sensing (vorticity vs velocity, vorticity history vs velocity history)',
              (beats(z, v, 'distance_cost'), beats(zh, vh, 'distance_cost'))),
        Claim('Global parameters leave the naive agent unaffected (0.49 both)',
              (equivalent(g('naive', params=True), n),)),
        Claim("Global parameters decrease the velocity agent's success (0.60 -> 0.49)",
              (beats(v, g('velocity', params=True)),)),
        Claim("Global parameters decrease the vorticity agent's success (0.58 -> 0.54)",
              (beats(z, g('vorticity', params=True)),)),
        Claim("Global parameters decrease the history agents' success",
              (beats(vh, g('velocity_history', params=True)),
               beats(zh, g('vorticity_history', params=True)))),
        Claim('M = 10 is the best memory of velocity history (against M = 5 and 15)',
              (beats(vh, g('velocity_history', 5)), beats(vh, g('velocity_history', 15)))),
        Claim('M = 10 is the best memory of vorticity history (against M = 5 and 15)',
              (beats(zh, g('vorticity_history', 5)), beats(zh, g('vorticity_history', 15)))),
        Claim('Vorticity learns faster than velocity (fewer episodes to 0.5 validation success)',
              (beats(z, v, 'episodes_to_0.5'),)),
        Claim('Ours: vorticity history learns faster than velocity history (episodes to 0.5 '
              'and 0.7 validation success)',
              (beats(zh, vh, 'episodes_to_0.5'), beats(zh, vh, 'episodes_to_0.7'))),
        Claim('Velocity history learns fastest (paper: peak after about 3,000 episodes): fewer '
              'episodes to 0.7 validation success than every other blind agent',
              tuple(beats(vh, o, 'episodes_to_0.7') for o in blind if o != vh)),
    )


CLAIMS = _claims()
"""The claims every grid report judges, in the report's order."""


def metric_text(metric: str) -> str:
    """What a test's metric is, in words ('validation@2000': validation success at 2,000
    training episodes)."""
    name, _, at = metric.partition('@')
    return METRIC_TEXT[name] + (f' at {int(at):,} training episodes' if at else '')


def at_episodes(claim: Claim, metric: str, episodes: int) -> Claim:
    """The claim with its success tests read on a training curve (validation or
    training_ma200) at a number of training episodes instead of held-out."""
    if metric not in ('validation', 'training_ma200'):
        raise ValueError(f'at_episodes reads validation or training_ma200, got {metric!r}')
    return dataclasses.replace(claim, tests=tuple(
        dataclasses.replace(t, metric=f'{metric}@{episodes}') if t.metric == 'success' else t
        for t in claim.tests))


# ----------------------------------------------------------------------------- judging
def display(row: dict) -> str:
    mem = f' M={row["memory"]}' if 'history' in row['kind'] else ''
    return f'{LABELS[row["kind"]]}{mem}{" + params" if row["with_params"] else ""}'


def difference(results: dict, a: str, b: str, metric: str) -> dict | None:
    """Estimate dict of metric(A) - metric(B) from the comparisons, either orientation."""
    cmp = results['comparisons']
    if f'{a} vs {b}' in cmp:
        entry = cmp[f'{a} vs {b}']
        return entry['success']['difference'] if metric == 'success' else entry.get(metric)
    if f'{b} vs {a}' in cmp:
        entry = cmp[f'{b} vs {a}']
        d = entry['success']['difference'] if metric == 'success' else entry.get(metric)
        if d is None:
            return None
        if d.get('censored'):
            return {**d, 'mean': None if d['mean'] is None else -d['mean'],
                    'bound': {'at most': 'at least', 'at least': 'at most'}.get(d['bound']),
                    'never_reached_a': d['never_reached_b'],
                    'never_reached_b': d['never_reached_a'],
                    'budget_a': d['budget_b'], 'budget_b': d['budget_a']}
        return {**d, 'mean': -d['mean'], 'lo': -d['hi'], 'hi': -d['lo']}
    return None


def _censored_evidence(d: dict, a: str, b: str, metric: str) -> str:
    """What a censored learning-speed difference says: who never reached the level, and the
    one-sided bound on the difference where there is one."""
    level = metric.removeprefix('episodes_to_')
    never = [f'{name} seeds {", ".join(map(str, d[f"never_reached_{x}"]))} never reached '
             f'{level} in {d[f"budget_{x}"]:,} episodes'
             for x, name in (('a', a), ('b', b)) if d[f'never_reached_{x}']]
    bound = (f'{a} - {b}: {metric_text(metric)} {d["bound"]} {d["mean"]:+,.0f} (a censored '
             f'seed counted at its budget; a bound, not an interval)'
             if d['bound'] else f'{a} - {b}: no bound (censored on both sides)')
    return f'{bound}; {"; ".join(never)}'


def number_text(x: float, digits: int) -> str:
    """x with `digits` decimals, never '-0.000'."""
    if digits:
        return f'{x + 0.0:.{digits}f}'.replace('-0.' + '0' * digits, '0.' + '0' * digits)
    return f'{x + 0.0:.0f}'.replace('-0', '0')


def estimate_text(d: dict | None, digits: int = 3) -> str:
    """'mean [lo, hi]' of an estimate dict (one seed: no interval)."""
    if d is None:
        return ''
    if not math.isfinite(d['lo']):
        return f'{number_text(d["mean"], digits)} (one seed: no interval)'
    return (f'{number_text(d["mean"], digits)} [{number_text(d["lo"], digits)}, '
            f'{number_text(d["hi"], digits)}]')


def judge_test(results: dict, t: Test) -> tuple[str, str]:
    """(verdict, evidence) of one pairwise test."""
    rows = {r['group']: r for r in results['agents']}
    absent = [x for x in (t.a, t.b) if x not in rows]
    if absent:
        return NOT_JUDGED, f'{" and ".join(absent)} not in this grid'
    d = difference(results, t.a, t.b, t.metric)
    if d is None:
        why = 'no validation curve' if t.metric.startswith('episodes') else 'no comparison'
        return NOT_JUDGED, f'{display(rows[t.a])} vs {display(rows[t.b])}: {why}'
    if d.get('censored'):
        return stats.UNRESOLVED, _censored_evidence(d, display(rows[t.a]), display(rows[t.b]),
                                                     t.metric)
    name = t.metric.partition('@')[0]
    if t.test == 'beats':
        verdict = stats.superiority(d, higher_is_better=name in HIGHER_IS_BETTER)
    else:
        verdict = stats.equivalence(d, results.get('equivalence_margin',
                                                   stats.EQUIVALENCE_MARGIN))
    digits = 3 if name in HIGHER_IS_BETTER else 1 if name.endswith('_cost') else 0
    return verdict, (f'{display(rows[t.a])} - {display(rows[t.b])}: {metric_text(t.metric)} '
                     f'{estimate_text(d, digits)} ({d["method"]})')


def combine(verdicts: list[str]) -> str:
    """All parts confirmed: confirmed; any contradicted: contradicted; else not resolved
    (not judged when no part could be judged)."""
    judged = [v for v in verdicts if v != NOT_JUDGED]
    if not judged:
        return NOT_JUDGED
    if stats.CONTRADICTED in judged:
        return stats.CONTRADICTED
    if len(judged) == len(verdicts) and all(v == stats.CONFIRMED for v in judged):
        return stats.CONFIRMED
    return stats.UNRESOLVED


def judge_claims(results: dict, claims: tuple[Claim, ...] = CLAIMS) -> list[dict]:
    """Every claim of the table judged from the results' comparisons."""
    out = []
    for claim in claims:
        parts = [judge_test(results, t) for t in claim.tests]
        out.append({'claim': claim.text, 'verdict': combine([v for v, _ in parts]),
                    'tests': [{'test': t.test, 'a': t.a, 'b': t.b, 'metric': t.metric,
                               'verdict': v, 'evidence': ev}
                              for t, (v, ev) in zip(claim.tests, parts)]})
    return out


def claims_markdown(results: dict) -> list[str]:
    lines = []
    for c in results['claims']:
        lines.append(f'- "{c["claim"]}": **{c["verdict"]}**')
        for t in c['tests']:
            lines.append(f'  - {t["evidence"]}: {t["verdict"]}')
    return lines
