"""Tables, figures and the markdown report of an experiment grid, from its results.json
alone: nothing here evaluates a policy (the grid's stages did). report.md is
report_template.md with its fields filled; the claims are judged in experiments.claims.

Two metrics, never in one column:
- held-out success: deterministic actor on the test set (its name and size in every table);
  the statistics of gyre_trainer.stats with the seed as the unit;
- the paper's metric: success as a moving average over 200 *training* episodes (exploration
  noise on), read at the paper's episode counts; the paper's numbers stand beside it only.
"""
from __future__ import annotations

import importlib.resources
import math
import pathlib
import string
from typing import Any, Callable

import numpy as np

from gyre_trainer.experiments import plots
from gyre_trainer.experiments.claims import LABELS, claims_markdown, display
from gyre_trainer.experiments.claims import estimate_text as _est
from gyre_trainer.labels import group_label

# The paper's success rates (its training metric: moving average of 200 training episodes at
# the end of 8,000), by (kind, with_params); history agents at M = 10.
PAPER_SUCCESS = {('naive', False): 0.49, ('velocity', False): 0.60, ('vorticity', False): 0.58,
                 ('velocity_history', False): 0.71, ('vorticity_history', False): 0.60,
                 ('naive', True): 0.49, ('velocity', True): 0.49, ('vorticity', True): 0.54}
TEMPLATE = 'report_template.md'
"""report.md's text, with ${name} fields filled by write_outputs (string.Template)."""


def _rows(results: dict) -> dict[str, dict]:
    return {r['group']: r for r in results['agents']}


def _sorted_rows(results: dict) -> list[dict]:
    order = {k: i for i, k in enumerate(LABELS)}
    return sorted(results['agents'], key=lambda r: (r['with_params'], order[r['kind']],
                                                    r['memory']))


# ----------------------------------------------------------------------------- tables
def results_table(results: dict) -> str:
    """Markdown, metric: deterministic held-out success on the test set. Mean over seeds with
    the t interval over seeds; per seed with Wilson intervals; the pooled Wilson interval of
    all episodes (secondary); costs as means over seeds [t interval]."""
    ts = results['test_set']
    head = (f'Held-out success (deterministic actor, test set `{ts["name"]}`, '
            f'{ts["episodes"]} episodes per agent; actor: '
            f'{"validation-best" if results["actor"] == "best" else "final"}). Mean over seeds '
            f'[95% t interval over seeds]; per seed with its 95% Wilson interval; pooled: '
            f'Wilson interval of all seeds\' episodes together (secondary: it ignores the '
            f'spread between seeds).\n\n'
            '| agent | seeds | success, mean over seeds [95% CI] | per seed [Wilson 95%] | '
            'pooled [Wilson 95%] | distance cost | control cost | return |\n'
            '|---|---|---|---|---|---|---|---|')
    lines = [head]
    for r in _sorted_rows(results):
        h = r['heldout']
        seeds = '<br>'.join(f's{p["seed"]}: {p["success"]:.3f} [{p["wilson95"][0]:.3f}, '
                            f'{p["wilson95"][1]:.3f}]' for p in h['per_seed'])
        lo, hi = h['pooled_wilson95']
        lines.append(f'| {display(r)} | {len(r["seeds"])} | {_est(h["mean"])} | {seeds} | '
                     f'[{lo:.3f}, {hi:.3f}] | {_est(r["distance_cost"]["mean"], 1)} | '
                     f'{_est(r["control_cost"]["mean"], 1)} | {_est(r["return"]["mean"], 1)} |')
    for name, s in results['baselines'].items():
        lo, hi = s['success_ci95']
        lines.append(f'| baseline: {name} | - | {s["success_rate"]:.3f} (one controller) | | '
                     f'[{lo:.3f}, {hi:.3f}] ({s["episodes"]} episodes) | '
                     f'{s["mean_distance_cost"]:.1f} | {s["mean_control_cost"]:.1f} | '
                     f'{s["mean_return"]:.1f} |')
    return '\n'.join(lines) + '\n'


