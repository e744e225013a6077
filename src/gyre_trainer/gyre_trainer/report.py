"""Tables, figures and the markdown report of an experiment grid (gyre_trainer.experiment)."""
from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from gyre_agent.policy import Policy
from gyre_trainer import plots
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiment import PAPER_SUCCESS

LABELS = {'naive': 'naive', 'velocity': 'velocity', 'vorticity': 'vorticity',
          'velocity_history': 'velocity history', 'vorticity_history': 'vorticity history'}


def _name(row: dict) -> str:
    mem = f' M={row["memory"]}' if 'history' in row['kind'] else ''
    return f'{LABELS[row["kind"]]}{mem}{" + params" if row["with_params"] else ""}'


def results_table(results: dict) -> str:
    """Markdown: agents (mean over seeds, per-seed values) beside the paper and baselines."""
    head = ('| policy | held-out success | 95% CI (pooled) | per seed | paper | return | '
            'distance cost | control cost |\n|---|---|---|---|---|---|---|---|')
    lines = [head]
    for r in sorted(results['agents'], key=lambda r: (r['with_params'], r['kind'], r['memory'])):
        lo, hi = r['success_ci95']
        paper = f'{r["paper_success"]:.2f}' if r['paper_success'] is not None else ''
        seeds = ', '.join(f'{s:.3f}' for s in r['per_seed_success'])
        lines.append(f'| {_name(r)} | {r["success_rate"]:.3f} | [{lo:.3f}, {hi:.3f}] | {seeds} '
                     f'| {paper} | {r["mean_return"]:.1f} | {r["mean_distance_cost"]:.1f} | '
                     f'{r["mean_control_cost"]:.1f} |')
    for name, s in results['baselines'].items():
        lo, hi = s['success_ci95']
        lines.append(f'| baseline: {name} ({s["episodes"]} episodes) | {s["success_rate"]:.3f} '
                     f'| [{lo:.3f}, {hi:.3f}] | | | {s["mean_return"]:.1f} | '
                     f'{s["mean_distance_cost"]:.1f} | {s["mean_control_cost"]:.1f} |')
    return '\n'.join(lines) + '\n'


def _row(results: dict, kind: str, memory: int | None = None, params: bool = False):
    for r in results['agents']:
        if r['kind'] == kind and r['with_params'] == params and \
                (memory is None or r['memory'] == memory):
            return r
    return None


def _versus(a: dict, b: dict) -> str:
    """'higher', 'lower' or 'not separated': a's pooled 95% interval against b's."""
    if a['success_ci95'][0] > b['success_ci95'][1]:
        return 'higher'
    if a['success_ci95'][1] < b['success_ci95'][0]:
        return 'lower'
    return 'not separated'


def judge_claim(text: str, a: dict, b: dict, want: str) -> str:
    """One paper claim 'a is `want` than b' (want: higher | not higher), judged on the
    intervals: confirmed, contradicted, or not resolved when they overlap."""
    rel = _versus(a, b)
    if want == 'higher':
        verdict = {'higher': 'confirmed', 'lower': 'contradicted'}.get(rel, 'not resolved')
    else:
        verdict = 'contradicted' if rel == 'higher' else 'confirmed'
    seeds = (lambda r: ', '.join(f'{x:.3f}' for x in r['per_seed_success']))
    return (f'- "{text}": **{verdict}** ({_name(a)} {a["success_rate"]:.3f} '
            f'[{a["success_ci95"][0]:.3f}, {a["success_ci95"][1]:.3f}], seeds {seeds(a)}; '
            f'{_name(b)} {b["success_rate"]:.3f} [{b["success_ci95"][0]:.3f}, '
            f'{b["success_ci95"][1]:.3f}], seeds {seeds(b)}; intervals {rel}).')


