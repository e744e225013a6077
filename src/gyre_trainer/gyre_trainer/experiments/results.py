"""An experiment's results: per agent kind the held-out statistics over seeds, the paper's
training metric and learning speed; the paired comparisons the claims rest on; the claims
judged (experiments.claims). collect_results reads the stages' records and logs and writes
results.json; nothing here trains or evaluates."""
from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import Any, Sequence

import numpy as np

from gyre_trainer.experiments import stats
from gyre_trainer.experiments.budgets import (BASELINES, CONTROLLERS, READ_AT, TEST_SET,
                                              THRESHOLDS, group_of)
from gyre_trainer.experiments.claims import judge_claims
from gyre_trainer.jsonl import read_records
from gyre_trainer.labels import AgentSpec


def write_json(path: pathlib.Path, data: Any) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(data, indent=2) + '\n')
    os.replace(tmp, path)


def read_json(path: pathlib.Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def success_of(record: dict) -> np.ndarray:
    """Per-episode successes of an eval or baseline record."""
    return np.frombuffer(record['success_bits'].encode(), np.uint8) == ord('1')


def learning_curves(agent_dir: pathlib.Path) -> tuple[dict[int, float], dict[int, float]]:
    """An agent folder's validation success and the paper's metric (the training moving
    average of 200 episodes), each by training-episode count, from evals.jsonl and
    metrics.jsonl."""
    val = {e['train_episodes']: e['success_rate'] for e in read_records(agent_dir / 'evals.jsonl')}
    ma = {m['episode'] + 1: m['success_ma200'] for m in read_records(agent_dir / 'metrics.jsonl')}
    return val, ma


def collect_results(exp) -> dict:
    """results.json: per agent group the held-out statistics over seeds, the paper's
    training metric, learning speed; the comparisons the claims rest on; baselines."""
    evals = {a.label: read_json(exp.out / 'eval' / f'{a.label}.json') for a in exp.agents}
    groups: dict[str, list[AgentSpec]] = {}
    for a in exp.agents:
        groups.setdefault(group_of(a), []).append(a)
    rows = {g: group_row(exp, g, members, evals) for g, members in groups.items()}
    baselines = {n: read_json(exp.out / 'baselines' / f'{n}.json') for n in BASELINES}
    other = {n: read_json(exp.out / 'baselines' / f'{n}@{exp.other}.json')
             for n in BASELINES} if exp.has_params else None
    comparisons = pair_comparisons(groups, evals, rows, baselines)
    robust = {p.stem: json.loads(p.read_text())
              for p in sorted((exp.out / 'robustness').glob('*.json'))}
    strip = (lambda r: {k: v for k, v in r.items() if k != 'success_bits'})
    b = exp.budget
    results = {
        'grid': exp.grid, 'budget': b.name, 'preset': exp.preset,
        'test_set': {'name': TEST_SET, 'episodes': b.eval_episodes},
        'validation': ({'name': 'validation', 'episodes': b.validation_episodes,
                        'every': b.eval_every} if b.eval_every else None),
        'actor': b.actor, 'equivalence_margin': stats.EQUIVALENCE_MARGIN,
        'agents': list(rows.values()), 'per_agent': {k: strip(v) for k, v in evals.items()},
        'comparisons': comparisons,
        'baselines': {k: strip(v) for k, v in baselines.items()},
        'flow': exp.flow_record,
        'other_preset': ({'preset': exp.other,
                          'baselines': {k: strip(v) for k, v in other.items()}}
                         if other is not None else None),
        'robustness': robust, 'budget_spec': dataclasses.asdict(b),
        'stage_wall_s': exp.timings, 'command': exp.command,
        'train_from': str(exp.train_from) if exp.train_from else None,
        'train_command': (read_json(exp.run_dir(exp.agents[0]) / 'run.json')
                          or {}).get('command'),
        'ray_groups': ({g: [a.label for a in m] for g, m in exp.groups.items()}
                       if exp.groups is not None else None),
    }
    results['claims'] = judge_claims(results)
    write_json(exp.out / 'results.json', results)
    return results


def group_row(exp, group: str, members: Sequence[AgentSpec], evals: dict) -> dict:
    spec = members[0].spec
    seeds = [a.seed for a in members]
    ev = [evals[a.label] for a in members]
    per_seed_cost = {k: [float(e[f'mean_{k}']) for e in ev]
                     for k in ('distance_cost', 'control_cost', 'return')}
    metrics = [read_records(exp.agent_dir(a) / 'metrics.jsonl') for a in members]
    valid = [read_records(exp.agent_dir(a) / 'evals.jsonl') for a in members]
    trained = [len(m) for m in metrics]
    ma200: dict[str, dict] = {}
    for at in [*READ_AT, 'end']:
        e = min(trained) if at == 'end' else at
        if e == 0 or e > min(trained):
            continue
        vals = [float(m[e - 1]['success_ma200']) for m in metrics]
        ma200[str(at)] = {'episode': e, 'per_seed': vals,
                          'mean': stats.t_interval(vals).to_dict()}
    learning = {}
    if all(valid):
        for th in THRESHOLDS:
            reach = [stats.episodes_to_reach(v, th) for v in valid]
            learning[str(th)] = {'per_seed': reach, 'censored_at': trained,
                                 'mean': (stats.t_interval(reach).to_dict()
                                          if None not in reach else None)}
    return {'group': group, 'kind': spec.kind, 'memory': spec.memory,
            'with_params': spec.with_params, 'seeds': seeds,
            'labels': [a.label for a in members], 'trained_episodes': trained,
            'actor_episodes': [e.get('actor_episodes') for e in ev],
            'heldout': stats.seed_summary(seeds, [success_of(e) for e in ev]),
            **{k: {'per_seed': v, 'mean': stats.t_interval(v).to_dict()}
               for k, v in per_seed_cost.items()},
            'training_ma200': ma200, 'learning': learning}


def pair_comparisons(groups: dict[str, list[AgentSpec]], evals: dict, rows: dict,
                baselines: dict) -> dict:
    """Every pair of groups of the same kind family that a claim can ask about: all pairs
    of blind M = 10 kinds, each kind blind against with params, the memory sweep against
    M = 10; success (paired on episodes), costs and learning speed."""
    main = [g for g, m in groups.items() if not m[0].spec.with_params and
            (not m[0].spec.is_history or m[0].spec.memory == 10)]
    pairs = [(a, b) for i, a in enumerate(main) for b in main[i + 1:]]
    for g, m in groups.items():
        s = m[0].spec
        if s.with_params:
            blind = group_of(AgentSpec(dataclasses.replace(s, with_params=False), 0))
            if blind in groups:
                pairs.append((g, blind))
        elif s.is_history and s.memory != 10:
            ten = group_of(AgentSpec(dataclasses.replace(s, memory=10), 0))
            if ten in groups:
                pairs.append((ten, g))
    out = {}
    for a, b in pairs:
        ma, mb = groups[a], groups[b]
        sa, sb = [x.seed for x in ma], [x.seed for x in mb]
        entry = {'a': a, 'b': b, 'success': stats.compare(
            sa, [success_of(evals[x.label]) for x in ma],
            sb, [success_of(evals[x.label]) for x in mb])}
        for k in ('distance_cost', 'control_cost'):
            entry[k] = stats.difference_of_means(sa, rows[a][k]['per_seed'],
                                                 sb, rows[b][k]['per_seed']).to_dict()
        for th, la in rows[a]['learning'].items():
            lb = rows[b]['learning'].get(th)
            if lb is not None:
                entry[f'episodes_to_{th}'] = stats.episodes_difference(
                    sa, la['per_seed'], la['censored_at'],
                    sb, lb['per_seed'], lb['censored_at'])
        out[f'{a} vs {b}'] = entry
    for g, m in groups.items():  # every group against the two classical baselines
        for name in CONTROLLERS:
            if baselines.get(name):
                succ = success_of(baselines[name])
                out[f'{g} vs {name}'] = {'a': g, 'b': name, 'success': stats.compare(
                    [x.seed for x in m], [success_of(evals[x.label]) for x in m],
                    [x.seed for x in m], [succ] * len(m))}
    return out