def training_table(results: dict) -> str:
    """Markdown, metric: the paper's (moving average of 200 training episodes), beside the
    paper's numbers."""
    at_keys = []
    for r in results['agents']:
        for k in r['training_ma200']:
            if k not in at_keys:
                at_keys.append(k)
    if not at_keys:
        return ''
    cols = [f'at {k} episodes' if k != 'end' else 'at the end of our run' for k in at_keys]
    lines = ['The paper\'s metric: success as a moving average over 200 *training* episodes '
             '(exploration noise on, every episode a new draw), mean over seeds [95% t '
             'interval over seeds], per-seed values below. Not comparable to the held-out '
             'table.', '',
             '| agent | ' + ' | '.join(cols) + ' | paper (8,000 episodes) |',
             '|---' * (len(cols) + 2) + '|']
    for r in _sorted_rows(results):
        cells = []
        for k in at_keys:
            m = r['training_ma200'].get(k)
            if m is None:
                cells.append('')
            else:
                seeds = ', '.join(f'{x:.3f}' for x in m['per_seed'])
                end = f' ({m["episode"]})' if k == 'end' else ''
                cells.append(f'{_est(m["mean"])}{end}<br>{seeds}')
        paper = PAPER_SUCCESS.get((r['kind'], r['with_params']))
        paper = f'{paper:.2f}' if paper is not None and (
            'history' not in r['kind'] or r['memory'] == 10) else ''
        lines.append(f'| {display(r)} | ' + ' | '.join(cells) + f' | {paper} |')
    return '\n'.join(lines) + '\n'


def _p_value(p: float) -> str:
    """An exact p below the smallest float (0.0 in the results) as the bound it is."""
    return f'p {p:.2g}' if p > 0 else 'p < 1e-300'


def _seed_pairs(comparison: dict, sep: str) -> str:
    """Per seed pair: the success difference and McNemar's p."""
    return sep.join(f's{p["seed"]}: {p["a"] - p["b"]:+.3f} ({_p_value(p["p"])})'
                    for p in comparison['success']['pairs'])


def comparisons_table(results: dict) -> str:
    rows = _rows(results)
    lines = ['Paired on the same held-out episodes. Success: difference of the seed means '
             '[95% paired t interval over seed pairs], then per seed pair the difference and '
             'the exact McNemar p. Costs: difference of the seed means [95% interval].', '',
             '| A vs B | success A - B | per seed pair (McNemar p) | control cost A - B | '
             'distance cost A - B |', '|---|---|---|---|---|']
    for key, c in results['comparisons'].items():
        if c['b'] not in rows:
            continue  # against a baseline: below
        pairs = _seed_pairs(c, '<br>')
        lines.append(f'| {display(rows[c["a"]])} vs {display(rows[c["b"]])} | '
                     f'{_est(c["success"]["difference"])} | {pairs} | '
                     f'{_est(c.get("control_cost"), 1)} | {_est(c.get("distance_cost"), 1)} |')
    base = [(k, c) for k, c in results['comparisons'].items() if c['b'] not in rows]
    if base:
        lines += ['', '| agent vs baseline | success A - B [95% t over seeds] | per seed '
                  '(McNemar p) |', '|---|---|---|']
        for key, c in base:
            pairs = _seed_pairs(c, ', ')
            lines.append(f'| {display(rows[c["a"]])} vs {c["b"]} | '
                         f'{_est(c["success"]["difference"])} | {pairs} |')
    return '\n'.join(lines) + '\n'


