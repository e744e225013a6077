"""Message <-> numpy conversions on the robot side (pure; no rclpy).

Decoders read fields by name, so they accept both rclpy message objects and the objects that
rosbags deserialises from a recording. The encoders of the simulator side live in
gyre_sim.conversions; tests/test_conversions.py checks the round trip.

Topic contract (DESIGN.md): clock, odom, goal_pose, flow/velocity, flow/vorticity,
flow/params ([A, omega, eps]), cmd_vel. gyre adds: episode (std_msgs/String, JSON
EpisodeInfo, latched), cmd_vel/stamped (TwistStamped: the command with the stamp of the
readings it answers) and cmd_vel/applied (TwistStamped: the command the simulator integrated,
after saturation, stamped with the step it was applied at).
"""
from __future__ import annotations

import dataclasses
import json
import struct
from typing import Any

import numpy as np

CONTRACT_VERSION = 1
NS_PER_S = 1_000_000_000


@dataclasses.dataclass(frozen=True)
class EpisodeInfo:
    """Published on `episode` at every episode start: everything needed to recover episode
    boundaries and flow time from the recorded topics alone."""

    index: int
    start_ns: int
    """Stamp of step 0; step k is stamped start_ns + k * dt_ns."""
    dt_ns: int
    horizon: int
    start: tuple[float, float]
    goal: tuple[float, float]
    A: float
    eps: float
    omega: float
    preset: str
    seed: int
    contract: int = CONTRACT_VERSION

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> 'EpisodeInfo':
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f'episode message is not JSON: {e}') from None
        if not isinstance(d, dict):
            raise ValueError('episode message is not a JSON object')
        if d.get('contract') != CONTRACT_VERSION:
            raise ValueError(f"episode message of contract version {d.get('contract')!r}, "
                             f'this build reads version {CONTRACT_VERSION}')
        fields = {f.name for f in dataclasses.fields(EpisodeInfo)}
        missing = fields - set(d)
        if missing:
            raise ValueError(f'episode message lacks {sorted(missing)}')
        d['start'] = tuple(d['start'])
        d['goal'] = tuple(d['goal'])
        return EpisodeInfo(**{k: d[k] for k in fields})

    def step_of(self, stamp_ns: int) -> int | None:
        """Step index k of a stamp inside this episode, or None if it is not one of its."""
        off = stamp_ns - self.start_ns
        if off < 0 or off % self.dt_ns:
            return None
        k = off // self.dt_ns
        return int(k) if k <= self.horizon else None

    @property
    def dt(self) -> float:
        return self.dt_ns / NS_PER_S


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def odom_position(msg: Any) -> np.ndarray:
    p = msg.pose.pose.position
    return np.array([p.x, p.y])


def odom_ground_velocity(msg: Any) -> np.ndarray:
    v = msg.twist.twist.linear
    return np.array([v.x, v.y])


def goal_position(msg: Any) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y])


def flow_velocity(msg: Any) -> np.ndarray:
    return np.array([msg.vector.x, msg.vector.y])


def flow_vorticity(msg: Any) -> float:
    return float(msg.vector.z)


def flow_params(msg: Any) -> tuple[float, float, float]:
    """flow/params data [A, omega, eps] -> (A, eps, omega)."""
    data = list(msg.data)
    if len(data) != 3:
        raise ValueError(f'flow/params must hold [A, omega, eps], got {len(data)} values')
    A, omega, eps = data
    return float(A), float(eps), float(omega)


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


def fill_stamp(stamp: Any, ns: int) -> Any:
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if not 0 <= sec < 2**31:  # builtin_interfaces/Time.sec is int32
        raise ValueError(f'stamp {ns} ns does not fit builtin_interfaces/Time')
    stamp.sec, stamp.nanosec = sec, nanosec
    return stamp


# ----------------------------------------------------------------------------- raw CDR
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_XY = struct.Struct('<dd')
_XYZ = struct.Struct('<ddd')
_F64 = {1: struct.Struct('<d'), 2: _XY, 3: _XYZ}  # CdrTemplate.encode's fields


def _align(off: int, n: int) -> int:
    # CDR aligns relative to the end of the 4-byte encapsulation header
    return 4 + (off - 4 + n - 1) // n * n


# odom: twist.linear after pose.position (3), orientation (4) and the 6 x 6 covariance
_TWIST_AFTER_POSITION = 8 * (3 + 4 + 36)


def _value_offset(base: str, data) -> tuple[int, int] | None:
    """(offset of the (x, y) pair fast_decode reads, offset of the child_frame_id length or
    0) in a little-endian CDR message of a per-step topic, or None (another encoding or
    topic, or a message too short to hold its fields)."""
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
    elif base in ('flow/velocity', 'cmd_vel/applied', 'cmd_vel/stamped'):
        off = _align(off, 8)
        end = off + 16
    elif base == 'flow/vorticity':
        off = _align(off, 8)
        end = off + 24
    else:
        return None
    return (off, child) if end <= len(data) else None


