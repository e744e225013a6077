"""Message <-> numpy conversions of the contract (pure; no rclpy), both directions.

- Message objects: builders for the simulator's messages and decoders that read fields by
  name, so they accept rclpy messages and the objects rosbags deserialises from recordings.
- Raw CDR: the per-step messages (clock, odom, sensor readings, commands) written into
  templates built once (`CdrTemplate`; byte-equal to rclpy's serialization, tested) and read
  straight from the bytes at computed offsets (`fast_decode`, and `fast_decode_many` for many
  messages of one topic at once), without message objects on the hot path (an Odometry
  costs tens of microseconds to build).

Topics are named by their contract name ('odom', 'cmd_vel/applied', a sensor's topic such as
'flow/velocity'); 'odom/state' reads odom for position and ground velocity together.
"""
from __future__ import annotations

import functools
import struct
from typing import Any

import numpy as np
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from gyre_agent.contract import sensors as sensor_table
from gyre_agent.contract.constants import NS_PER_S
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.readings import neighbour_features

FRAME_ID = 'odom'
"""Default frame of odometry, goal, readings and commands (REP 105)."""
CHILD_FRAME_ID = 'base_link'
"""Default frame of the robot (odom.child_frame_id)."""


class DecodeError(ValueError):
    """A message that cannot be decoded as its topic's type (names the topic)."""


# ----------------------------------------------------------------------------- stamps
def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def split_stamp(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec) of builtin_interfaces/Time, or a ValueError
    when it does not fit (sec is int32)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if not 0 <= sec < 2**31:
        raise ValueError(f'stamp {ns} ns does not fit builtin_interfaces/Time')
    return sec, nanosec


def fill_stamp(stamp: Any, ns: int) -> Any:
    stamp.sec, stamp.nanosec = split_stamp(ns)
    return stamp


# ----------------------------------------------------------------------------- objects
def odom_position(msg: Any) -> np.ndarray:
    p = msg.pose.pose.position
    return np.array([p.x, p.y])


def odom_ground_velocity(msg: Any) -> np.ndarray:
    v = msg.twist.twist.linear
    return np.array([v.x, v.y])


def goal_position(msg: Any) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y])


def sensor_value(sensor: sensor_table.Sensor, msg: Any) -> np.ndarray:
    """A sensor's reading (channels,) from its Vector3Stamped."""
    return np.array([getattr(msg.vector, f) for f in sensor.fields], dtype=np.float64)


def neighbour_offsets(msg: Any) -> np.ndarray:
    """neighbours (PoseArray) -> the fleet-mates' offsets (2k,): dx, dy per pose, in order."""
    return np.array([c for p in msg.poses for c in (p.position.x, p.position.y)],
                    dtype=np.float64)


LEGACY_PARAM_LABEL = 'A,omega,eps'
"""The layout of recordings of the earliest builds, which had no label: the double gyre's
vector in this order."""


def flow_params(msg: Any, names: tuple[str, ...] | None = None
                ) -> tuple[tuple[str, float], ...]:
    """flow/params -> the flow's vector as (name, value) pairs, named by the layout label
    ('A,eps,omega' for the double gyre; no label: LEGACY_PARAM_LABEL), in the order of
    `names` when given (the episode's parameters: a ValueError unless the label holds the
    same names)."""
    data = list(msg.data)
    dims = list(getattr(msg.layout, 'dim', []) or [])
    label = dims[0].label if dims else LEGACY_PARAM_LABEL
    got = tuple(label.split(',')) if label else ()
    if len(set(got)) != len(got) or len(data) != len(got) or (
            names is not None and sorted(got) != sorted(names)):
        want = f' {list(names)}' if names is not None else ''
        raise ValueError(f'flow/params must hold the flow\'s parameters{want} named in its '
                         f'layout, got {len(data)} values labelled {label!r}')
    by_name = dict(zip(got, map(float, data)))
    return tuple((n, by_name[n]) for n in (names if names is not None else got))


# ----------------------------------------------------------------------------- fleet batches
# fleet/readings and fleet/cmd (sim_node and policy_node fleet_topic:=true): one
# Float64MultiArray per step for a whole fleet. data[0:2] is the stamp (sec, nanosec, exact
# in float64), then an (N, F) row-major block: dim[0] 'robot' (N rows), dim[1] labelled with
# the F field names.