def findings(results: dict) -> list[str]:
    """The paper's claims, each checked against our numbers: a claim that one agent beats
    another is confirmed only where the pooled 95% intervals separate."""
    out = []
    blind = [r for r in results['agents'] if not r['with_params'] and
             ('history' not in r['kind'] or r['memory'] == 10)]
    vh = _row(results, 'velocity_history', 10)
    for r in sorted(blind, key=lambda r: -r['success_rate']):
        if r is not vh:
            out.append(judge_claim('Velocity history beats every other blind agent', vh, r,
                              'higher'))
            break  # against the strongest rival
    v = _row(results, 'velocity', 1)
    out.append(judge_claim('Memory helps with velocity sensing', vh, v, 'higher'))
    zh, z = _row(results, 'vorticity_history', 10), _row(results, 'vorticity', 1)
    out.append(judge_claim('Memory does not help much with vorticity sensing (0.60 vs 0.58)',
                           zh, z, 'not higher'))
    n = _row(results, 'naive', 1)
    out.append(judge_claim('Sensing the flow beats the naive agent (velocity history)', vh, n,
                      'higher'))
    for kind in ('naive', 'velocity', 'vorticity'):
        b, p = _row(results, kind, None, False), _row(results, kind, None, True)
        if b and p:
            out.append(judge_claim(f'Global parameters do not help {LABELS[kind]}', p, b,
                              'not higher'))
    base = results['baselines']
    oracle = base['oracle']['success_rate']
    out.append(f'- Gap to the oracle (sampling MPC with the flow model and the episode\'s '
               f'parameters): {oracle - vh["success_rate"]:+.3f} for velocity history '
               f'(oracle {oracle:.3f}); straight steering {base["straight"]["success_rate"]:.3f}'
               f', flow compensation {base["flow_compensating"]["success_rate"]:.3f}.')
    best_paper = max(PAPER_SUCCESS.values())
    presets = [(results['preset'], base)]
    other = results.get('other_preset')
    if other:
        presets.append((other['preset'], other['baselines']))
    for name, bl in presets:
        o = bl['oracle']
        verdict = 'can' if o['success_ci95'][1] >= best_paper else 'cannot'
        out.append(f'- Preset `{name}`: the oracle reaches {o["success_rate"]:.3f} '
                   f'[{o["success_ci95"][0]:.3f}, {o["success_ci95"][1]:.3f}] '
                   f'({o["episodes"]} episodes; straight {bl["straight"]["success_rate"]:.3f}, '
                   f'flow compensation {bl["flow_compensating"]["success_rate"]:.3f}). The '
                   f'paper\'s best agent reached {best_paper:.2f}, so this preset {verdict} be '
                   'the one behind its numbers: a blind agent cannot beat a controller that '
                   'knows the whole flow by a wide margin.')
    spec = results.get('budget_spec')
    if spec and spec['episodes'] < 8000:
        out.append(f'- Budget: {spec["episodes"]} training episodes per agent (the paper: 8000), '
                   f'UTD {spec["utd"]:g}: every agent is far from converged, so these verdicts '
                   'are about early learning (which agent learns first), not about converged '
                   'agents; a claim contradicted here is not refuted for the paper budget.')
    return out


def _pyplot():
    return plots._pyplot()


def plot_bars(out: pathlib.Path, results: dict) -> None:
    """Blind vs with params, per kind (mean over seeds, per-seed dots)."""
    plt = _pyplot()
    kinds = [k for k in LABELS if _row(results, k, 10 if 'history' in k else 1)]
    fig, ax = plt.subplots(figsize=(10, 5), dpi=plots.DPI)
    for j, params in enumerate((False, True)):
        for i, k in enumerate(kinds):
            r = _row(results, k, 10 if 'history' in k else 1, params)
            if r is None:
                continue
            x = i + (j - 0.5) * 0.38
            ax.bar(x, r['success_rate'], 0.36, color=('tab:blue', 'tab:orange')[j],
                   label=('blind', 'with params')[j] if i == 0 else None)
            ax.plot([x] * len(r['per_seed_success']), r['per_seed_success'], 'k.', ms=5)
            if r['paper_success'] is not None:
                ax.plot([x - 0.18, x + 0.18], [r['paper_success']] * 2, 'r-', lw=2,
                        label='paper' if i == 0 and j == 0 else None)
    for name, c in (('oracle', 'green'), ('flow_compensating', 'grey')):
        ax.axhline(results['baselines'][name]['success_rate'], color=c, ls='--', lw=1,
                   label=name)
    ax.set_xticks(range(len(kinds)), [LABELS[k] for k in kinds])
    ax.set_ylabel('held-out success')
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.set_title(f'blind vs with params ({results["preset"]}, budget {results["budget"]})')
    plots._save(fig, out)


def plot_memory(out: pathlib.Path, results: dict) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5), dpi=plots.DPI)
    for kind, c in (('velocity_history', 'tab:blue'), ('vorticity_history', 'tab:red')):
        rows = sorted([r for r in results['agents'] if r['kind'] == kind and
                       not r['with_params']], key=lambda r: r['memory'])
        if not rows:
            continue
        m = [r['memory'] for r in rows]
        ax.plot(m, [r['success_rate'] for r in rows], 'o-', color=c, label=LABELS[kind])
        for r in rows:
            ax.plot([r['memory']] * len(r['per_seed_success']), r['per_seed_success'], '.',
                    color=c, alpha=0.5)
    ax.set_xlabel('memory M (readings)')
    ax.set_ylabel('held-out success')
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title('memory sweep (blind agents; dots: seeds)')
    plots._save(fig, out)