def fast_decode(base: str, data: bytes):
    """(stamp_ns, value) of the four per-step topics straight from little-endian CDR (a
    struct read at computed offsets, no message objects), or None to use rosbags instead.
    odom -> position (x, y); flow/velocity -> (x, y); flow/vorticity -> z;
    cmd_vel/applied and cmd_vel/stamped -> linear (x, y); 'odom/state' (the odom topic read
    for both) -> (position, ground velocity twist.linear (x, y))."""
    where = _value_offset(base, data)
    if where is None:
        return None
    off = where[0]
    sec, nsec = _STAMP.unpack_from(data, 4)
    if base == 'flow/vorticity':
        value = _XYZ.unpack_from(data, off)[2]
    else:
        value = np.array(_XY.unpack_from(data, off))
        if base == 'odom/state':
            value = (value, np.array(_XY.unpack_from(data, off + _TWIST_AFTER_POSITION)))
    return sec * 1_000_000_000 + nsec, value


def fast_decode_many(base: str, datas: list[bytes]) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """fast_decode of many messages of one topic in a few numpy passes (the bag dataset
    builder, the live viewer): stamps (n,) int64, values (n, 2) (flow/vorticity: (n,);
    odom/state: (n, 4), position then ground velocity) and ok (n,) bool. Messages of one
    length whose frame id lengths and encoding equal those of the first of them share its
    layout and are read as the rows of one byte matrix; ok is False (value 0) for the rest,
    which the caller decodes one by one."""
    if base not in ('odom', 'odom/state', 'flow/velocity', 'flow/vorticity',
                    'cmd_vel/applied', 'cmd_vel/stamped'):
        raise ValueError(f'fast_decode_many reads no {base!r}')
    n = len(datas)
    stamps = np.zeros(n, np.int64)
    width = {'flow/vorticity': None, 'odom/state': 4}.get(base, 2)
    values = np.zeros(n) if width is None else np.zeros((n, width))
    ok = np.zeros(n, bool)
    lengths = np.fromiter(map(len, datas), np.int64, n)
    for length in np.unique(lengths):
        idx = np.flatnonzero(lengths == length)
        first = datas[idx[0]]
        where = _value_offset(base, first)
        if where is None:
            continue
        off, child = where
        rows = np.frombuffer(b''.join([datas[i] for i in idx]), np.uint8).reshape(
            len(idx), int(length))
        layout = [0, 1, 12, 13, 14, 15] + ([child, child + 1, child + 2, child + 3]
                                           if child else [])
        same = (rows[:, layout] == rows[0, layout]).all(1)
        good = idx[same]
        rows = rows[same]
        stamps[good] = (np.ascontiguousarray(rows[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
                        * 1_000_000_000
                        + np.ascontiguousarray(rows[:, 8:12]).view('<u4')[:, 0])
        if base == 'flow/vorticity':
            values[good] = np.ascontiguousarray(rows[:, off + 16:off + 24]).view('<f8')[:, 0]
        else:
            values[good, :2] = np.ascontiguousarray(rows[:, off:off + 16]).view('<f8')
        if base == 'odom/state':
            twist = off + _TWIST_AFTER_POSITION
            values[good, 2:] = np.ascontiguousarray(rows[:, twist:twist + 16]).view('<f8')
        ok[good] = True
    return stamps, values, ok


class CdrTemplate:
    """A serialized message of a fixed layout (frame ids fixed) built once, into which
    encoders write the stamp and values at known offsets: little-endian CDR bytes equal to
    what rclpy serializes (tests/test_conversions.py), which a publisher sends as they are,
    without building a message object (about 20 us for an Odometry)."""

    def __init__(self) -> None:
        self.buf = bytearray(b'\x00\x01\x00\x00')  # CDR little endian, no options

    def _align(self, n: int) -> None:
        self.buf += bytes(_align(len(self.buf), n) - len(self.buf))

    def header(self, frame_id: str) -> 'CdrTemplate':
        """builtin_interfaces/Time (bytes 4-12: the stamp) and frame_id."""
        self.buf += bytes(8)
        return self.string(frame_id)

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
            sec, nanosec = divmod(int(ns), NS_PER_S)
            if not 0 <= sec < 2**31:
                raise ValueError(f'stamp {ns} ns does not fit builtin_interfaces/Time')
            _STAMP.pack_into(buf, 4, sec, nanosec)
        for field in fields:
            _F64[len(field) - 1].pack_into(buf, *field)
        return bytes(buf)


_TWIST = CdrTemplate()
_TWIST_LINEAR = _TWIST.doubles(0, 0, 0)
_TWIST.doubles(0, 0, 0)  # angular
_TWIST_STAMPED = CdrTemplate().header('map')
_TWIST_STAMPED_LINEAR = _TWIST_STAMPED.doubles(0, 0, 0)
_TWIST_STAMPED.doubles(0, 0, 0)


def twist_cdr(u: np.ndarray) -> bytes:
    """geometry_msgs/Twist of the command u, serialized (fill_twist's message)."""
    return _TWIST.encode(None, (_TWIST_LINEAR, u[0], u[1]))


def twist_stamped_cdr(ns: int, u: np.ndarray) -> bytes:
    """geometry_msgs/TwistStamped of the command u at stamp ns, frame map, serialized."""
    return _TWIST_STAMPED.encode(ns, (_TWIST_STAMPED_LINEAR, u[0], u[1]))


DECODERS = {'odom': odom_position, 'flow/velocity': flow_velocity,
            'flow/vorticity': flow_vorticity, 'cmd_vel/applied': twist_command,
            'cmd_vel/stamped': twist_command,
            'odom/state': lambda m: (odom_position(m), odom_ground_velocity(m))}
"""The value fast_decode reads, from a message object (the slow path of the same topics)."""
