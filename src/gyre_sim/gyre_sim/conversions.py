"""numpy -> message conversions on the simulator side (pure; no rclpy).

Decoding lives in gyre_agent.conversions (the robot side); tests/test_conversions.py checks
the round trip of every message.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from gyre_agent.conversions import (CdrTemplate, EpisodeInfo, fill_stamp, fill_twist,
                                    twist_stamped_cdr)

MAP_FRAME = 'map'
BASE_FRAME = 'base_link'


def clock_msg(ns: int) -> Clock:
    msg = Clock()
    fill_stamp(msg.clock, ns)
    return msg


def odom_msg(ns: int, position: np.ndarray, ground_velocity: np.ndarray) -> Odometry:
    msg = Odometry()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = MAP_FRAME
    msg.child_frame_id = BASE_FRAME
    msg.pose.pose.position.x = float(position[0])
    msg.pose.pose.position.y = float(position[1])
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x = float(ground_velocity[0])
    msg.twist.twist.linear.y = float(ground_velocity[1])
    return msg


def goal_msg(ns: int, goal: np.ndarray) -> PoseStamped:
    msg = PoseStamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = MAP_FRAME
    msg.pose.position.x = float(goal[0])
    msg.pose.position.y = float(goal[1])
    msg.pose.orientation.w = 1.0
    return msg


def flow_velocity_msg(ns: int, velocity: np.ndarray) -> Vector3Stamped:
    msg = Vector3Stamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = MAP_FRAME
    msg.vector.x = float(velocity[0])
    msg.vector.y = float(velocity[1])
    return msg


def flow_vorticity_msg(ns: int, vorticity: float) -> Vector3Stamped:
    msg = Vector3Stamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = MAP_FRAME
    msg.vector.z = float(vorticity)
    return msg


def flow_params_msg(A: float, eps: float, omega: float) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='A,omega,eps', size=3, stride=3)]
    msg.data = [float(A), float(omega), float(eps)]
    return msg


def episode_msg(info: EpisodeInfo) -> String:
    return String(data=info.to_json())


def applied_msg(ns: int, u: np.ndarray) -> TwistStamped:
    msg = TwistStamped()
    fill_stamp(msg.header.stamp, ns)
    msg.header.frame_id = MAP_FRAME
    return fill_twist(msg, u)


# ----------------------------------------------------------------------------- raw CDR
# The per-step messages serialized straight from the values (what the functions above
# build, as rclpy serializes it): sim_node publishes these bytes, five per step.
_CLOCK = CdrTemplate()
_CLOCK.buf += bytes(8)  # rosgraph_msgs/Clock: the stamp alone, at bytes 4-12
_VECTOR = CdrTemplate().header(MAP_FRAME)
_VECTOR_XYZ = _VECTOR.doubles(0, 0, 0)
_ODOM = CdrTemplate().header(MAP_FRAME).string(BASE_FRAME)
_ODOM_POSITION = _ODOM.doubles(0, 0, 0, 0, 0, 0, 1.0)  # position, orientation (w = 1)
_ODOM.doubles(*[0.0] * 36)  # pose covariance
_ODOM_LINEAR = _ODOM.doubles(*[0.0] * 6)  # twist linear, angular
_ODOM.doubles(*[0.0] * 36)  # twist covariance


def clock_cdr(ns: int) -> bytes:
    return _CLOCK.encode(ns)


def odom_cdr(ns: int, position: np.ndarray, ground_velocity: np.ndarray) -> bytes:
    return _ODOM.encode(ns, (_ODOM_POSITION, position[0], position[1]),
                        (_ODOM_LINEAR, ground_velocity[0], ground_velocity[1]))


def flow_velocity_cdr(ns: int, velocity: np.ndarray) -> bytes:
    return _VECTOR.encode(ns, (_VECTOR_XYZ, velocity[0], velocity[1]))


def flow_vorticity_cdr(ns: int, vorticity: float) -> bytes:
    return _VECTOR.encode(ns, (_VECTOR_XYZ + 16, vorticity))


applied_cdr = twist_stamped_cdr
"""cmd_vel/applied: the applied command u at the stamp of the step it was applied at."""
