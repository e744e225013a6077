"""Recorded runs -> transitions (pure; no rclpy).

read_messages() streams (topic, log time, message) from rosbag2 MCAP bags, record by record,
so a recording larger than memory converts; it tolerates a file cut short by a killed
recorder (the complete chunks are read, a warning names what was lost). build_transitions()
turns the stream into transitions for any number of observation specs at once: the per-step
topics decoded in numpy batches into stamp-sorted columns, each episode cut out of them with
the env's observation layout (episode_observations, one pass per episode) and the env's
reward function. recorded_steps() replays the stream step by step through the same
ReadingAssembler as policy_node (`gyre viz BAG`).
"""
from __future__ import annotations

import dataclasses
import functools
import pathlib
import struct
import warnings
from typing import Iterable, Iterator, NamedTuple, Sequence

import numpy as np
from rosbags.typesys import Stores, get_typestore

from gyre_agent.assembler import ReadingAssembler, Step
from gyre_agent.conversions import (DECODERS, EpisodeInfo, fast_decode, fast_decode_many,
                                    flow_params, flow_velocity, flow_vorticity, goal_position,
                                    odom_position, stamp_to_ns, twist_command)
from gyre_agent.observations import ObservationSpec, Readings, episode_observations
from gyre_sim.reward import reward_terms

TOPICS = {
    'clock': 'rosgraph_msgs/msg/Clock',
    'odom': 'nav_msgs/msg/Odometry',
    'goal_pose': 'geometry_msgs/msg/PoseStamped',
    'flow/velocity': 'geometry_msgs/msg/Vector3Stamped',
    'flow/vorticity': 'geometry_msgs/msg/Vector3Stamped',
    'flow/params': 'std_msgs/msg/Float64MultiArray',
    'episode': 'std_msgs/msg/String',
    'cmd_vel': 'geometry_msgs/msg/Twist',
    'cmd_vel/stamped': 'geometry_msgs/msg/TwistStamped',
    'cmd_vel/applied': 'geometry_msgs/msg/TwistStamped',
}
LATCHED_TOPICS = frozenset({'goal_pose', 'flow/params', 'episode'})
NEEDED_TOPICS = ('odom', 'goal_pose', 'episode', 'cmd_vel/applied')
MAGIC = b'\x89MCAP0\r\n'


@functools.lru_cache(maxsize=1)
def typestore():
    """The Jazzy message types (built once per process: rosbags generates code for them)."""
    return get_typestore(Stores.ROS2_JAZZY)


class BagError(ValueError):
    """A recording that cannot be converted, naming the file and the reason."""


class BagMessage(NamedTuple):
    topic: str
    log_ns: int
    msgtype: str
    data: bytes


def bag_files(paths: Iterable[str | pathlib.Path]) -> list[pathlib.Path]:
    """MCAP files of bags (a bag dir, a folder of split parts, or .mcap files), in order."""
    out: list[pathlib.Path] = []
    for p in map(pathlib.Path, paths):
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            files = sorted(p.rglob('*.mcap'))
            if not files:
                raise BagError(f'{p}: no .mcap file in this directory (sqlite3 bags are not '
                               f'supported; record with -s mcap)')
            out.extend(files)
        else:
            raise BagError(f'{p}: no such bag')
    return out


def _u16(b, o):
    return struct.unpack_from('<H', b, o)[0], o + 2


def _u32(b, o):
    return struct.unpack_from('<I', b, o)[0], o + 4


def _u64(b, o):
    return struct.unpack_from('<Q', b, o)[0], o + 8


def _str(b, o):
    n, o = _u32(b, o)
    return bytes(b[o:o + n]).decode(), o + n


def _decompress(kind: str, data: bytes, size: int, path) -> bytes:
    if kind == '':
        return data
    if kind == 'zstd':
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[no-redef]
        return zstd.decompress(data)
    if kind == 'lz4':
        from lz4.frame import decompress
        return decompress(data)
    raise BagError(f'{path}: unsupported chunk compression {kind!r}')


