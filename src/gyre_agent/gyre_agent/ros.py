"""QoS profiles of the topic contract and the one main() of every gyre node.

The main() is the ros2/demos idiom for Jazzy, written once: rclpy.init(args=...), the node
created before `try:`, spin, KeyboardInterrupt and ExternalShutdownException end it quietly,
`finally:` destroys the node and try_shutdown().
A SIGINT can land while the node starts or while a callback runs and then surfaces as an
RCLError from an invalidated context: that is a shutdown too, not an error.
"""
from __future__ import annotations

import sys
from typing import Any, Callable, TypeVar

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String

from gyre_agent import conversions as conv
from gyre_agent.assembler import ReadingAssembler

N = TypeVar('N', bound=Node)

# Deep history: a slow reader (a recorder) falls behind by up to 1000 samples without a drop.
READINGS_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)
# Episode, goal and params: the last value reaches a node that joins late.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)


def subscribe_episode(node: Node, assembler: ReadingAssembler,
                      then: Callable[[], None]) -> None:
    """The latched episode and goal_pose topics into a ReadingAssembler, then() after each
    (a bad episode message, e.g. of another contract version, is logged and ignored)."""
    def on_episode(msg: String) -> None:
        try:
            assembler.on_episode(conv.EpisodeInfo.from_json(msg.data))
        except ValueError as e:
            node.get_logger().error(f'ignoring episode message: {e}')
            return
        then()

    def on_goal(msg: PoseStamped) -> None:
        assembler.on_goal(conv.stamp_to_ns(msg.header.stamp), conv.goal_position(msg))
        then()

    node.create_subscription(String, 'episode', on_episode, LATCHED_QOS)
    node.create_subscription(PoseStamped, 'goal_pose', on_goal, LATCHED_QOS)


def subscribe_readings(node: Node, msg_type, topic: str, sink: Callable[[int, Any], None],
                       read_as: str | None = None) -> None:
    """Subscribe a per-step topic (odom, flow/velocity, flow/vorticity, cmd_vel/applied)
    serialized and hand sink(stamp_ns, value) the value conversions.fast_decode reads
    straight from the CDR bytes: no Python message objects on the hot path (an Odometry
    costs tens of microseconds to build). Other encodings take the message-object path.
    read_as: the fast_decode key when it is not the topic ('odom/state')."""
    key = read_as or topic

    def on_data(data: bytes) -> None:
        decoded = conv.fast_decode(key, data)
        if decoded is None:
            msg = deserialize_message(data, msg_type)
            decoded = (conv.stamp_to_ns(msg.header.stamp), conv.DECODERS[key](msg))
        sink(*decoded)

    node.create_subscription(msg_type, topic, on_data, READINGS_QOS, raw=True)


def spin_node(prog: str, make_node: Callable[[], N], args: list[str] | None = None,
              on_exit: Callable[[N], None] | None = None,
              until: Callable[[N], Future] | None = None) -> int:
    """Run one node until shutdown (or until the future `until(node)` completes).

    Returns the exit status: 0, or 2 when make_node rejects a parameter (ValueError), with
    the message on stderr.
    """
    rclpy.init(args=args)
    try:
        node = make_node()
    except ValueError as e:
        print(f'{prog}: invalid parameter: {e}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException, RCLError):
        if rclpy.ok():  # not a shutdown racing the start-up: a real error
            raise
        rclpy.try_shutdown()
        return 0
    try:
        if until is None:
            rclpy.spin(node)
        else:
            rclpy.spin_until_future_complete(node, until(node))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
    finally:
        if on_exit is not None:
            on_exit(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
