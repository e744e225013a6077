"""Rerun recordings from bags (`gyre viz BAG`) and from evaluations (`gyre eval --rerun`),
drawn with the same views as the live viz_node (gyre_sim.viz)."""
from __future__ import annotations

import pathlib
import re
import warnings
from typing import Iterable, Sequence

import rerun as rr

from gyre_agent.contract import topics
from gyre_agent.contract.constants import NS_PER_S
from gyre_agent.contract.episode import EpisodeInfo
from gyre_sim import viz
from gyre_sim.episodes import get_preset
from gyre_trainer.data.dataset import Applied, RobotStream, replay_steps
from gyre_trainer.data.mcap import BagError, read_messages
from gyre_trainer.evaluation import EvalResult


def bag_namespaces(paths: Sequence[str | pathlib.Path]) -> list[str]:
    """The robot namespaces of a recording: every prefix of an `episode` topic."""
    spaces = {m.topic[:-len(topics.EPISODE)].strip('/') for m in read_messages(paths)
              if m.topic.endswith('/' + topics.EPISODE)}
    return sorted(spaces)


def is_fleet(paths: Sequence[str | pathlib.Path], spaces: Sequence[str]) -> bool:
    """True when every robot of the recording has the same episodes (index, stamps, flow and
    its parameters): the robots of one fleet sim_node."""
    episodes: dict[str, set] = {ns: set() for ns in spaces}
    streams = {ns: RobotStream(ns) for ns in spaces}
    for m in read_messages(paths):
        if not m.topic.endswith(topics.EPISODE):
            continue
        for ns, stream in streams.items():
            if stream.base(m.topic) != topics.EPISODE:
                continue
            try:
                with warnings.catch_warnings():  # the replay itself reports bad messages
                    warnings.simplefilter('ignore')
                    info = stream.latched(topics.EPISODE, m)
            except BagError:
                info = None
            if info is None:
                continue
            episodes[ns].add(viz.fleet_episode_key(info))
    first = episodes[spaces[0]]
    return bool(first) and all(e == first for e in episodes.values())


def log_bag(rec: rr.RecordingStream, paths: Sequence[str | pathlib.Path],
            namespaces: Iterable[str] | None = None,
            config: viz.VizConfig = viz.VizConfig()) -> dict[str, int]:
    """Replay recorded bag(s) into rec; returns the steps logged per namespace."""
    spaces = list(namespaces) if namespaces is not None else bag_namespaces(paths)
    steps, roots = {}, []
    # a fleet's robots (every episode the same stamps and flow): one scene per episode with a
    # track per robot; robots in simulators of their own keep a scene each
    fleet = viz.FleetScenes() if len(spaces) > 1 and is_fleet(paths, spaces) else None
    for i, ns in enumerate(spaces):
        logger = viz.StreamLogger(rec, ns, config, blueprint='none', fleet=fleet,
                                  colour=viz.TRACK_COLOURS[i % len(viz.TRACK_COLOURS)])
        for event in replay_steps(read_messages(paths), frozenset(), ns):
            if isinstance(event, Applied):
                logger.on_applied(event.stamp_ns, event.command)
            else:
                logger.on_step(event)
        logger.finish()
        steps[ns or '/'] = logger.steps
        roots += logger.roots
    rec.send_blueprint(viz.episode_blueprint(list(dict.fromkeys(roots)),
                                             ('robot',) if fleet is None else fleet.tracks))
    return steps


def entity_name(name: str, taken: set[str]) -> str:
    """A policy name (gyre eval's label) as one entity path part: 'velhist.pt' -> 'velhist',
    'naive_s1/best.pt' -> 'naive_s1_best'."""
    path = pathlib.Path(name)
    stem = str(path.parent / path.stem) if path.name else name  # the file suffix goes
    base = re.sub(r'[^A-Za-z0-9_-]+', '_', stem).strip('_') or 'policy'
    out, i = base, 1
    while out in taken:
        i += 1
        out = f'{base}_{i}'
    taken.add(out)
    return out


def log_evaluations(rec: rr.RecordingStream, results: Sequence[EvalResult], preset: str,
                    episodes: int = 4, config: viz.VizConfig = viz.VizConfig(),
                    dt: float = 0.1) -> list[str]:
    """The first `episodes` of an evaluation, all policies over one shared flow background
    per episode (results must hold traces of the same episodes). Returns the track names."""
    if not results or any(r.trace is None for r in results):
        raise ValueError('log_evaluations needs results evaluated with keep_trace=True')
    ep = results[0].trace.episodes
    names_p = get_preset(preset).param_names[:ep.params.shape[1]]
    taken: set[str] = set()
    names = [entity_name(r.name, taken) for r in results]
    roots = []
    for i in range(min(episodes, len(ep))):
        horizon = results[0].trace.commands.shape[0]
        info = EpisodeInfo(index=i, start_ns=0, dt_ns=round(dt * NS_PER_S), horizon=horizon,
                           start=tuple(map(float, ep.start[i])),
                           goal=tuple(map(float, ep.goal[i])),
                           params=tuple(zip(names_p, map(float, ep.params[i]))),
                           preset=preset, seed=-1)
        scene = viz.EpisodeScene(rec, info, '', config)
        roots.append(scene.root)
        for j, (res, name) in enumerate(zip(results, names)):
            tr = res.trace
            track = viz.Track(scene, name, viz.TRACK_COLOURS[j % len(viz.TRACK_COLOURS)])
            for k in range(horizon + 1):
                if k > 0:
                    track.command(k - 1, tr.commands[k - 1, i])
                track.step(k, tr.positions[k, i], tr.flows[k, i])
            track.finish()
    rec.send_blueprint(viz.episode_blueprint(roots, names))
    return names
