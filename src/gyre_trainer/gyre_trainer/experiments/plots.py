"""Static figures in the style of the paper (matplotlib, Agg; PNG of a known pixel size).

- trajectories of one episode over the vorticity field, with a colour bar and start and goal
  markers (and the target circle);
- training curves from metrics.jsonl files: return, moving-average success (200 episodes, as
  the paper plots it), distance and control costs, smoothed, one line per agent, or per
  agent kind the mean over its seeds with a band from the lowest to the highest seed.
"""
from __future__ import annotations

import pathlib
from typing import Sequence

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y
from gyre_sim.flows import DoubleGyre, Flow
from gyre_sim.render import vorticity_limit
from gyre_sim.reward import DELTA
from gyre_trainer.evaluation import EvalResult
from gyre_trainer.jsonl import read_records
from gyre_trainer.labels import group_label

DPI = 100
TRAJECTORY_SIZE = (10.0, 5.6)  # inches: 1000 x 560 px
CURVES_SIZE = (12.0, 8.0)  # 1200 x 800 px
COLOURS = ['#ffd400', '#00e676', '#ff4081', '#40c4ff', '#ff9100', '#b388ff']


def _pyplot():
    import matplotlib  # noqa: PLC0415 - slow import, only for plots
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415
    return plt


def plot_trajectories(out: str | pathlib.Path, results: Sequence[EvalResult], episode: int = 0,
                      field_time: float | None = None, title: str = '',
                      flow: Flow | None = None) -> pathlib.Path:
    """Trajectories of episode `episode` of each result (traced evaluations of the same
    episodes) over the vorticity field at field_time (default: the episode's end). flow: the
    flow they were evaluated in (None: the double gyre, at the episode's parameters)."""
    if not results or any(r.trace is None for r in results):
        raise ValueError('plot_trajectories needs results evaluated with keep_trace=True')
    ep = results[0].trace.episodes
    if not 0 <= episode < len(ep):
        raise ValueError(f'episode {episode} is not in the evaluated set (0..{len(ep) - 1})')
    flow = flow or DoubleGyre()
    steps = results[0].trace.commands.shape[0]
    t = steps * 0.1 if field_time is None else field_time
    gx, gy = np.meshgrid(np.linspace(0, DOMAIN_X, 401), np.linspace(0, DOMAIN_Y, 201))
    names = flow.param_names
    params = tuple(map(float, ep.params[episode][:len(names)])) if names else None
    lim = vorticity_limit(flow, params, steps * 0.1)
    what = ', '.join(f'{n}={v:.2f}' for n, v in zip(names, params)) if names \
        else f'flow {flow.flow_id}'
    f = flow.fields(gx, gy, t, params)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=TRAJECTORY_SIZE, dpi=DPI)
    im = ax.imshow(f.vorticity, origin='lower', extent=(0, DOMAIN_X, 0, DOMAIN_Y),
                   cmap='RdBu_r', vmin=-lim, vmax=lim, interpolation='bilinear')
    ax.streamplot(gx[0], gy[:, 0], np.nan_to_num(f.vx), np.nan_to_num(f.vy),
                  color=(0.2, 0.2, 0.2, 0.5), density=1.2, linewidth=0.6, arrowsize=0.7)
    for j, r in enumerate(results):
        p = r.trace.positions[:, episode]
        outcome = 'success' if r.success[episode] else 'failure'
        ax.plot(p[:, 0], p[:, 1], color=COLOURS[j % len(COLOURS)], lw=2.0,
                label=f'{r.name} ({outcome}, {int(r.hits[episode])} hits, return '
                      f'{r.returns[episode]:.0f})')
    start, goal = ep.start[episode], ep.goal[episode]
    ax.plot(*start, marker='o', ms=10, mfc='white', mec='black', ls='', label='start')
    ax.plot(*goal, marker='*', ms=16, mfc='black', mec='white', ls='', label='goal')
    ax.add_patch(plt.Circle(goal, DELTA, fill=False, color='black', lw=1.2))
    ax.set_xlim(0, DOMAIN_X)
    ax.set_ylim(0, DOMAIN_Y)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_title(title or f'episode {episode}: {what}; vorticity at t={t:.1f} s')
    fig.colorbar(im, ax=ax, fraction=0.025, pad=0.02, label='vorticity [1/s]')
    ax.legend(loc='upper center', bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8,
              frameon=False)
    fig.subplots_adjust(left=0.07, right=0.9, top=0.93, bottom=0.25)
    return _save(fig, out)


def read_metrics(path: str | pathlib.Path) -> dict[str, np.ndarray]:
    """A metrics.jsonl (or an agent folder holding one) as arrays by field."""
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / 'metrics.jsonl'
    if not path.exists():
        raise FileNotFoundError(f'{path}: no such metrics file')
    rows = read_records(path)
    if not rows:
        raise ValueError(f'{path}: no episodes recorded')
    keys = ('episode', 'return', 'distance_cost', 'control_cost', 'success_ma200')
    missing = [k for k in keys if k not in rows[0]]
    if missing:
        raise ValueError(f'{path}: metrics lack {missing}')
    return {k: np.array([r[k] for r in rows], dtype=np.float64) for k in keys}


