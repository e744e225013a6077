"""Deterministic evaluation of policies and controllers on fixed episode sets.

All episodes of a set step at once in one NavigationCore (the env's own physics, no
autoreset); the policy sees (N, dim) float32 observations, exactly as in the gymnasium env.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping, NamedTuple, Protocol

import numpy as np

from gymnasium.utils import seeding

from gyre_agent.controllers import uses_readings
from gyre_agent.observations import ObservationSpec
from gyre_sim.env import NavigationCore, Separation
from gyre_sim.episodes import Episodes, Preset, draw_episode, get_preset, heldout_episodes
from gyre_sim.reward import DELTA
from gyre_trainer.experiments.stats import wilson_interval
from gyre_trainer.progress import progress as make_progress

DEFAULT_EPISODES = 1000


class Actor(Protocol):
    """A Policy, an ObservationController or a ReadingsController (gyre_agent.controllers),
    or any object with spec and act (reset, if it has one, is called before the episodes)."""

    spec: ObservationSpec

    def act(self, obs: np.ndarray) -> np.ndarray: ...


class Trace(NamedTuple):
    """What N robots did: positions and flow (steps + 1, N, 2), applied commands (steps, N, 2)
    and the episodes they ran."""

    positions: np.ndarray
    flows: np.ndarray
    commands: np.ndarray
    episodes: Episodes


@dataclasses.dataclass
class EvalResult:
    """Per-episode outcomes of one policy on one episode set."""

    name: str
    returns: np.ndarray
    distance_cost: np.ndarray
    control_cost: np.ndarray
    hits: np.ndarray
    success: np.ndarray
    trace: 'Trace | None' = None
    """Trajectories, commands and local flow, kept when asked for (plots, rerun)."""
    min_separation: np.ndarray | None = None
    """In fleets: each robot's smallest distance to a fleet-mate over its episode (m)."""

    def summary(self) -> dict[str, Any]:
        n = int(self.success.size)
        k = int(self.success.sum())
        lo, hi = wilson_interval(k, n)
        out = {'name': self.name, 'episodes': n, 'success_rate': k / n,
               'success_ci95': [lo, hi], 'mean_return': float(self.returns.mean()),
               'mean_distance_cost': float(self.distance_cost.mean()),
               'mean_control_cost': float(self.control_cost.mean()),
               'mean_hits': float(self.hits.mean())}
        if self.min_separation is not None:
            out['mean_min_separation'] = float(self.min_separation.mean())
            # robots that came within the target radius of a fleet-mate: a near-collision
            out['close_share'] = float((self.min_separation < DELTA).mean())
        return out


def seeded_episodes(preset: str | Preset, n: int, seed: int) -> Episodes:
    """The first episodes of envs seeded seed, seed + 1, ... (as a seeded vector env draws)."""
    preset = get_preset(preset)
    return Episodes.concatenate([draw_episode(seeding.np_random(seed + i)[0], preset)
                                 for i in range(n)])


def evaluate(actor: Actor, preset: str | Preset = 'paper', episodes: int = DEFAULT_EPISODES,
             seed: int | None = None, name: str = 'policy', keep_trace: bool = False,
             pinned: Episodes | None = None, integrator: str = 'rk4',
             sensor_noise: Mapping[str, float] | None = None, action_delay: int = 0,
             noise_seed: int = 0, progress: bool = False, flow=None, fleet: int = 1,
             separation: Separation = Separation()) -> EvalResult:
    """Roll out `actor` deterministically on a fixed set of episodes, all at once.

    pinned given: exactly those episodes; else seed None: the first `episodes` of the
    held-out set; else the first episodes of envs seeded seed + i, as training envs are.
    Robustness: sensor_noise = {sensor name: std in its unit} on the readings the actor
    sees; action_delay = steps between a decision and its application (zero command until
    the first decision arrives). progress: a progress bar (or lines) on stderr. flow: the
    flow to navigate (a gyre_sim.flows.Flow or a file; None: the double gyre); a controller
    with a `use_flow` method (the oracle) is told it. fleet R: episodes R f .. R f + R - 1
    are one fleet (one flow, the first one's parameters; the result's min_separation per
    robot), separation its reward term (gyre_sim.env.Separation).
    """
    if action_delay < 0:
        raise ValueError(f'action_delay must be >= 0 steps, got {action_delay}')
    preset = get_preset(preset)
    if pinned is None:
        pinned = heldout_episodes(episodes, preset) if seed is None else \
            seeded_episodes(preset, episodes, seed)
    n = len(pinned)
    core = NavigationCore(n, actor.spec, preset, integrator=integrator,
                          sensor_noise=sensor_noise, noise_seed=noise_seed, flow=flow,
                          fleet=fleet, separation=separation)
    use_flow = getattr(actor, 'use_flow', None)
    if use_flow is not None:
        use_flow(core.flow)
    obs = core.start(pinned, np.ones(n, dtype=bool))
    reset = getattr(actor, 'reset', None)  # optional for a user's own actor
    if reset is not None:
        reset()
    returns = np.zeros(n)
    dist = np.zeros(n)
    ctrl = np.zeros(n)
    positions, flows, commands = [core.position], [core.last_readings.velocity], []
    nearest = core.nearest_distance()
    on_readings = uses_readings(actor)
    queue = [np.zeros((n, 2))] * action_delay
    bar = make_progress(core.horizon, f'eval {name} ({n} episodes)', 'steps', progress,
                        interval=10.0)
    for _ in range(core.horizon):
        if bar is not None:
            bar.update(1)
        u = actor.act_readings(core.sensed(core.last_readings)) if on_readings else \
            actor.act(obs.astype(np.float32))
        if action_delay:
            queue.append(u)
            u = queue.pop(0)
        obs, info = core.step(u)
        returns += info['reward']
        dist += info['distance_cost']
        ctrl += info['control_cost']
        if fleet > 1:
            nearest = np.minimum(nearest, info['nearest_neighbour'])
        if keep_trace:
            positions.append(core.position)
            flows.append(core.last_readings.velocity)
            commands.append(info['applied_action'])
    if bar is not None:
        bar.close()
    trace = Trace(np.stack(positions), np.stack(flows), np.stack(commands), pinned) \
        if keep_trace else None
    return EvalResult(name, returns, dist, ctrl, info['hits'], info['is_success'], trace,
                      nearest if fleet > 1 else None)


def format_table(summaries: list[dict[str, Any]]) -> str:
    w = max([28] + [len(s['name']) + 2 for s in summaries])
    fleet = any('mean_min_separation' in s for s in summaries)
    head = f"{'policy':<{w}}{'episodes':>9}{'success':>9}{'95% CI':>17}{'return':>10}" \
           f"{'dist cost':>11}{'ctrl cost':>11}{'hits':>8}" + \
        (f"{'min sep m':>11}" if fleet else '')
    rows = [head, '-' * len(head)]
    for s in summaries:
        lo, hi = s['success_ci95']
        sep = s.get('mean_min_separation', float('nan'))
        rows.append(f"{s['name']:<{w}}{s['episodes']:>9}{s['success_rate']:>9.3f}"
                    f"{f'[{lo:.3f}, {hi:.3f}]':>17}{s['mean_return']:>10.1f}"
                    f"{s['mean_distance_cost']:>11.1f}{s['mean_control_cost']:>11.1f}"
                    f"{s['mean_hits']:>8.1f}" + (f'{sep:>11.3f}' if fleet else ''))
    return '\n'.join(rows)
