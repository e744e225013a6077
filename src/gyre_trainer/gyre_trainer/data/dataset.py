"""Recorded runs -> transitions, and the step-by-step replay of a recording (pure; no rclpy).

Both read one robot's messages of a recording (gyre_trainer.data.mcap) through a RobotStream:
topics routed by the robot's namespace, the latched topics decoded into episode infos,
goals and flow parameters, the per-step topics read from their CDR bytes (the contract's
codec) one by one or in numpy batches.

DatasetBuilder turns the stream into transitions for any number of observation specs at
once: the per-step topics are decoded BATCH messages at a time into stamp-sorted columns,
and each episode is cut out of them once every topic it reads has passed its end (topics
interleave loosely in a bag: a recorder takes them topic by topic), with the env's
observation layout (episode_observations) and reward (gyre_sim.reward). Actions are the
recorded cmd_vel/applied. An episode with a missing step, reading or applied command, or cut
short, is skipped whole and named in the report: never used in part.

replay_steps() yields the steps of a recording in stamp order through the same
ReadingAssembler as policy_node (`gyre viz BAG`), and the applied commands.
"""
from __future__ import annotations

import dataclasses
import warnings
from typing import Iterable, Iterator, NamedTuple, Sequence

import numpy as np

from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import NEIGHBOURS, ReadingAssembler, Step
from gyre_agent.contract.episode import EpisodeInfo, params_key
from gyre_agent.contract.readings import Readings
from gyre_agent.contract.sensors import SENSORS
from gyre_agent.observations import ObservationSpec, episode_observations
from gyre_sim.reward import reward_terms
from gyre_trainer.data.mcap import BagError, BagMessage, typestore

BATCH = 8192
"""Messages decoded per numpy pass."""


@dataclasses.dataclass
class Transitions:
    """Arrays of one spec: obs/next_obs float32 (T, dim), action (T, 2), reward (T,), ...;
    episode (T,) the episode index, k (T,) the step."""

    spec: ObservationSpec
    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray
    k: np.ndarray

    def __len__(self) -> int:
        return len(self.reward)

    @staticmethod
    def concatenate(parts: Sequence['Transitions']) -> 'Transitions':
        fields = [f.name for f in dataclasses.fields(Transitions) if f.name != 'spec']
        return Transitions(parts[0].spec, *(np.concatenate([getattr(p, f) for p in parts])
                                            for f in fields))


class Applied(NamedTuple):
    """The command the simulator applied at the step stamped stamp_ns (cmd_vel/applied)."""

    stamp_ns: int
    command: np.ndarray


def sensor_topics(needs: frozenset[str]) -> list[str]:
    """The per-step topics besides odom that observations of these needs read."""
    return [SENSORS[n].topic for n in sorted(needs & SENSORS.keys())] + \
        ([topics.NEIGHBOURS] if NEIGHBOURS in needs else [])


