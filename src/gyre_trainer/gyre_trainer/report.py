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


def findings(results: dict) -> list[str]:
    """The paper's claims, each checked against our numbers."""
    out = []
    blind = [r for r in results['agents'] if not r['with_params'] and
             ('history' not in r['kind'] or r['memory'] == 10)]
    best = max(blind, key=lambda r: r['success_rate'])
    vh = _row(results, 'velocity_history', 10)
    out.append(f'- "Velocity history is the best blind agent": '
               f'{"confirmed" if best is vh else "contradicted"} (best: {_name(best)} '
               f'{best["success_rate"]:.3f}; velocity history {vh["success_rate"]:.3f}).')
    v = _row(results, 'velocity', 1)
    out.append(f'- "Memory helps with velocity sensing" (velocity history > velocity): '
               f'{"confirmed" if vh["success_rate"] > v["success_rate"] else "contradicted"} '
               f'({vh["success_rate"]:.3f} vs {v["success_rate"]:.3f}).')
    zh, z = _row(results, 'vorticity_history', 10), _row(results, 'vorticity', 1)
    out.append(f'- "Vorticity history is about as good as vorticity alone" (paper 0.60 vs '
               f'0.58): ours {zh["success_rate"]:.3f} vs {z["success_rate"]:.3f}.')
    for kind in ('naive', 'velocity', 'vorticity'):
        b, p = _row(results, kind, None, False), _row(results, kind, None, True)
        if b and p:
            hurt = p['success_rate'] < b['success_rate']
            helps = p['success_rate'] > b['success_rate'] + 0.02
            out.append(f'- "Global parameters do not help {LABELS[kind]}": '
                       f'{"contradicted" if helps else "confirmed"} '
                       f'(blind {b["success_rate"]:.3f}, with params {p["success_rate"]:.3f}'
                       f'{", lower" if hurt else ""}).')
    oracle = results['baselines']['oracle']['success_rate']
    out.append(f'- Gap to the oracle (sampling MPC with the flow model): '
               f'{oracle - vh["success_rate"]:+.3f} for velocity history (oracle {oracle:.3f}); '
               f'straight steering {results["baselines"]["straight"]["success_rate"]:.3f}, '
               f'flow compensation '
               f'{results["baselines"]["flow_compensating"]["success_rate"]:.3f}.')
    best_paper = max(v for v in PAPER_SUCCESS.values())
    verdict = ('can' if oracle >= best_paper else 'cannot')
    out.append(f'- Preset `{results["preset"]}`: the oracle reaches {oracle:.3f}; the paper\'s '
               f'best agent reached {best_paper:.2f}, so this preset {verdict} be the one behind '
               'the paper\'s numbers (no blind agent can beat a controller that knows the '
               'whole flow by a wide margin).')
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
    by_group: dict[str, list[dict]] = {}
    for label, conds in results['robustness'].items():
        key = label.rsplit('_s', 1)[0] if '_s' in label else label
        by_group.setdefault(key, []).append(conds)
    for key, runs in sorted(by_group.items()):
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
    delay = {k: v['action_delay=1']['success_rate'] for k, v in results['robustness'].items()}
    lines = [f'# Experiment report: preset `{results["preset"]}`, budget `{results["budget"]}`',
             '', f'Command: `{results["command"]}`', '',
             f'Stage wall times (s): {results["stage_wall_s"]}', '', '## Held-out results', '',
             table, '## The paper\'s findings against ours', '', *findings(results), '',
             '## Robustness (held-out success)', '',
             'One step of actuation delay: ' + ', '.join(f'{k} {v:.3f}'
                                                          for k, v in sorted(delay.items())),
             '', 'Figures: ' + ', '.join(f'[{p.name}](figures/{p.name})'
                                         for p in sorted(figs.glob('*.png'))), '']
    (out / 'report.md').write_text('\n'.join(lines))