def plot_robustness(out: pathlib.Path, results: dict, prefix: str, xlabel: str) -> None:
    """Success against one stress parameter, per agent kind (mean over seeds)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5), dpi=plots.DPI)
    for key, runs in sorted(_groups(results).items()):
        conds = [c for c in runs[0] if c.startswith(prefix)]
        if not conds:
            continue
        xs = list(range(len(conds)))
        ys = [np.mean([r[c]['success_rate'] for r in runs]) for c in conds]
        ax.plot(xs, ys, 'o-', label=key)
        ax.set_xticks(xs, [c.split('=', 1)[1] for c in conds])
    ax.set_xlabel(xlabel)
    ax.set_ylabel('held-out success')
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    plots._save(fig, out)


def _groups(results: dict) -> dict[str, list[dict]]:
    """Robustness results per policy (seeds of one agent kind together)."""
    by_group: dict[str, list[dict]] = {}
    for label, conds in results['robustness'].items():
        key = label.rsplit('_s', 1)[0] if '_s' in label else label
        by_group.setdefault(key, []).append(conds)
    return by_group


def robustness_table(results: dict) -> str:
    """Markdown: held-out success per policy (mean over seeds) under each stress condition."""
    groups = _groups(results)
    if not groups:
        return ''
    conds = list(next(iter(groups.values()))[0])
    lines = ['| policy | ' + ' | '.join(conds) + ' |', '|---' * (len(conds) + 1) + '|']
    for key, runs in sorted(groups.items()):
        lines.append(f'| {key} | ' + ' | '.join(
            f'{np.mean([r[c]["success_rate"] for r in runs]):.3f}' for c in conds) + ' |')
    return '\n'.join(lines) + '\n'


def write_outputs(exp: Any, results: dict) -> None:
    out = exp.out
    figs = out / 'figures'
    figs.mkdir(exist_ok=True)
    table = results_table(results)
    (out / 'results.md').write_text(f'# Results ({results["preset"]}, budget '
                                    f'{results["budget"]})\n\n{table}')
    train = out / 'train'
    for params in (False, True):
        runs = {a.label: train / a.label / 'metrics.jsonl' for a in exp.agents
                if a.spec.with_params == params and (not a.spec.is_history or
                                                     a.spec.memory == 10)}
        plots.plot_training_curves(figs / f'training_{"params" if params else "blind"}.png',
                                   runs)
    plot_bars(figs / 'blind_vs_params.png', results)
    plot_memory(figs / 'memory_sweep.png', results)
    plot_robustness(figs / 'robustness_velocity_noise.png', results, 'velocity_noise',
                    'velocity reading noise std (m/s)')
    plot_robustness(figs / 'robustness_vorticity_noise.png', results, 'vorticity_noise',
                    'vorticity reading noise std (1/s)')
    plot_robustness(figs / 'robustness_A.png', results, 'A=', 'flow amplitude A (pinned)')
    plot_robustness(figs / 'robustness_omega.png', results, 'omega=', 'omega range (rad/s)')
    first = {a.spec.kind: a for a in reversed(exp.agents) if not a.spec.with_params
             and (not a.spec.is_history or a.spec.memory == 10)}
    traj = [evaluate(Policy.load(exp.policy_path(first[k])), exp.preset, 1,
                     name=first[k].label, keep_trace=True)
            for k in ('velocity_history', 'naive') if k in first]
    plots.plot_trajectories(figs / 'trajectory_velhist_vs_naive.png', traj, 0)
    b = exp.budget
    walls = results['stage_wall_s']
    lines = [f'# Experiment report: preset `{results["preset"]}`, budget `{results["budget"]}`',
             '', f'Command: `{results["command"]}`', '',
             f'Grid: {len(exp.agents)} agents (five kinds x blind/with params x seeds '
             f'{", ".join(map(str, b.seeds))}, memory sweep M = '
             f'{", ".join(map(str, b.memories))} for both history agents), trained as one batch: '
             f'{b.episodes} episodes each ({b.warmup_episodes} warm-up), UTD {b.utd:g}, '
             f'{"bf16" if b.bf16 else "fp32"}, replay {b.buffer_size:,} transitions. Held-out '
             f'evaluation: {b.eval_episodes} episodes per agent and baseline ({b.oracle_episodes} '
             f'for the oracle), {b.robust_episodes} per robustness condition.', '',
             f'Wall time: {sum(walls.values()) / 3600:.2f} h in all; per stage (s): '
             + ', '.join(f'{k} {v:,.0f}' for k, v in walls.items()), '',
             '## Held-out results', '', table,
             '## The paper\'s findings against ours', '', *findings(results), '',
             '## Robustness (held-out success, mean over seeds)', '', robustness_table(results),
             'Figures: ' + ', '.join(f'[{p.name}](figures/{p.name})'
                                     for p in sorted(figs.glob('*.png'))), '']
    (out / 'report.md').write_text('\n'.join(lines))