class RobotStream:
    """Routing and decoding of one robot's messages in a recorded stream."""

    def __init__(self, namespace: str = '') -> None:
        ns = namespace.strip('/')
        self.namespace = namespace
        self.prefix = f'/{ns}/' if ns else '/'
        self.routes: dict[str, str | None] = {}  # recorded topic -> contract name, or None
        self.topics: set[str] = set()
        self.messages = 0
        self.undecodable: dict[str, int] = {}

    def base(self, topic: str) -> str | None:
        """The contract name of a recorded topic of this robot, else None (other robots'
        topics, /clock, foreign topics)."""
        try:
            return self.routes[topic]
        except KeyError:
            base = topic[len(self.prefix):] if topic.startswith(self.prefix) else None
            if base is not None:
                self.topics.add(base)
            self.routes[topic] = base
            return base

    def deserialize(self, msg: BagMessage):
        """The message object, or None for bytes that are not a message of its type (a
        faulty peer's, recorded as they came): counted per topic, warned about, dropped."""
        try:
            return typestore().deserialize_cdr(msg.data, msg.msgtype)
        except Exception as e:  # noqa: BLE001 - any decoding failure is a corrupt message
            self.undecodable[msg.topic] = self.undecodable.get(msg.topic, 0) + 1
            warnings.warn(f'dropped an undecodable {msg.topic} message at log time '
                          f'{msg.log_ns} ({type(e).__name__})', stacklevel=3)
            return None

    def latched(self, base: str, msg: BagMessage):
        """EpisodeInfo (episode), (stamp, goal) (goal_pose) or (A, eps, omega) (params);
        None for an undecodable message."""
        m = self.deserialize(msg)
        if m is None:
            return None
        try:
            if base == topics.EPISODE:
                return EpisodeInfo.from_json(m.data)
            if base == topics.GOAL:
                return codec.stamp_to_ns(m.header.stamp), codec.goal_position(m)
            return codec.flow_params(m)
        except ValueError as e:  # e.g. an episode message of another contract version
            raise BagError(f'{msg.topic} at log time {msg.log_ns}: {e}') from None

    def one(self, base: str, msg: BagMessage):
        """(stamp_ns, value) of a per-step message; None for an undecodable one."""
        fast = codec.fast_decode(base, msg.data)
        if fast is not None:
            return fast
        m = self.deserialize(msg)
        if m is None:
            return None
        return codec.stamp_to_ns(m.header.stamp), codec.decode(base, m)

    def many(self, base: str, msgs: Sequence[BagMessage], neighbours: int = 0
             ) -> tuple[np.ndarray, np.ndarray]:
        """Stamps and values (n, width) of many per-step messages of one topic, the
        undecodable ones left out. neighbours (PoseArray, read as objects): the first
        `neighbours` fleet-mates of each message, one holding fewer left out and counted."""
        if base == topics.NEIGHBOURS:
            return self._neighbours(msgs, neighbours)
        stamps, values, ok = codec.fast_decode_many(base, [m.data for m in msgs])
        for i in np.flatnonzero(~ok):  # another layout: one by one
            one = self.one(base, msgs[i])
            if one is not None:
                stamps[i], values[i] = one
                ok[i] = True
        return stamps[ok], values[ok]

    def _neighbours(self, msgs: Sequence[BagMessage], k: int) -> tuple[np.ndarray, np.ndarray]:
        stamps, values = np.zeros(len(msgs), np.int64), np.zeros((len(msgs), 2 * k))
        ok = np.zeros(len(msgs), bool)
        for i, msg in enumerate(msgs):
            m = self.deserialize(msg)  # a PoseArray: no fixed-layout fast path
            if m is None:
                continue
            one = codec.stamp_to_ns(m.header.stamp), codec.decode(topics.NEIGHBOURS, m)
            if len(one[1]) < 2 * k:
                self.undecodable[msg.topic] = self.undecodable.get(msg.topic, 0) + 1
                warnings.warn(f'{msg.topic} at log time {msg.log_ns} holds '
                              f'{len(one[1]) // 2} neighbours, the observations need {k} '
                              '(sim_node neighbours:=k)', stacklevel=4)
                continue
            stamps[i], values[i], ok[i] = one[0], one[1][:2 * k], True
        return stamps[ok], values[ok]

    def require(self, needed: Sequence[str]) -> None:
        missing = [t for t in needed if t not in self.topics]
        if missing:
            raise BagError(f'recording lacks the topics {missing} (under namespace '
                           f'{self.namespace or "/"})')


NEEDED_TOPICS = (topics.ODOM, topics.GOAL, topics.EPISODE, topics.CMD_APPLIED)