def fleet_fields(neighbours: int = 0) -> tuple[str, ...]:
    """The columns of fleet/readings: the robot's position, every sensor's features in the
    sensor table's order, then with sim_node neighbours:=k the k nearest fleet-mates'
    offsets (n1_dx, n1_dy, ...)."""
    return ('x', 'y') + tuple(f for s in sensor_table.SENSORS.values()
                              for f in s.features) + neighbour_features(neighbours)


def fleet_readings_msg(stamp_ns: int, positions: np.ndarray, sensors: dict[str, np.ndarray],
                       neighbours: np.ndarray | None = None) -> Float64MultiArray:
    """fleet/readings of a step: positions (N, 2), every sensor's readings (N, channels) and
    the neighbours' offsets (N, 2k) when given."""
    blocks = [positions, *(sensors[name] for name in sensor_table.SENSORS)]
    k = 0 if neighbours is None else neighbours.shape[1] // 2
    if k:
        blocks.append(neighbours)
    return fleet_batch_msg(stamp_ns, fleet_fields(k), np.concatenate(blocks, 1))


def fleet_readings(msg: Any) -> tuple[int, np.ndarray, dict[str, np.ndarray],
                                      np.ndarray | None]:
    """fleet/readings -> (stamp_ns, positions (N, 2), sensor name -> (N, channels),
    neighbours' offsets (N, 2k) or None), or a ValueError naming what does not fit."""
    ns, names, rows = fleet_batch(msg)
    base = fleet_fields()
    k = (len(names) - len(base)) // 2
    if k < 0 or names != base + neighbour_features(k):
        raise ValueError(f'fleet/readings columns {list(names)} are not {list(base)} '
                         'followed by n1_dx, n1_dy, ... (neighbours)')
    sensors, col = {}, 2
    for name, sensor in sensor_table.SENSORS.items():
        sensors[name] = rows[:, col:col + sensor.channels]
        col += sensor.channels
    return ns, rows[:, :2], sensors, rows[:, col:] if k else None


def fleet_batch_msg(stamp_ns: int, fields: tuple[str, ...],
                    values: np.ndarray) -> Float64MultiArray:
    values = np.asarray(values, dtype=np.float64)
    n, f = values.shape
    msg = Float64MultiArray()
    sec, nanosec = split_stamp(stamp_ns)
    msg.layout.dim = [MultiArrayDimension(label='robot', size=n, stride=n * f),
                      MultiArrayDimension(label=','.join(fields), size=f, stride=f)]
    msg.layout.data_offset = 2
    msg.data = np.concatenate([[sec, nanosec], values.ravel()]).tolist()
    return msg


def fleet_batch(msg: Any, fields: tuple[str, ...] | None = None
                ) -> tuple[int, tuple[str, ...], np.ndarray]:
    """A fleet batch -> (stamp_ns, field names, (N, F) values), or a ValueError naming what
    does not fit (when `fields` is given, the columns must be those)."""
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    if len(dims) != 2 or msg.layout.data_offset != 2 or dims[0].label != 'robot':
        raise ValueError('a fleet batch has dims [robot, fields] after a 2-value stamp')
    n, f = int(dims[0].size), int(dims[1].size)
    names = tuple(dims[1].label.split(','))
    if len(names) != f or len(data) != 2 + n * f or (fields is not None and names != fields):
        want = f' {list(fields)}' if fields is not None else ''
        raise ValueError(f'a fleet batch of {n} x {f} values{want} labelled '
                         f'{dims[1].label!r} holds {len(data)} numbers')
    sec, nanosec = data[0], data[1]
    if not (0 <= sec < 2**31 and 0 <= nanosec < NS_PER_S and sec == int(sec)
            and nanosec == int(nanosec)):
        raise ValueError(f'a fleet batch stamp ({sec}, {nanosec}) is not a time')
    return int(sec) * NS_PER_S + int(nanosec), names, data[2:].reshape(n, f)


FLEET_CMD_FIELDS = ('robot', 'u_x', 'u_y')
"""The columns of fleet/cmd: the robot's index in the fleet, then its command (m/s)."""


def twist_command(msg: Any) -> np.ndarray:
    """geometry_msgs/Twist (or TwistStamped) -> (u_x, u_y) in m/s."""
    lin = msg.twist.linear if hasattr(msg, 'twist') else msg.linear
    return np.array([lin.x, lin.y])