def learning_table(results: dict) -> str:
    v = results.get('validation')
    if not v:
        return ('No validation curve in this run (trained without periodic validation), so '
                'learning speed is not measured.\n')
    lines = [f'Training episodes until the deterministic actor first reached a validation '
             f'success (set `{v["name"]}`, {v["episodes"]} episodes, evaluated every '
             f'{v["every"]} training episodes); "> N": not reached in N episodes. Mean over '
             'seeds [95% t interval] where every seed reached it.', '',
             '| agent | to 0.5: per seed | mean | to 0.7: per seed | mean |',
             '|---|---|---|---|---|']
    for r in _sorted_rows(results):
        cells = []
        for th in ('0.5', '0.7'):
            lr = r['learning'].get(th)
            if lr is None:
                cells += ['', '']
                continue
            per = ', '.join(str(x) if x is not None else f'> {n}'
                            for x, n in zip(lr['per_seed'], lr['censored_at']))
            cells += [per, _est(lr['mean'], 0)]
        lines.append(f'| {display(r)} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def _groups(results: dict) -> dict[str, list[dict]]:
    """Robustness results per policy (seeds of one agent kind together)."""
    by_group: dict[str, list[dict]] = {}
    for label, conds in results['robustness'].items():
        by_group.setdefault(group_label(label), []).append({k: v for k, v in conds.items()
                                             if isinstance(v, dict)})
    return by_group


def robustness_table(results: dict) -> str:
    """Markdown: held-out success per policy (mean over seeds) under each stress condition."""
    groups = _groups(results)
    if not groups:
        return ''
    conds = list(next(iter(groups.values()))[0])
    n = results['budget_spec']['robust_episodes']
    pinned = (f', the flow parameters changed on the first {n} of the set `robustness`, drawn '
              'under the changed preset' if results.get('flow') is None else '')
    lines = [f'Deterministic success, mean over seeds, {n} episodes per condition: sensor noise '
             f'and action delay on the first {n} episodes of the test set `test`{pinned}.', '',
             '| policy | ' + ' | '.join(conds) + ' |', '|---' * (len(conds) + 1) + '|']
    for key, runs in sorted(groups.items()):
        lines.append(f'| {key} | ' + ' | '.join(
            f'{np.mean([r[c]["success_rate"] for r in runs]):.3f}' for c in conds) + ' |')
    return '\n'.join(lines) + '\n'


def flow_line(results: dict) -> str:
    """Which flow the grid trained and was evaluated in."""
    flow = results.get('flow')
    if flow is None:
        return ('Flow: the double gyre (closed form), its parameters drawn per episode by the '
                'preset.')
    return (f'Flow: `{flow["id"]}` (content hash {flow["hash"]}, file `{flow["file"]}`), in '
            'training, evaluation, baselines and robustness; it has no parameters, so the other '
            'preset and the robustness conditions in the parameters are not run.')


def oracle_lines(results: dict) -> list[str]:
    """What the oracle is and what it reaches under both presets."""
    out = []
    presets = [(results['preset'], results['baselines'])]
    other = results.get('other_preset')
    if other:
        presets.append((other['preset'], other['baselines']))
    best_paper = max(PAPER_SUCCESS.values())
    for name, bl in presets:
        o = bl['oracle']
        cfg = o.get('config') or {}
        sub = cfg.get('substeps')
        how = (f'{sub} RK4 substeps per {cfg.get("block")} s block' if sub else
               'one RK4 step per 0.5 s block')
        lo, hi = o['success_ci95']
        out.append(f'- Preset `{name}`: the oracle reaches {o["success_rate"]:.3f} '
                   f'[{lo:.3f}, {hi:.3f}] ({o["episodes"]} test episodes, {how}); straight '
                   f'{bl["straight"]["success_rate"]:.3f}, flow compensation '
                   f'{bl["flow_compensating"]["success_rate"]:.3f}. '
                   + ('The paper reports blind agents up to 0.71, above what this planner with '
                      'full flow knowledge reaches, so this preset cannot be the one behind its '
                      'numbers.' if hi < best_paper else
                      'The paper\'s agents (up to 0.71) stay below it, as they should.'))
    return out


# ----------------------------------------------------------------------------- figures
def plot_training_bands(out: pathlib.Path, results: dict, agent_dirs: dict[str, pathlib.Path],
                        params: bool) -> pathlib.Path | None:
    """The paper's training figure: return (smoothed over 200 episodes) and success (moving
    average of 200 training episodes) per agent kind, the mean over seeds with a band from
    the lowest to the highest seed."""
    rows = [r for r in _sorted_rows(results) if r['with_params'] == params and
            ('history' not in r['kind'] or r['memory'] == 10)]
    if not rows:
        return None
    plt = plots._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 5.0), dpi=plots.DPI)
    for j, r in enumerate(rows):
        data = [plots.read_metrics(agent_dirs[label]) for label in r['labels']]
        c = plots.COLOURS[j % len(plots.COLOURS)]
        for ax, key in ((axes[0], 'return'), (axes[1], 'success_ma200')):
            x, mean, lo, hi = plots.seed_band(data, key, 200)
            ax.plot(x, mean, color=c, lw=1.6, label=f'{display(r)} ({len(data)} seeds)')
            ax.fill_between(x, lo, hi, color=c, alpha=0.2, lw=0)
    axes[0].set_ylabel('return (smoothed over 200 episodes)')
    axes[1].set_ylabel('success (moving average of 200 training episodes)')
    axes[1].set_ylim(0, 1)
    for ax in axes:
        ax.set_xlabel('training episode')
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc='upper left')
    fig.suptitle(f'training, {"with" if params else "without"} global parameters: mean over '
                 'seeds, band = lowest to highest seed')
    return plots._save(fig, out)