def metrics_files(paths: Sequence[str | pathlib.Path]) -> dict[str, pathlib.Path]:
    """label -> metrics.jsonl for run folders (every agent in them), agent folders or files.
    The label is the agent folder's name, prefixed with its run folder's name when the agents
    come from more than one run (runs that differ in a setting, say)."""
    found: list[pathlib.Path] = []
    for p in map(pathlib.Path, paths):
        if p.is_file():
            found.append(p)
        elif (p / 'metrics.jsonl').exists():
            found.append(p / 'metrics.jsonl')
        elif p.is_dir() and sorted(p.glob('*/metrics.jsonl')):
            found.extend(sorted(p.glob('*/metrics.jsonl')))
        else:
            raise FileNotFoundError(f'{p}: no metrics.jsonl here (a run folder, an agent '
                                    'folder or a metrics file)')
    several_runs = len({f.parent.parent for f in found}) > 1
    out: dict[str, pathlib.Path] = {}
    for f in found:
        name = f.parent.name or str(f)
        label = f'{f.parent.parent.name}/{name}' if several_runs else name
        out[label if label not in out else str(f)] = f
    return out


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over window values (shorter at the start)."""
    if len(y) < window:
        return y
    c = np.cumsum(np.insert(y, 0, 0.0))
    out = (c[window:] - c[:-window]) / window
    return np.concatenate([np.cumsum(y[:window - 1]) / np.arange(1, window), out])


def seed_groups(labels: Sequence[str]) -> dict[str, list[str]]:
    """Labels that differ only in their seed suffix (`velocity_s1`, `velocity_s5`) grouped
    under the label without it, in order of first appearance; a label without a seed suffix
    is a group of its own."""
    groups: dict[str, list[str]] = {}
    for label in labels:
        groups.setdefault(group_label(label), []).append(label)
    return groups


def seed_band(runs: Sequence[dict[str, np.ndarray]], key: str,
              window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(episode numbers from 1, mean over seeds, lowest seed, highest seed) of one metric of
    read_metrics dicts, over the episodes every seed has done; smoothed over `window`
    episodes except success_ma200, which is a moving average already."""
    n = min(len(d['episode']) for d in runs)
    ys = np.stack([d[key][:n] if key == 'success_ma200' else smooth(d[key][:n], window)
                   for d in runs])
    return runs[0]['episode'][:n] + 1, ys.mean(0), ys.min(0), ys.max(0)


def plot_training_curves(out: str | pathlib.Path, runs: dict[str, str | pathlib.Path],
                         window: int = 200, bands: bool = False) -> pathlib.Path:
    """Return, moving-average success, distance and control cost per episode, one line per
    run (label -> metrics file or agent folder); values smoothed over `window` episodes.
    bands: one line per group of seeds (seed_groups), their mean, with a band from the
    lowest to the highest seed."""
    data = {label: read_metrics(p) for label, p in runs.items()}
    groups = seed_groups(list(data)) if bands else {label: [label] for label in data}
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=CURVES_SIZE, dpi=DPI, sharex=True)
    panels = [('return', 'return', axes[0, 0]), ('success_ma200', 'success (moving avg 200)',
                                                  axes[0, 1]),
              ('distance_cost', 'distance cost', axes[1, 0]),
              ('control_cost', 'control cost', axes[1, 1])]
    for j, (group, labels) in enumerate(groups.items()):
        c = COLOURS[j % len(COLOURS)] if len(groups) > 1 else 'tab:blue'
        name = f'{group} ({len(labels)} seed{"s" * (len(labels) > 1)})' if bands else group
        for key, _, ax in panels:
            x, mean, lo, hi = seed_band([data[label] for label in labels], key, window)
            ax.plot(x, mean, color=c, lw=1.5, label=name)
            if len(labels) > 1:
                ax.fill_between(x, lo, hi, color=c, alpha=0.2, lw=0)
    for key, name, ax in panels:
        ax.set_title(name)
        ax.grid(alpha=0.3)
    axes[1, 0].set_xlabel('episode')
    axes[1, 1].set_xlabel('episode')
    axes[0, 1].set_ylim(0, 1)
    axes[0, 0].legend(fontsize=8)
    what = ('mean over seeds, band = lowest to highest seed; ' if bands else '')
    fig.suptitle(f'training curves ({what}costs and return smoothed over {window} episodes)')
    return _save(fig, out)


def _save(fig, out: str | pathlib.Path) -> pathlib.Path:
    out = pathlib.Path(out)
    if not out.parent.is_dir():
        raise ValueError(f'plot output {out}: directory {out.parent} does not exist')
    fig.savefig(out, dpi=DPI)  # no bbox_inches='tight': the pixel size stays as declared
    import matplotlib.pyplot as plt  # noqa: PLC0415
    plt.close(fig)
    return out