def fill_twist(msg: Any, u: np.ndarray) -> Any:
    """Write (u_x, u_y) into a Twist (or TwistStamped); the other components are zero."""
    twist = msg.twist if hasattr(msg, 'twist') else msg
    twist.linear.x = float(u[0])
    twist.linear.y = float(u[1])
    twist.linear.z = 0.0
    twist.angular.x = twist.angular.y = twist.angular.z = 0.0
    return msg


def clock_msg(ns: int) -> Clock:
    msg = Clock()
    fill_stamp(msg.clock, ns)
    return msg


def odom_msg(ns: int, position: np.ndarray, ground_velocity: np.ndarray,
             frame_id: str = FRAME_ID, child_frame_id: str = CHILD_FRAME_ID) -> Odometry:
    msg = Odometry()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(position[0])
    msg.pose.pose.position.y = float(position[1])
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x = float(ground_velocity[0])
    msg.twist.twist.linear.y = float(ground_velocity[1])
    return msg


def goal_msg(ns: int, goal: np.ndarray, frame_id: str = FRAME_ID) -> PoseStamped:
    msg = PoseStamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x = float(goal[0])
    msg.pose.position.y = float(goal[1])
    msg.pose.orientation.w = 1.0
    return msg


def sensor_msg(sensor: sensor_table.Sensor, ns: int, value: np.ndarray,
               frame_id: str = FRAME_ID) -> Vector3Stamped:
    msg = Vector3Stamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = frame_id
    for f, v in zip(sensor.fields, np.atleast_1d(value)):
        setattr(msg.vector, f, float(v))
    return msg


def flow_params_msg(params: tuple[tuple[str, float], ...]) -> Float64MultiArray:
    """The flow's parameter vector, its names as the layout label ('A,eps,omega')."""
    msg = Float64MultiArray()
    n = len(params)
    msg.layout.dim = [MultiArrayDimension(label=','.join(k for k, _ in params), size=n,
                                          stride=n)]
    msg.data = [float(v) for _, v in params]
    return msg


def episode_msg(info: EpisodeInfo) -> String:
    return String(data=info.to_json())


def neighbours_msg(ns: int, offsets: np.ndarray, frame_id: str = CHILD_FRAME_ID) -> PoseArray:
    """The neighbours message as an object (Encoder.neighbours writes its bytes)."""
    msg = PoseArray()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = frame_id
    for dx, dy in np.asarray(offsets, dtype=np.float64).reshape(-1, 2).tolist():
        pose = Pose()
        pose.position.x, pose.position.y = dx, dy
        msg.poses.append(pose)
    return msg


def twist_stamped_msg(ns: int, u: np.ndarray, frame_id: str = FRAME_ID) -> TwistStamped:
    msg = TwistStamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = frame_id
    return fill_twist(msg, u)


# ----------------------------------------------------------------------------- raw CDR
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_XY = struct.Struct('<dd')
_XYZ = struct.Struct('<ddd')
_F64 = {1: struct.Struct('<d'), 2: _XY, 3: _XYZ}  # CdrTemplate.encode
_OFFSET = {'x': 0, 'y': 8, 'z': 16}


def _align(off: int, n: int) -> int:
    # CDR aligns relative to the end of the 4-byte encapsulation header
    return 4 + (off - 4 + n - 1) // n * n


# odom: twist.linear after pose.position (3), orientation (4) and the 6 x 6 covariance
_TWIST_AFTER_POSITION = 8 * (3 + 4 + 36)
_TWIST_TOPICS = ('cmd_vel/applied', 'cmd_vel/stamped')
_XY_TOPICS = frozenset(('odom', 'odom/state', *_TWIST_TOPICS))  # read as (x, y)


@functools.lru_cache(maxsize=64)
def _sensor_by_topic(topic: str) -> sensor_table.Sensor | None:
    for s in sensor_table.SENSORS.values():
        if s.topic == topic:
            return s
    return None


def _sensor(topic: str) -> sensor_table.Sensor | None:
    s = _sensor_by_topic(topic)
    if s is not None and sensor_table.SENSORS.get(s.name) is not s:  # re-registered
        _sensor_by_topic.cache_clear()
        s = _sensor_by_topic(topic)
    return s


