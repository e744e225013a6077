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
