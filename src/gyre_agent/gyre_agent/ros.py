"""QoS profiles of the topic contract and the one main() of every gyre node.

The main() is the ros2/demos idiom for Jazzy, written once: rclpy.init(args=...), the node
created before `try:`, spin, KeyboardInterrupt and ExternalShutdownException end it quietly,
`finally:` runs the node's on_exit (close a bag, save a recording), destroys the node and
try_shutdown().

One departure, on purpose: SIGINT and SIGTERM only set a flag that the spin loop checks
(every 0.1 s when idle, after every callback when busy), instead of rclpy's handlers. Those
shut the context down from the signal thread while a callback may be running and raise
KeyboardInterrupt at whatever bytecode the main thread is on, for instance in the middle of
a bag write; a recorder_node stopped that way once missed its 10 s exit window under load and
was killed with its last chunk unwritten. With the flag, a stop always happens between
callbacks, and on_exit runs on a consistent node. A second signal interrupts at once (the
user insists). The executor is rclpy's EventsExecutor unless GYRE_ROS_EXECUTOR=single
(make_executor).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any, Callable, TypeVar

import rclpy
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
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


def polled_subscription(node: Node, msg_type, topic: str, callback: Callable[[Any], None],
                        qos: QoSProfile, raw: bool = True) -> Callable[[], int]:
    """A subscription no executor serves; the returned drain() hands every queued message to
    callback and returns how many. The owner calls it from a timer: one batch per period
    instead of one executor dispatch per message, which costs more than a recorder or a
    viewer spends on the message.

    The subscription lives on a hidden helper node (`_<name>_polled`, no parameter services,
    no rosout) that is never added to an executor, under the topic name as `node` resolves
    it (namespace and remapping included); destroy_polled() removes it."""
    helper = getattr(node, '_gyre_polled_node', None)
    if helper is None:
        helper = Node(f'_{node.get_name()}_polled', context=node.context,
                      use_global_arguments=False, enable_rosout=False,
                      start_parameter_services=False)
        node._gyre_polled_node = helper  # type: ignore[attr-defined]
    sub = helper.create_subscription(msg_type, node.resolve_topic_name(topic), callback, qos,
                                     raw=raw)

    def drain() -> int:
        taken = 0
        with sub.handle:
            while (msg_info := sub.handle.take_message(msg_type, raw)) is not None:
                callback(msg_info[0])
                taken += 1
        return taken

    return drain


def destroy_polled(node: Node) -> None:
    """Destroy the helper node of node's polled subscriptions, if it has one."""
    helper = getattr(node, '_gyre_polled_node', None)
    if helper is not None:
        helper.destroy_node()
        node._gyre_polled_node = None  # type: ignore[attr-defined]


def steady_timer(node: Node, period: float, callback: Callable[[], Any]):
    """A timer on wall time, also under use_sim_time (a lockstep sim runs its clock 50x
    faster than the wall)."""
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def subscribe_readings(node: Node, msg_type, topic: str, sink: Callable[[int, Any], None],
                       read_as: str | None = None, poll_period: float = 0.0,
                       qos: QoSProfile = READINGS_QOS) -> Callable[[], int] | None:
    """Subscribe a per-step topic (odom, flow/velocity, flow/vorticity, cmd_vel/applied,
    cmd_vel/stamped) serialized and hand sink(stamp_ns, value) the value
    conversions.fast_decode reads straight from the CDR bytes: no Python message objects on
    the hot path (an Odometry costs tens of microseconds to build). Other encodings take the
    message-object path. read_as: the fast_decode key when it is not the topic ('odom/state').

    poll_period > 0 (for a node that wants throughput, not latency: a live viewer): a
    polled_subscription drained every poll_period seconds of wall time. Returns its drain
    function (call it once more before closing, for the last messages), else None."""
    key = read_as or topic

    def on_data(data: bytes) -> None:
        decoded = conv.fast_decode(key, data)
        if decoded is None:
            msg = deserialize_message(data, msg_type)
            decoded = (conv.stamp_to_ns(msg.header.stamp), conv.DECODERS[key](msg))
        sink(*decoded)

    if poll_period <= 0:
        node.create_subscription(msg_type, topic, on_data, qos, raw=True)
        return None
    drain = polled_subscription(node, msg_type, topic, on_data, qos)
    steady_timer(node, poll_period, drain)
    return drain