def width(base: str) -> int:
    """Values per message that fast_decode reads from a topic."""
    if base in ('odom', *_TWIST_TOPICS):
        return 2
    if base == 'odom/state':
        return 4
    s = _sensor(base)
    if s is None:
        raise ValueError(f'fast decoding reads no {base!r}')
    return s.channels


def _value_offset(base: str, data, sensor: sensor_table.Sensor | None = None
                  ) -> tuple[int, int] | None:
    """(offset of the first float64 fast_decode reads, offset of the child_frame_id length or
    0) in a little-endian CDR message of a per-step topic, or None (another encoding, or a
    message too short to hold its fields). sensor: the sensor of topic `base`, when the
    caller has looked it up."""
    if len(data) < 16 or data[1] != 1:  # not CDR little endian
        return None
    off = 16 + _U32.unpack_from(data, 12)[0]  # end of header.frame_id
    child = 0
    if base in ('odom', 'odom/state'):
        child = _align(off, 4)
        if child + 4 > len(data):
            return None
        off = _align(child + 4 + _U32.unpack_from(data, child)[0], 8)  # after child_frame_id
        end = off + (_TWIST_AFTER_POSITION + 16 if base == 'odom/state' else 16)
    elif base in _TWIST_TOPICS:
        off = _align(off, 8)
        end = off + 16
    else:
        if (sensor or _sensor(base)) is None:
            return None
        off = _align(off, 8)
        end = off + 24
    return (off, child) if end <= len(data) else None


def fast_decode(base: str, data: bytes):
    """(stamp_ns, value) of a per-step topic straight from little-endian CDR, or None when
    the bytes are not laid out as that topic's type (the caller then deserialises them, and
    a failure there is a corrupt message). odom -> position (2,); a sensor topic -> its
    reading (channels,); cmd_vel/applied and cmd_vel/stamped -> linear (x, y); odom/state ->
    (position, ground velocity)."""
    sensor = None if base in _XY_TOPICS else _sensor(base)
    where = _value_offset(base, data, sensor)
    if where is None:
        return None
    off = where[0]
    sec, nsec = _STAMP.unpack_from(data, 4)
    if sec < 0:
        return None  # builtin_interfaces/Time of a real stamp is never negative
    if sensor is None:
        value = np.array(_XY.unpack_from(data, off))
        if base == 'odom/state':
            value = (value, np.array(_XY.unpack_from(data, off + _TWIST_AFTER_POSITION)))
    else:
        vec = _XYZ.unpack_from(data, off)
        value = np.array([vec[i] for i in _field_index(sensor)])
    return sec * NS_PER_S + nsec, value