def replay_steps(messages: Iterable[BagMessage], needs: frozenset[str], namespace: str = ''
                 ) -> Iterator[Step | Applied]:
    """The steps (assembled readings, in stamp order) and applied commands of one robot in a
    recorded message stream. Raises BagError for a corrupt message, an episode message of
    another contract version, or a recording without the needed topics."""
    stream = RobotStream(namespace)
    assembler = ReadingAssembler(needs)
    sensors = {s.topic: name for name, s in SENSORS.items()}
    seen_odom: set[int] = set()
    for msg in messages:
        base = stream.base(msg.topic)
        if base is None:
            continue
        if base in (topics.EPISODE, topics.GOAL, topics.PARAMS):
            value = stream.latched(base, msg)
            if value is None:
                continue
            if base == topics.EPISODE:
                assembler.on_episode(value)
            elif base == topics.GOAL:
                assembler.on_goal(*value)
            else:
                assembler.on_params(value)
        elif base == topics.ODOM:
            one = stream.one(base, msg)
            if one is None:
                continue
            ns, position = one
            if ns in seen_odom:
                continue  # a lockstep resend of the same readings
            seen_odom.add(ns)
            assembler.on_odom(ns, position)
        elif base == topics.CMD_APPLIED:
            one = stream.one(base, msg)
            if one is not None:
                yield Applied(*one)
            continue
        elif base in sensors or (base == topics.NEIGHBOURS and NEIGHBOURS in needs):
            one = stream.one(base, msg)
            if one is None:
                continue
            assembler.on_sensor(sensors.get(base, NEIGHBOURS), *one)
        else:
            continue
        stream.messages += 1
        yield from assembler.pop_ready()
    stream.require(list(NEEDED_TOPICS) + sensor_topics(needs))


class _Columns:
    """Decoded readings of one per-step topic that no finished episode has taken yet."""

    def __init__(self) -> None:
        self.stamps: list[np.ndarray] = []
        self.values: list[np.ndarray] = []

    def add(self, stamps: np.ndarray, values: np.ndarray) -> None:
        if len(stamps):
            self.stamps.append(stamps)
            self.values.append(values)

    def sorted(self) -> tuple[np.ndarray, np.ndarray]:
        """All of them in stamp order, each stamp once (a lockstep resend repeats one)."""
        if not self.stamps:
            return np.zeros(0, np.int64), np.zeros((0, 1))
        stamps, values = np.concatenate(self.stamps), np.concatenate(self.values)
        stamps, first = np.unique(stamps, return_index=True)
        return stamps, values[first]

    def keep_after(self, stamps: np.ndarray, values: np.ndarray, end_ns: int) -> None:
        cut = np.searchsorted(stamps, end_ns, 'right')
        self.stamps, self.values = [stamps[cut:]], [values[cut:]]


def _at(stamps: np.ndarray, values: np.ndarray, want: np.ndarray):
    """values at the stamps `want`, or (None, index of the first one missing)."""
    i = np.minimum(np.searchsorted(stamps, want), max(len(stamps) - 1, 0))
    hit = stamps[i] == want if len(stamps) else np.zeros(len(want), bool)
    if not hit.all():
        return None, int(np.argmin(hit))
    return values[i], -1