def plot_heldout(out: pathlib.Path, results: dict) -> pathlib.Path:
    """Held-out success per agent kind: mean over seeds with its t interval, seeds as dots,
    the baselines as lines."""
    plt = plots._pyplot()
    rows = _sorted_rows(results)
    fig, ax = plt.subplots(figsize=(max(8.0, 0.9 * len(rows) + 3), 5.0), dpi=plots.DPI)
    for i, r in enumerate(rows):
        m = r['heldout']['mean']
        c = 'tab:orange' if r['with_params'] else 'tab:blue'
        ax.bar(i, m['mean'], 0.6, color=c, alpha=0.5)
        if math.isfinite(m['lo']):
            ax.errorbar(i, m['mean'], [[m['mean'] - m['lo']], [m['hi'] - m['mean']]],
                        color='black', capsize=4, lw=1)
        ax.plot([i] * len(r['heldout']['per_seed']),
                [p['success'] for p in r['heldout']['per_seed']], 'k.', ms=7)
    for name, col in (('oracle', 'green'), ('flow_compensating', 'grey'), ('straight', 'black')):
        ax.axhline(results['baselines'][name]['success_rate'], color=col, ls='--', lw=1,
                   label=name)
    ax.set_xticks(range(len(rows)), [display(r).replace(' + ', '\n+ ') for r in rows],
                  fontsize=8, rotation=30, ha='right')
    ts = results['test_set']
    ax.set_ylabel(f'held-out success ({ts["episodes"]} test episodes)')
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.set_title('held-out success: mean over seeds (bar), 95% t interval, seeds (dots)')
    fig.subplots_adjust(bottom=0.25)
    return plots._save(fig, out)


def plot_costs(out: pathlib.Path, results: dict) -> pathlib.Path:
    """Control cost against distance cost per agent kind (seeds as points): the paper's
    energy / proximity trade-off."""
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 6.0), dpi=plots.DPI)
    for j, r in enumerate(_sorted_rows(results)):
        c = plots.COLOURS[j % len(plots.COLOURS)] if j < len(plots.COLOURS) else None
        ax.plot(r['control_cost']['per_seed'], r['distance_cost']['per_seed'],
                'o' if not r['with_params'] else 's', color=c, label=display(r), ms=6)
    for name, s in results['baselines'].items():
        ax.plot(s['mean_control_cost'], s['mean_distance_cost'], 'k*', ms=10)
        ax.annotate(name, (s['mean_control_cost'], s['mean_distance_cost']), fontsize=7)
    ax.set_xlabel('control cost per episode (held-out mean)')
    ax.set_ylabel('distance cost per episode (held-out mean)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title('energy against proximity (one point per seed)')
    return plots._save(fig, out)


def plot_memory(out: pathlib.Path, results: dict) -> pathlib.Path | None:
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(8, 5), dpi=plots.DPI)
    drawn = False
    for kind, c in (('velocity_history', 'tab:blue'), ('vorticity_history', 'tab:red')):
        rows = sorted([r for r in results['agents'] if r['kind'] == kind and
                       not r['with_params']], key=lambda r: r['memory'])
        if len(rows) < 2:
            continue
        drawn = True
        m = [r['memory'] for r in rows]
        ax.plot(m, [r['heldout']['mean']['mean'] for r in rows], 'o-', color=c,
                label=LABELS[kind])
        for r in rows:
            seeds = [p['success'] for p in r['heldout']['per_seed']]
            ax.plot([r['memory']] * len(seeds), seeds, '.', color=c, alpha=0.5)
    if not drawn:
        plots._pyplot().close(fig)
        return None
    ax.set_xlabel('memory M (readings)')
    ax.set_ylabel('held-out success')
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title('memory sweep (blind agents; line: mean over seeds, dots: seeds)')
    return plots._save(fig, out)


def plot_robustness(out: pathlib.Path, results: dict, prefix: str, xlabel: str) -> None:
    """Success against one stress parameter, per agent kind (mean over seeds)."""
    groups = _groups(results)
    if not any(c.startswith(prefix) for runs in groups.values() for c in runs[0]):
        return  # a condition this flow has not (a parameter of a flow without parameters)
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(8, 5), dpi=plots.DPI)
    for key, runs in sorted(groups.items()):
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