def read_mcap(path: pathlib.Path) -> Iterator[BagMessage]:
    """Messages of one MCAP file in file order; stops at a truncated record with a warning."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, 'rb') as f:
        head = f.read(8)
        if head != MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic {head!r})')
        while True:
            hdr = f.read(9)
            if len(hdr) == 0:
                warnings.warn(f'{path}: file ends without an MCAP footer (recorder killed?); '
                              f'read all complete records', stacklevel=2)
                return
            if len(hdr) < 9:
                warnings.warn(f'{path}: truncated record header at the end: lost the '
                              f'unfinished chunk (messages after the last complete one)',
                              stacklevel=2)
                return
            op, length = hdr[0], struct.unpack_from('<Q', hdr, 1)[0]
            if op == 0x02:  # footer: the end
                return
            body = f.read(length)
            if len(body) < length:
                warnings.warn(f'{path}: truncated record (opcode {op:#x}, {len(body)} of '
                              f'{length} bytes): lost the unfinished chunk', stacklevel=2)
                return
            if op == 0x06:  # chunk
                o = 16
                usize, o = _u64(body, o)
                _, o = _u32(body, o)
                comp, o = _str(body, o)
                n, o = _u64(body, o)
                records = _decompress(comp, bytes(body[o:o + n]), usize, path)
                yield from _records(records, schemas, channels, path)
            elif op in (0x03, 0x04, 0x05):
                yield from _records(hdr + body, schemas, channels, path)


_RECORD = struct.Struct('<BQ')
_MESSAGE = struct.Struct('<BQHIQ')  # opcode, length, channel, sequence, log time


def _records(buf: bytes, schemas, channels, path) -> Iterator[BagMessage]:
    o, size = 0, len(buf)
    record, message = _RECORD.unpack_from, _MESSAGE.unpack_from
    routes: dict[int, tuple[str, str]] = {}
    while o + 9 <= size:
        if buf[o] == 0x05 and o + 31 <= size:  # a message: most records, one unpack
            _, length, cid, _, log_ns = message(buf, o)
            e = o + 9 + length
            if e > size or length < 22:
                raise BagError(f'{path}: corrupt chunk (message record of {length} bytes)')
            try:
                topic, msgtype = routes[cid]
            except KeyError:
                if cid not in channels:
                    raise BagError(f'{path}: message on unknown channel {cid}') from None
                topic, msgtype = routes[cid] = channels[cid]
            yield BagMessage(topic, log_ns, msgtype, buf[o + 31:e])
            o = e
            continue
        op, length = record(buf, o)
        s = o + 9
        e = s + length
        if e > size:
            raise BagError(f'{path}: corrupt chunk (record overruns it)')
        if op == 0x03:
            sid, p = _u16(buf, s)
            name, p = _str(buf, p)
            schemas[sid] = name
        elif op == 0x04:
            cid, p = _u16(buf, s)
            sid, p = _u16(buf, p)
            topic, p = _str(buf, p)
            channels[cid] = (topic, schemas.get(sid, ''))
            routes.pop(cid, None)
        elif op == 0x05:  # shorter than its fixed fields
            raise BagError(f'{path}: corrupt chunk (message record of {length} bytes)')
        o = e


def read_messages(paths: Iterable[str | pathlib.Path]) -> Iterator[BagMessage]:
    for path in bag_files(paths):
        yield from read_mcap(path)


# ----------------------------------------------------------------------------- transitions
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


def recorded_steps(messages: Iterable[BagMessage], needs: frozenset[str], namespace: str = '',
                   report: dict | None = None) -> Iterator[Step | Applied]:
    """The steps (assembled readings, in stamp order) and applied commands of one robot in a
    recorded message stream. Raises BagError for a corrupt message, an episode message of
    another contract version, or a recording without the needed topics."""
    ts = typestore()
    prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
    assembler = ReadingAssembler(needs)
    needed_topics = list(NEEDED_TOPICS) + [f'flow/{n}' for n in sorted(needs)]
    report = {} if report is None else report
    report.setdefault('messages', 0)
    topics = report.setdefault('topics', set())
    applied: list[Applied] = []
    decoders = {
        'episode': lambda m: assembler.on_episode(EpisodeInfo.from_json(m.data)),
        'goal_pose': lambda m: assembler.on_goal(stamp_to_ns(m.header.stamp), goal_position(m)),
        'flow/params': lambda m: assembler.on_params(*flow_params(m)),
        'flow/velocity': lambda m: assembler.on_velocity(stamp_to_ns(m.header.stamp),
                                                         flow_velocity(m)),
        'flow/vorticity': lambda m: assembler.on_vorticity(stamp_to_ns(m.header.stamp),
                                                           flow_vorticity(m)),
        'odom': lambda m: assembler.on_odom(stamp_to_ns(m.header.stamp), odom_position(m)),
        'cmd_vel/applied': lambda m: applied.append(Applied(stamp_to_ns(m.header.stamp),
                                                            twist_command(m))),
    }
    fast_sinks = {'odom': assembler.on_odom, 'flow/velocity': assembler.on_velocity,
                  'flow/vorticity': assembler.on_vorticity,
                  'cmd_vel/applied': lambda ns, u: applied.append(Applied(ns, u))}
    seen_odom: set[int] = set()
    routes: dict[str, tuple] = {}  # topic -> (base name, decoder, fast sink): one lookup each
    count = 0
    for msg in messages:
        try:
            base, dec, sink = routes[msg.topic]
        except KeyError:
            base = msg.topic[len(prefix):] if msg.topic.startswith(prefix) else None
            if base is not None:
                topics.add(base)
            base, dec, sink = routes[msg.topic] = (base, decoders.get(base),
                                                   fast_sinks.get(base))
        if dec is None:
            continue
        count += 1
        fast = fast_decode(base, msg.data) if sink is not None else None
        if fast is not None:
            ns, value = fast
            if base == 'odom':
                if ns in seen_odom:
                    continue  # a lockstep resend of the same readings
                seen_odom.add(ns)
            sink(ns, value)
        else:
            try:
                m = ts.deserialize_cdr(msg.data, msg.msgtype)
            except Exception as e:  # noqa: BLE001 - any decoding failure is a corrupt message
                raise BagError(f'corrupt {msg.topic} message at log time {msg.log_ns}: '
                               f'{type(e).__name__}') from None
            if base == 'odom':
                ns = stamp_to_ns(m.header.stamp)
                if ns in seen_odom:
                    continue  # a lockstep resend of the same readings
                seen_odom.add(ns)
            try:
                dec(m)
            except ValueError as e:  # e.g. an episode message of another contract version
                raise BagError(f'{msg.topic} at log time {msg.log_ns}: {e}') from None
        if applied:
            yield from applied
            applied.clear()
        yield from assembler.pop_ready()
    report['messages'] += count
    missing = [t for t in needed_topics if t not in topics]
    if missing:
        raise BagError(f'recording lacks the topics {missing} (under namespace '
                       f'{namespace or "/"})')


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
            return np.zeros(0, np.int64), np.zeros(0)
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


COLUMN_TOPICS = ('odom', 'flow/velocity', 'flow/vorticity', 'cmd_vel/applied')
BATCH = 8192
"""Messages decoded per numpy pass."""


def build_transitions(messages: Iterable[BagMessage], specs: Sequence[ObservationSpec],
                      namespace: str = '') -> tuple[list[Transitions], dict]:
    """Transitions for each spec from one recorded message stream (one robot).

    Columnar: the per-step topics are decoded BATCH messages at a time (fast_decode_many),
    kept as stamp-sorted columns, and an episode is cut out of them once every topic it reads
    has passed its last step (or odom is a whole episode past it), so memory holds the
    decoded columns of about one or two episodes, not the recording. Episodes with a missing
    step, reading or applied command, or cut short, are skipped whole (named in the report
    and in a warning): never a partial episode treated as whole.
    """
    ts = typestore()
    needs = frozenset().union(*(s.needs for s in specs))
    prefix = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
    rows: list[list[dict]] = [[] for _ in specs]
    report = {'episodes_complete': 0, 'skipped': [], 'messages': 0, 'topics': set()}
    topics = report['topics']
    episodes: dict[int, EpisodeInfo] = {}  # start_ns -> info, not yet finished
    goals: dict[int, np.ndarray] = {}
    params: set[tuple[float, float, float]] = set()
    columns = {base: _Columns() for base in COLUMN_TOPICS}
    pending: dict[str, list[BagMessage]] = {base: [] for base in COLUMN_TOPICS}
    newest = {base: -1 for base in COLUMN_TOPICS}  # newest stamp decoded per topic
    read = ['odom', 'cmd_vel/applied'] + [f'flow/{n}' for n in ('velocity', 'vorticity')
                                          if n in needs]

    def decode(msg: BagMessage):
        try:
            return ts.deserialize_cdr(msg.data, msg.msgtype)
        except Exception as e:  # noqa: BLE001 - any decoding failure is a corrupt message
            raise BagError(f'corrupt {msg.topic} message at log time {msg.log_ns}: '
                           f'{type(e).__name__}') from None

    def on_latched(base: str, msg: BagMessage) -> None:
        m = decode(msg)
        try:
            if base == 'episode':
                info = EpisodeInfo.from_json(m.data)
                episodes[info.start_ns] = info
            elif base == 'goal_pose':
                goals[stamp_to_ns(m.header.stamp)] = goal_position(m)
            else:
                params.add(flow_params(m))
        except ValueError as e:  # e.g. an episode message of another contract version
            raise BagError(f'{msg.topic} at log time {msg.log_ns}: {e}') from None

    def decode_pending() -> None:
        for base, msgs in pending.items():
            if not msgs:
                continue
            stamps, values, ok = fast_decode_many(base, [m.data for m in msgs])
            for i in np.flatnonzero(~ok):  # another layout: one by one
                m = decode(msgs[i])
                stamps[i], values[i] = stamp_to_ns(m.header.stamp), DECODERS[base](m)
            columns[base].add(stamps, values)
            newest[base] = max(newest[base], int(stamps.max()))
            msgs.clear()

    def skip(info: EpisodeInfo, reason: str) -> None:
        report['skipped'].append({'episode': info.index, 'reason': reason})
        warnings.warn(f'episode {info.index} skipped: {reason}', stacklevel=4)

    def finish(ready: list[EpisodeInfo]) -> None:
        cols = {base: columns[base].sorted() for base in COLUMN_TOPICS}
        for info in ready:
            finish_one(info, cols)
            del episodes[info.start_ns]
        end = max(i.start_ns + i.horizon * i.dt_ns for i in ready)
        for base, (stamps, values) in cols.items():
            columns[base].keep_after(stamps, values, end)

    def finish_one(info: EpisodeInfo, cols: dict) -> None:
        horizon, start = info.horizon, info.start_ns
        stamps, pos = cols['odom']
        lo, hi = np.searchsorted(stamps, [start, start + horizon * info.dt_ns + 1])
        off = stamps[lo:hi] - start
        on_grid = off % info.dt_ns == 0
        ks, pos = off[on_grid] // info.dt_ns, pos[lo:hi][on_grid]
        if len(ks) == 0:
            return skip(info, 'no odom recorded')
        if ks[0] != 0:
            return skip(info, f'recording starts at step {ks[0]}')
        if len(ks) != horizon + 1:
            gap = np.flatnonzero(ks != np.arange(len(ks)))
            return skip(info, f'missing step {gap[0]}' if len(gap)
                        else f'cut short after step {ks[-1]} of {horizon}')
        if start not in goals:
            return skip(info, 'no goal_pose')
        if 'params' in needs and (info.A, info.eps, info.omega) not in params:
            return skip(info, 'no flow/params')
        step_ns = start + np.arange(horizon + 1) * info.dt_ns
        sensed = {}
        for name in ('velocity', 'vorticity'):
            if name in needs:
                sensed[name], missing = _at(*cols[f'flow/{name}'], step_ns)
                if sensed[name] is None:
                    return skip(info, f'no flow/{name} for step {missing}')
        acts, missing = _at(*cols['cmd_vel/applied'], step_ns[:-1])
        if acts is None:
            return skip(info, f'no cmd_vel/applied for step {missing}')
        n = horizon + 1
        readings = Readings(
            t=np.arange(n) * info.dt, position=pos, goal=np.repeat(goals[start][None], n, 0),
            velocity=sensed.get('velocity', np.zeros((n, 2))),
            vorticity=sensed.get('vorticity', np.zeros(n)), A=np.full(n, info.A),
            eps=np.full(n, info.eps), omega=np.full(n, info.omega))
        terms = reward_terms(pos[1:], np.repeat(np.array(info.goal)[None], horizon, 0), acts)
        for i, spec in enumerate(specs):
            ob = episode_observations(spec, readings).astype(np.float32)
            rows[i].append({'obs': ob[:-1], 'next_obs': ob[1:], 'action': acts,
                            'reward': terms.reward, 'episode': np.full(horizon, info.index),
                            'k': np.arange(horizon)})
        report['episodes_complete'] += 1

    def finish_ready() -> None:
        # Each topic is recorded in stamp order, but the topics interleave loosely (a
        # recorder takes them topic by topic, hundreds of messages apart): an episode is done
        # once every topic it reads has passed its last step. A topic that stopped or was
        # never recorded would hold it forever: a whole episode later it is cut anyway, and
        # finish_one names what is missing.
        ready = []
        for start in sorted(episodes):
            info = episodes[start]
            end = start + info.horizon * info.dt_ns  # stamp of the final readings
            passed = all(newest[b] >= end - (info.dt_ns if b == 'cmd_vel/applied' else 0)
                         for b in read)
            if passed or newest['odom'] >= end + info.horizon * info.dt_ns:
                ready.append(info)
        if ready:
            finish(ready)

    routes: dict[str, str | None] = {}  # topic -> base name of a topic read here, else None
    count = queued = 0
    for msg in messages:
        try:
            base = routes[msg.topic]
        except KeyError:
            base = msg.topic[len(prefix):] if msg.topic.startswith(prefix) else None
            if base is not None:
                topics.add(base)
            base = routes[msg.topic] = (base if base in COLUMN_TOPICS or base in LATCHED_TOPICS
                                        else None)
        if base is None:
            continue
        count += 1
        if base in LATCHED_TOPICS:
            on_latched(base, msg)
            continue
        pending[base].append(msg)
        queued += 1
        if queued >= BATCH:
            decode_pending()
            finish_ready()
            queued = 0
    decode_pending()
    report['messages'] = count
    missing = [t for t in list(NEEDED_TOPICS) + [f'flow/{n}' for n in sorted(needs)]
               if t not in topics]
    if missing:
        raise BagError(f'recording lacks the topics {missing} (under namespace '
                       f'{namespace or "/"})')
    if episodes:
        finish([episodes[s] for s in sorted(episodes)])
    out = []
    for i, spec in enumerate(specs):
        r = rows[i]
        cat = (lambda key, dim=None: np.concatenate([x[key] for x in r]) if r else
               np.zeros((0,) if dim is None else (0, dim)))
        n = sum(len(x['reward']) for x in r)
        truncated = np.concatenate([np.arange(len(x['reward'])) == len(x['reward']) - 1
                                    for x in r]) if r else np.zeros(0, bool)
        out.append(Transitions(spec, cat('obs', spec.dim).astype(np.float32), cat('action', 2),
                               cat('reward'), cat('next_obs', spec.dim).astype(np.float32),
                               np.zeros(n, bool), truncated, cat('episode').astype(np.int64),
                               cat('k').astype(np.int64)))
    report['topics'] = sorted(report['topics'])
    return out, report