class StopRequest:
    """SIGINT / SIGTERM as a flag for the spin loop; a second signal raises
    KeyboardInterrupt. Installed only in the main thread (where Python runs handlers)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    @property
    def requested(self) -> bool:
        return self.signum is not None


EXECUTORS = ('events', 'single')


def make_executor():
    """rclpy's EventsExecutor (C++, rclpy.experimental in Jazzy), or with GYRE_ROS_EXECUTOR=
    single the SingleThreadedExecutor. The events executor does no per-wake-up Python work
    (the single-threaded one rebuilds its wait set from every entity of the node each time,
    about half a millisecond here): the lockstep loop runs about 1.5x faster with it
    (`GYRE_ROS_EXECUTOR=single gyre bench ros` against `gyre bench ros`)."""
    choice = os.environ.get('GYRE_ROS_EXECUTOR', 'events')
    if choice not in EXECUTORS:
        raise ValueError(f'GYRE_ROS_EXECUTOR = {choice!r} is not one of {EXECUTORS}')
    if choice == 'events':
        try:
            from rclpy.experimental import EventsExecutor  # noqa: PLC0415 - only if chosen
        except ImportError:  # an rclpy older than 7.1 (Jazzy's early releases)
            print('gyre: rclpy has no EventsExecutor; using the SingleThreadedExecutor',
                  file=sys.stderr)
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


BUSY_POLL = 0.002
YIELD_TAKEN = 50e-6
"""A sched_yield that returns later than this ran another thread: the CPU is contended."""
sched_yield = getattr(os, 'sched_yield', lambda: time.sleep(0))  # not on macOS
BUSY_POLL_DESCRIPTION = (
    'wall seconds to poll for the answer to what the node just published (lockstep) before '
    'sleeping: polling keeps the CPU awake, so the answer is taken at once instead of '
    'after the wake-up of an idle CPU (0: always sleep)')


def declare_busy_poll(node: Node) -> float:
    """Declare the node's busy_poll parameter (await_reply uses it), validated at start
    (ValueError) and when set at runtime."""
    def check(value: float) -> str:
        return '' if 0 <= value <= 0.1 else f'busy_poll = {value} must be in [0, 0.1] s'

    def on_set(params) -> SetParametersResult:
        for p in params:
            if p.name == 'busy_poll':
                if reason := check(p.value):
                    return SetParametersResult(successful=False, reason=reason)
                node._gyre_busy_poll = p.value  # type: ignore[attr-defined]
        return SetParametersResult(successful=True)

    value = node.declare_parameter(
        'busy_poll', BUSY_POLL, ParameterDescriptor(description=BUSY_POLL_DESCRIPTION)).value
    if reason := check(value):
        raise ValueError(reason)
    node._gyre_busy_poll = value  # type: ignore[attr-defined]
    node.add_on_set_parameters_callback(on_set)
    return value


def await_reply(node: Node) -> None:
    """The node has published what another node answers within about a millisecond: have
    spin_node poll for callbacks without sleeping for busy_poll seconds. On this 2-core VM
    a process that sleeps between the steps of a lockstep loop wakes about 0.3 ms late per
    step (an idle virtual CPU halts), a third of the step."""
    node._gyre_poll_until = (  # type: ignore[attr-defined]
        time.monotonic() + getattr(node, '_gyre_busy_poll', 0.0))


def spin_node(prog: str, make_node: Callable[[], N], args: list[str] | None = None,
              on_exit: Callable[[N], None] | None = None,
              until: Callable[[N], Future] | None = None) -> int:
    """Run one node until SIGINT / SIGTERM or shutdown (or until the future `until(node)`
    completes).

    Returns the exit status: 0, or 2 when make_node rejects a parameter (ValueError), with
    the message on stderr.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    try:
        executor = make_executor()
        node = make_node()
    except ValueError as e:
        print(f'{prog}: invalid parameter: {e}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except (KeyboardInterrupt, ExternalShutdownException, RCLError):
        if rclpy.ok() and not stop.requested:  # not a shutdown racing the start-up
            raise
        rclpy.try_shutdown()
        return 0
    try:
        executor.add_node(node)
        future = until(node) if until is not None else None
        # the timeout bounds how long an idle node takes to notice the flag
        while not stop.requested and rclpy.ok() and not (future is not None and future.done()):
            if time.monotonic() < getattr(node, '_gyre_poll_until', 0.0):
                executor.spin_once(timeout_sec=0.0)  # see await_reply
                yielded = time.perf_counter()
                sched_yield()  # the CPU stays awake, yet the DDS threads run at once
                if time.perf_counter() - yielded > YIELD_TAKEN:
                    # another process took this CPU: sleep instead, so that the answer
                    # wakes this thread (a wake-up preempts; a polling thread would wait
                    # for the other one's time slice)
                    node._gyre_poll_until = 0.0  # type: ignore[attr-defined]
            else:
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
    finally:
        try:
            if on_exit is not None:
                on_exit(node)
        finally:
            executor.shutdown()
            destroy_polled(node)
            node.destroy_node()
            rclpy.try_shutdown()
    return 0