@functools.lru_cache(maxsize=64)
def _field_index(sensor: sensor_table.Sensor) -> tuple[int, ...]:
    """Which of a Vector3's (x, y, z) a sensor's fields are."""
    return tuple(_OFFSET[f] // 8 for f in sensor.fields)


def fast_decode_many(base: str, datas: list[bytes]) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """fast_decode of many messages of one topic in a few numpy passes (the dataset builder,
    the live viewer): stamps (n,) int64, values (n, width(base)) and ok (n,) bool. Messages
    of one length, encoding and frame id lengths share a layout and are read as the rows of
    one byte matrix; ok is False (value 0) for bytes that are not laid out as the topic's
    type (or carry a negative stamp), which the caller decodes one by one."""
    w = width(base)
    n = len(datas)
    stamps = np.zeros(n, np.int64)
    values = np.zeros((n, w))
    ok = np.zeros(n, bool)
    lengths = np.fromiter(map(len, datas), np.int64, n)
    sensor = _sensor(base)
    for length in np.unique(lengths):
        idx = np.flatnonzero(lengths == length)
        all_rows = np.frombuffer(b''.join([datas[i] for i in idx]), np.uint8).reshape(
            len(idx), int(length))
        left = np.ones(len(idx), bool)
        while left.any():  # one layout (frame id lengths) at a time
            j = int(np.argmax(left))
            where = _value_offset(base, datas[idx[j]])
            if where is None:
                left[j] = False
                continue
            off, child = where
            layout = [0, 1, 12, 13, 14, 15] + ([child, child + 1, child + 2, child + 3]
                                               if child else [])
            same = left & (all_rows[:, layout] == all_rows[j, layout]).all(1)
            left &= ~same
            sec = np.ascontiguousarray(all_rows[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
            same &= sec >= 0
            _read_rows(base, sensor, all_rows[same], idx[same], sec[same], off, stamps,
                       values, ok)
    return stamps, values, ok


def _read_rows(base, sensor, rows, good, sec, off, stamps, values, ok) -> None:
    """The stamps and values of the rows (messages of one layout) into the outputs."""
    stamps[good] = sec * NS_PER_S + np.ascontiguousarray(rows[:, 8:12]).view('<u4')[:, 0]
    if sensor is not None:
        for j, f in enumerate(sensor.fields):
            o = off + _OFFSET[f]
            values[good, j] = np.ascontiguousarray(rows[:, o:o + 8]).view('<f8')[:, 0]
    else:
        values[good, :2] = np.ascontiguousarray(rows[:, off:off + 16]).view('<f8')
    if base == 'odom/state':
        twist = off + _TWIST_AFTER_POSITION
        values[good, 2:] = np.ascontiguousarray(rows[:, twist:twist + 16]).view('<f8')
    ok[good] = True


def decode(base: str, msg: Any):
    """The value fast_decode reads, from a message object (the slow path of the same
    topics)."""
    if base == 'odom':
        return odom_position(msg)
    if base == 'odom/state':
        return odom_position(msg), odom_ground_velocity(msg)
    if base in _TWIST_TOPICS:
        return twist_command(msg)
    if base == 'neighbours':
        return neighbour_offsets(msg)
    s = _sensor(base)
    if s is None:
        raise ValueError(f'no decoder for topic {base!r}')
    return sensor_value(s, msg)


class CdrTemplate:
    """A serialized message of a fixed layout (frame ids fixed) built once, into which
    encoders write the stamp and values at known offsets: little-endian CDR bytes equal to
    what rclpy serializes (tested), which a publisher sends as they are."""

    def __init__(self) -> None:
        self.buf = bytearray(b'\x00\x01\x00\x00')  # CDR little endian, no options
        self.stamp_at = 4
        """Offset of the builtin_interfaces/Time that encode() writes."""

    def _align(self, n: int) -> None:
        self.buf += bytes(_align(len(self.buf), n) - len(self.buf))

    def header(self, frame_id: str) -> 'CdrTemplate':
        """builtin_interfaces/Time (the stamp; at bytes 4-12 of a message that starts with its
        header) and frame_id."""
        self._align(4)
        self.stamp_at = len(self.buf)
        self.buf += bytes(8)
        return self.string(frame_id)

    def count(self, n: int) -> 'CdrTemplate':
        """A sequence's length (uint32)."""
        self._align(4)
        self.buf += _U32.pack(n)
        return self

    def string(self, text: str) -> 'CdrTemplate':
        self._align(4)
        data = text.encode() + b'\x00'
        self.buf += _U32.pack(len(data)) + data
        return self

    def doubles(self, *values: float) -> int:
        """Append float64 values; returns the offset of the first."""
        self._align(8)
        off = len(self.buf)
        self.buf += struct.pack(f'<{len(values)}d', *values)
        return off

    def encode(self, ns: int | None, *fields: tuple) -> bytes:
        """The message: the template with the stamp ns written (None: a message without a
        stamp; ns must fit builtin_interfaces/Time) and each field (offset, 1-3 float64
        values) written at its offset."""
        buf = self.buf[:]
        if ns is not None:
            _STAMP.pack_into(buf, self.stamp_at, *split_stamp(ns))
        for field in fields:
            _F64[len(field) - 1].pack_into(buf, *field)
        return bytes(buf)


class TfBatch:
    """One tf2_msgs/TFMessage holding a transform per robot (odom frame -> robot frame at
    its position), for a fleet: one /tf message per step instead of one per robot."""

    def __init__(self, frames: list[tuple[str, str]]) -> None:
        self._t = CdrTemplate().count(len(frames))
        self._stamps, self._translations = [], []
        for frame_id, child_frame_id in frames:
            self._t.header(frame_id).string(child_frame_id)
            self._stamps.append(self._t.stamp_at)
            self._translations.append(self._t.doubles(0, 0, 0, 0, 0, 0, 1.0))

    def encode(self, ns: int, positions: np.ndarray) -> bytes:
        """The message at stamp ns with the robots at positions (N, 2)."""
        sec, nanosec = split_stamp(ns)
        buf = self._t.buf[:]
        for at in self._stamps:
            _STAMP.pack_into(buf, at, sec, nanosec)
        for at, (x, y) in zip(self._translations, positions.tolist()):
            _XY.pack_into(buf, at, x, y)
        return bytes(buf)


_TWIST = CdrTemplate()
_TWIST_LINEAR = _TWIST.doubles(0, 0, 0)
_TWIST.doubles(0, 0, 0)  # angular


def twist_cdr(u: np.ndarray) -> bytes:
    """geometry_msgs/Twist of the command u, serialized (fill_twist's message)."""
    return _TWIST.encode(None, (_TWIST_LINEAR, u[0], u[1]))


class Encoder:
    """Raw CDR of the per-step messages for one pair of frame ids (odometry frame, robot
    frame): what sim_node and policy_node publish, five and two messages per step."""

    def __init__(self, frame_id: str = FRAME_ID, child_frame_id: str = CHILD_FRAME_ID) -> None:
        self.frame_id, self.child_frame_id = frame_id, child_frame_id
        self._clock = CdrTemplate()
        self._clock.buf += bytes(8)  # rosgraph_msgs/Clock: the stamp alone, at bytes 4-12
        self._vector = CdrTemplate().header(frame_id)
        self._vector_xyz = self._vector.doubles(0, 0, 0)
        self._odom = CdrTemplate().header(frame_id).string(child_frame_id)
        self._odom_position = self._odom.doubles(0, 0, 0, 0, 0, 0, 1.0)  # position, w = 1
        self._odom.doubles(*[0.0] * 36)  # pose covariance
        self._odom_linear = self._odom.doubles(*[0.0] * 6)  # twist linear, angular
        self._odom.doubles(*[0.0] * 36)  # twist covariance
        self._twist_stamped = CdrTemplate().header(frame_id)
        self._twist_stamped_linear = self._twist_stamped.doubles(0, 0, 0)
        self._twist_stamped.doubles(0, 0, 0)
        # tf2_msgs/TFMessage of one TransformStamped, odom frame -> robot frame
        self._tf = CdrTemplate().count(1).header(frame_id).string(child_frame_id)
        self._tf_translation = self._tf.doubles(0, 0, 0, 0, 0, 0, 1.0)  # rotation w = 1
        self._neighbours: dict[int, tuple[CdrTemplate, list[int]]] = {}  # k -> template

    def clock(self, ns: int) -> bytes:
        return self._clock.encode(ns)

    def odom(self, ns: int, position: np.ndarray, ground_velocity: np.ndarray) -> bytes:
        return self._odom.encode(ns, (self._odom_position, position[0], position[1]),
                                 (self._odom_linear, ground_velocity[0], ground_velocity[1]))

    def sensor(self, sensor: sensor_table.Sensor, ns: int, value: np.ndarray) -> bytes:
        value = np.atleast_1d(value)
        return self._vector.encode(ns, *[(self._vector_xyz + _OFFSET[f], float(v))
                                         for f, v in zip(sensor.fields, value)])

    def tf(self, ns: int, position: np.ndarray) -> bytes:
        """/tf: the robot frame at the position in the odometry frame, at stamp ns."""
        return self._tf.encode(ns, (self._tf_translation, position[0], position[1]))

    def twist_stamped(self, ns: int, u: np.ndarray) -> bytes:
        """cmd_vel/stamped and cmd_vel/applied: the command u at stamp ns."""
        return self._twist_stamped.encode(ns, (self._twist_stamped_linear, u[0], u[1]))

    def neighbours(self, ns: int, offsets: np.ndarray) -> bytes:
        """neighbours (PoseArray in the robot frame): one pose per fleet-mate at its offset
        (2k,) = dx, dy, ... from the robot, nearest first."""
        k = len(offsets) // 2
        if k not in self._neighbours:
            t = CdrTemplate().header(self.child_frame_id).count(k)
            self._neighbours[k] = t, [t.doubles(0, 0, 0, 0, 0, 0, 1.0) for _ in range(k)]
        t, at = self._neighbours[k]
        xy = offsets.tolist()
        return t.encode(ns, *((a, xy[2 * j], xy[2 * j + 1]) for j, a in enumerate(at)))