class DatasetBuilder:
    """Transitions for each of `specs` from one robot's recorded message stream.

    feed() the messages (any number of calls), then result(). Memory holds the decoded
    columns of about one or two episodes, not the recording."""

    def __init__(self, specs: Sequence[ObservationSpec], namespace: str = '') -> None:
        self.specs = list(specs)
        self.needs = frozenset().union(*(s.needs for s in self.specs))
        self.stream = RobotStream(namespace)
        self.sensors = {SENSORS[n].topic: n for n in self.needs & SENSORS.keys()}
        self.neighbours = max(s.neighbours for s in self.specs) if self.specs else 0
        self.column_topics = [topics.ODOM, topics.CMD_APPLIED, *self.sensors,
                              *([topics.NEIGHBOURS] if self.neighbours else [])]
        self.rows: list[list[dict]] = [[] for _ in self.specs]
        self.report: dict = {'episodes_complete': 0, 'skipped': [], 'messages': 0}
        self.episodes: dict[int, EpisodeInfo] = {}  # start_ns -> info, not yet finished
        self.goals: dict[int, np.ndarray] = {}
        self.params: set[tuple[tuple[str, float], ...]] = set()  # params_key of each
        self.columns = {base: _Columns() for base in self.column_topics}
        self.pending: dict[str, list[BagMessage]] = {base: [] for base in self.column_topics}
        self.newest = {base: -1 for base in self.column_topics}  # newest stamp decoded
        self.queued = 0

    # ---------------------------------------------------------------- step 1: route
    def feed(self, messages: Iterable[BagMessage]) -> None:
        latched = (topics.EPISODE, topics.GOAL, topics.PARAMS)
        for msg in messages:
            base = self.stream.base(msg.topic)
            if base is None:
                continue
            if base in latched:
                self.report['messages'] += 1
                self._on_latched(base, msg)
            elif base in self.pending:
                self.report['messages'] += 1
                self.pending[base].append(msg)
                self.queued += 1
                if self.queued >= BATCH:
                    self._decode_pending()
                    self._finish_ready()

    def _on_latched(self, base: str, msg: BagMessage) -> None:
        value = self.stream.latched(base, msg)
        if value is None:
            return
        if base == topics.EPISODE:
            self.episodes[value.start_ns] = value
        elif base == topics.GOAL:
            self.goals[value[0]] = value[1]
        else:
            self.params.add(params_key(value))

    # ---------------------------------------------------------------- step 2: decode
    def _decode_pending(self) -> None:
        for base, msgs in self.pending.items():
            if not msgs:
                continue
            stamps, values = self.stream.many(base, msgs, self.neighbours)
            self.columns[base].add(stamps, values)
            if len(stamps):
                self.newest[base] = max(self.newest[base], int(stamps.max()))
            msgs.clear()
        self.queued = 0

    # ---------------------------------------------------------------- step 3: cut episodes
    def _finish_ready(self) -> None:
        """Cut the episodes every topic they read has passed. A topic that stopped or was
        never recorded would hold an episode forever: a whole episode later it is cut
        anyway, and _episode names what is missing."""
        ready = []
        for start in sorted(self.episodes):
            info = self.episodes[start]
            end = info.end_ns
            passed = all(self.newest[b] >= end - (info.dt_ns if b == topics.CMD_APPLIED else 0)
                         for b in self.column_topics)
            if passed or self.newest[topics.ODOM] >= end + info.horizon * info.dt_ns:
                ready.append(info)
        if ready:
            self._finish(ready)

    def _finish(self, ready: list[EpisodeInfo]) -> None:
        cols = {base: self.columns[base].sorted() for base in self.column_topics}
        for info in ready:
            self._episode(info, cols)
            del self.episodes[info.start_ns]
        end = max(i.end_ns for i in ready)
        for base, (stamps, values) in cols.items():
            self.columns[base].keep_after(stamps, values, end)

    def _skip(self, info: EpisodeInfo, reason: str) -> None:
        self.report['skipped'].append({'episode': info.index, 'reason': reason})
        warnings.warn(f'episode {info.index} skipped: {reason}', stacklevel=5)

    # ---------------------------------------------------------------- step 4: transitions
    def _episode(self, info: EpisodeInfo, cols: dict) -> None:
        horizon, start = info.horizon, info.start_ns
        stamps, pos = cols[topics.ODOM]
        lo, hi = np.searchsorted(stamps, [start, info.end_ns + 1])
        off = stamps[lo:hi] - start
        on_grid = off % info.dt_ns == 0
        ks, pos = off[on_grid] // info.dt_ns, pos[lo:hi][on_grid]
        if len(ks) == 0:
            return self._skip(info, 'no odom recorded')
        if ks[0] != 0:
            return self._skip(info, f'recording starts at step {ks[0]}')
        if len(ks) != horizon + 1:
            gap = np.flatnonzero(ks != np.arange(len(ks)))
            return self._skip(info, f'missing step {gap[0]}' if len(gap)
                              else f'cut short after step {ks[-1]} of {horizon}')
        if start not in self.goals:
            return self._skip(info, 'no goal_pose')
        if 'params' in self.needs and params_key(info.params) not in self.params:
            return self._skip(info, 'no flow/params')
        step_ns = start + np.arange(horizon + 1) * info.dt_ns
        n = horizon + 1
        sensed = {name: np.zeros((n, s.channels)) for name, s in SENSORS.items()}
        for topic, name in self.sensors.items():
            sensed[name], missing = _at(*cols[topic], step_ns)
            if sensed[name] is None:
                return self._skip(info, f'no {topic} for step {missing}')
        near = None
        if self.neighbours:
            near, missing = _at(*cols[topics.NEIGHBOURS], step_ns)
            if near is None:
                return self._skip(info, f'no {topics.NEIGHBOURS} for step {missing}')
        acts, missing = _at(*cols[topics.CMD_APPLIED], step_ns[:-1])
        if acts is None:
            return self._skip(info, f'no cmd_vel/applied for step {missing}')
        named = [(topics.ODOM, pos, step_ns), (topics.CMD_APPLIED, acts, step_ns[:-1])]
        named += [(topic, sensed[name], step_ns) for topic, name in self.sensors.items()]
        if near is not None:
            named.append((topics.NEIGHBOURS, near, step_ns))
        for topic, values, stamps in named:
            bad = ~np.isfinite(values).reshape(len(values), -1).all(1)
            if bad.any():
                k = int(np.argmax(bad))
                return self._skip(info, f'non-finite {topic} at stamp {int(stamps[k])} '
                                        f'(step {k})')
        if not np.isfinite(self.goals[start]).all() or not all(
                np.isfinite([*info.param_values, *info.goal])):
            return self._skip(info, 'non-finite goal or flow parameters')
        readings = Readings(
            t=np.arange(n) * info.dt, position=pos, goal=np.repeat(self.goals[start][None], n, 0),
            sensors=sensed, params={k: np.full(n, v) for k, v in info.params}, neighbours=near)
        terms = reward_terms(pos[1:], np.repeat(np.array(info.goal)[None], horizon, 0), acts)
        obs = [episode_observations(spec, readings).astype(np.float32) for spec in self.specs]
        for spec, ob in zip(self.specs, obs):
            bad = ~np.isfinite(ob).all(1)
            if bad.any() or not np.isfinite(terms.reward).all():
                k = int(np.argmax(bad)) if bad.any() else -1
                return self._skip(info, f'readings beyond float32 range at step {k} '
                                        f'({spec.kind} observation)')
        for i, ob in enumerate(obs):
            self.rows[i].append({'obs': ob[:-1], 'next_obs': ob[1:], 'action': acts,
                                 'reward': terms.reward, 'episode': np.full(horizon, info.index),
                                 'k': np.arange(horizon)})
        self.report['episodes_complete'] += 1

    # ---------------------------------------------------------------- step 5: result
    def result(self) -> tuple[list[Transitions], dict]:
        """The transitions of every spec, and the report (episodes complete and skipped,
        messages read, topics seen). Raises BagError if a needed topic was never seen."""
        self._decode_pending()
        self.stream.require(list(NEEDED_TOPICS) + sensor_topics(self.needs))
        if self.episodes:
            self._finish([self.episodes[s] for s in sorted(self.episodes)])
        out = []
        for spec, r in zip(self.specs, self.rows):
            def cat(key, dim=None):
                if r:
                    return np.concatenate([x[key] for x in r])
                return np.zeros((0,) if dim is None else (0, dim))
            n = sum(len(x['reward']) for x in r)
            truncated = np.concatenate([np.arange(len(x['reward'])) == len(x['reward']) - 1
                                        for x in r]) if r else np.zeros(0, bool)
            out.append(Transitions(spec, cat('obs', spec.dim).astype(np.float32),
                                   cat('action', 2), cat('reward'),
                                   cat('next_obs', spec.dim).astype(np.float32),
                                   np.zeros(n, bool), truncated,
                                   cat('episode').astype(np.int64), cat('k').astype(np.int64)))
        report = dict(self.report, topics=sorted(self.stream.topics),
                      undecodable=dict(self.stream.undecodable))
        return out, report


def build_transitions(messages: Iterable[BagMessage], specs: Sequence[ObservationSpec],
                      namespace: str = '') -> tuple[list[Transitions], dict]:
    """Transitions for each spec from one recorded message stream (one robot)."""
    builder = DatasetBuilder(specs, namespace)
    builder.feed(messages)
    return builder.result()