# ----------------------------------------------------------------------------- report
def write_outputs(exp: Any, results: dict) -> None:
    """results.md, the figures and report.md of an experiment, from its results and logs."""
    out = exp.out
    figs = out / 'figures'
    figs.mkdir(exist_ok=True)
    table = results_table(results)
    (out / 'results.md').write_text(f'# Results ({results["grid"]} grid, preset '
                                    f'{results["preset"]}, budget {results["budget"]})\n\n'
                                    f'{table}')
    dirs = {a.label: exp.agent_dir(a) for a in exp.agents}
    makers: list[Callable[[], Any]] = [
        lambda: plot_training_bands(figs / 'training_blind.png', results, dirs, False),
        lambda: plot_training_bands(figs / 'training_params.png', results, dirs, True),
        lambda: plot_heldout(figs / 'heldout_success.png', results),
        lambda: plot_costs(figs / 'costs.png', results),
        lambda: plot_memory(figs / 'memory_sweep.png', results)]
    for maker in makers:
        maker()
    for prefix, name, label in (('velocity_noise', 'velocity_noise',
                                 'velocity reading noise std (m/s)'),
                                ('vorticity_noise', 'vorticity_noise',
                                 'vorticity reading noise std (1/s)'),
                                *((f'{p}=', p, f'flow parameter {p} (pinned value or range)')
                                  for p in dict(exp.budget.param_conditions))):
        plot_robustness(figs / f'robustness_{name}.png', results, prefix, label)
    (out / 'report.md').write_text(render_report(results, exp.budget, len(exp.agents), figs))


def render_report(results: dict, b: Any, n_agents: int, figs: pathlib.Path) -> str:
    """report_template.md with its fields filled from the results."""
    walls = results['stage_wall_s']
    trained = sorted({e for r in results['agents'] for e in r['trained_episodes']})
    span = f'{trained[0]} to {trained[-1]}' if len(trained) > 1 else f'{trained[0]}'
    actor = ('the validation-best actor (best.pt: best success on the '
             f'{b.validation_episodes}-episode validation set, evaluated every {b.eval_every} '
             'training episodes; never chosen on the test set)' if b.actor == 'best'
             else 'the final actor (policy.pt)')
    train_line = (f'Trained elsewhere (`--train-from {results["train_from"]}`) by: '
                  f'`{results["train_command"]}`' if results.get('train_from') else
                  'Trained by this command.')
    fields = {
        'grid': results['grid'], 'preset': results['preset'], 'budget': results['budget'],
        'command': results['command'], 'train_line': train_line,
        'flow_line': flow_line(results),
        'grid_line': (f'Grid: {n_agents} agents ({len(results["agents"])} kinds x seeds '
                      f'{", ".join(map(str, b.seeds))}), trained as one batch: {span} '
                      f'episodes each (budget {b.episodes}, {b.warmup_episodes} warm-up), UTD '
                      f'{b.utd:g}, {"bf16" if b.bf16 else "fp32"}, replay {b.buffer_size:,} '
                      f'transitions. Evaluated: {actor}, on {b.eval_episodes} held-out test '
                      f'episodes ({b.oracle_episodes} for the oracle), {b.robust_episodes} per '
                      'robustness condition.'),
        'wall_line': ('Wall time of `gyre experiment` on this folder, summed over its runs (a '
                      f'stage found done adds nothing): {sum(walls.values()) / 3600:.2f} h; per '
                      'stage (s): ' + ', '.join(f'{k} {v:,.0f}' for k, v in walls.items())),
        'heldout_table': results_table(results), 'training_table': training_table(results),
        'comparisons_table': comparisons_table(results),
        'learning_table': learning_table(results),
        'margin': f'{results["equivalence_margin"]:.2f}',
        'claims': '\n'.join(claims_markdown(results)),
        'oracle': '\n'.join(oracle_lines(results)),
        'robustness_table': robustness_table(results),
        'figures': ', '.join(f'[{p.name}](figures/{p.name})' for p in sorted(figs.glob('*.png'))),
    }
    text = importlib.resources.files('gyre_trainer.experiments').joinpath(TEMPLATE).read_text()
    return string.Template(text).substitute(fields)
