"""GyreNode, the base class of gyre's nodes, and the one main() they share.

The main() is the ros2/demos idiom for Jazzy, written once: rclpy.init(args=...), the node
created before `try:`, spin, KeyboardInterrupt and ExternalShutdownException end it quietly,
`finally:` runs the node's on_exit (close a bag, save a recording), destroys the node and
try_shutdown().

One departure, on purpose: SIGINT and SIGTERM only set a flag that the spin loop checks
(every 0.1 s when idle, after every callback when busy), instead of rclpy's handlers. Those
shut the context down from the signal thread while a callback may be running and raise
KeyboardInterrupt at whatever bytecode the main thread is on, for instance in the middle of
a bag write. With the flag, a stop always happens between callbacks, and on_exit runs on a
consistent node. A second signal interrupts at once (the user insists). The executor is
rclpy's EventsExecutor unless GYRE_ROS_EXECUTOR=single (make_executor).

GyreNode adds what several nodes need: the contract's QoS profiles, per-step topics read
straight from their CDR bytes, polled subscriptions (one batch per timer tick instead of one
executor dispatch per message), wall-clock timers, and the busy poll of a lockstep loop.

Every node declares its parameters from one table of Param rows (name, type, default,
description, read-only, range or choices, and whether a command-line flag aliases it):
declared with descriptors that `ros2 param describe` shows, checked at start and at every
runtime set, printed by `--help`, and parsed from flags. A parameter or flag the table does not
have is refused at start (exit 2) with the nearest declared name.
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import difflib
import importlib
import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, TypeVar

import numpy as np
import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import ReadingAssembler
from gyre_agent.contract.constants import BUSY_POLL
from gyre_agent.contract.episode import EpisodeInfo

N = TypeVar('N', bound='GyreNode')

KINDS = {'float': float, 'int': int, 'str': str, 'bool': bool, 'floats': float, 'strs': str}


@dataclasses.dataclass(frozen=True)
class Param:
    """One declared parameter: its type (KINDS: 'float', 'int', 'str', 'bool', 'floats',
    'strs'), default, description, whether only the start may set it, its range [low, high]
    or its choices, whether a command-line flag (--name-with-dashes) aliases it, and whether
    NaN means 'unset'. Floats are finite unless NaN is allowed."""

    name: str
    kind: str
    default: Any
    description: str
    read_only: bool = False
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    flag: bool = False
    nan: bool = False
    """A float that may be NaN ('unset': drawn, not pinned); otherwise it must be finite."""

    @property
    def flag_name(self) -> str:
        return '--' + self.name.replace('_', '-').replace('.', '-')

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = f'one of {list(self.choices)}'
        if self.kind == 'float':
            d.dynamic_typing = True  # -p dt:=1 is an integer on the command line
            # rclpy would refuse a NaN ('unset') against a declared range: typed() checks it
            if self.low is not None and not self.nan:
                d.floating_point_range = [FloatingPointRange(from_value=float(self.low),
                                                             to_value=float(self.high))]
        elif self.kind == 'int' and self.low is not None:
            d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high),
                                            step=1)]
        return d

    def typed(self, value: Any) -> Any:
        """value as this parameter's type, inside its range and choices, or a ValueError
        naming the parameter."""
        bad = ValueError(f'parameter {self.name} must be {self.kind}, got {value!r}')
        if self.kind == 'float':
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            value = float(value)
        elif self.kind in ('int', 'str', 'bool'):
            if isinstance(value, bool) != (self.kind == 'bool') or \
                    not isinstance(value, KINDS[self.kind]):
                raise bad
        else:  # a list
            try:
                if isinstance(value, (str, bytes)):
                    raise TypeError
                value = [KINDS[self.kind](x) for x in value]
            except (TypeError, ValueError):
                raise bad from None
        floats = [value] if self.kind == 'float' else value if self.kind == 'floats' else []
        for x in floats:
            if math.isnan(x) and not self.nan:
                raise ValueError(f'parameter {self.name} = {value}: NaN is not allowed')
            if math.isinf(x):
                raise ValueError(f'parameter {self.name} = {value}: must be finite')
        if self.low is not None and self.kind in ('float', 'int') and not \
                (self.kind == 'float' and math.isnan(value)) and \
                not self.low <= value <= self.high:
            raise ValueError(f'parameter {self.name} = {value} is outside '
                             f'[{self.low}, {self.high}]')
        items = value if isinstance(value, list) else [value]
        if self.choices and any(x not in self.choices for x in items):
            raise ValueError(f'parameter {self.name} = {value!r} is not one of '
                             f'{list(self.choices)}')
        return value


class ParamTable:
    """A node's parameters: the rows, their checks, their flags and their help."""

    def __init__(self, rows: list[Param]) -> None:
        self.rows = list(rows)
        self.by_name = {p.name: p for p in self.rows}

    def __iter__(self):
        return iter(self.rows)

    def typed(self, name: str, value: Any) -> Any:
        return self.by_name[name].typed(value)

    def help_rows(self) -> list[tuple]:
        return [(p.name, p.kind, p.default, p.description, p.read_only) for p in self.rows]

    def flag_overrides(self, prog: str, argv: list[str]) -> list[Parameter]:
        """The node's own flags (the arguments before --ros-args) as parameter overrides
        (they win over -p of the same name); an unknown flag exits 2 naming the nearest."""
        flags = [p for p in self.rows if p.flag]
        parser = argparse.ArgumentParser(prog=prog, add_help=False)
        for p in flags:
            many = p.kind in ('floats', 'strs')
            parser.add_argument(p.flag_name, dest=p.name, nargs='+' if many else None,
                                type=_flag_parser(p))
        opts, unknown = parser.parse_known_args(argv)
        if unknown:
            known = [p.flag_name for p in flags] + ['--help']
            word = unknown[0].split('=')[0]
            near = difflib.get_close_matches(word, known, n=1)
            hint = f'; did you mean {near[0]}?' if near else (
                f'; its flags are {known}' if flags else
                ' (it takes no flags: give parameters as --ros-args -p NAME:=VALUE)')
            print(f'{prog}: unknown argument {unknown[0]!r}{hint}', file=sys.stderr)
            raise SystemExit(2)
        return [Parameter(p.name, value=getattr(opts, p.name)) for p in flags
                if getattr(opts, p.name) is not None]


def _flag_parser(p: Param) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        kind = KINDS[p.kind]
        if kind is bool:
            if text.lower() not in ('true', 'false'):
                raise argparse.ArgumentTypeError(f'{text!r} is not true or false')
            return text.lower() == 'true'
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a {p.kind}') from None
    return parse


IMPLICIT_PARAMETERS = ('use_sim_time', 'start_type_description_service')
"""Parameters rclpy declares on every node."""


def undeclared_overrides(node: Node) -> list[str]:
    """Parameters given at start (-p, a params file) that the node does not declare: a typo
    that would otherwise be ignored silently. qos_overrides.* are rclpy's own."""
    given = set(getattr(node, '_parameter_overrides', {}) or {})
    return sorted(n for n in given if not node.has_parameter(n)
                  and n not in IMPLICIT_PARAMETERS and not n.startswith('qos_overrides.'))

def warn_discovery_range(node: Node) -> None:
    """Once per process: a node started without ROS_AUTOMATIC_DISCOVERY_RANGE discovers
    peers on the whole subnet (ROS 2's default); say how to keep it on this machine."""
    global _WARNED_RANGE
    if _WARNED_RANGE or os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
        return
    _WARNED_RANGE = True
    node.get_logger().warning(
        'ROS_AUTOMATIC_DISCOVERY_RANGE is not set: this node discovers peers on the whole '
        'subnet; export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST to keep DDS on this machine')


_WARNED_RANGE = False


def frame_prefix(setting: str, namespace: str) -> str:
    """The prefix of a node's frame ids: 'auto' is its namespace ('robot1/' under /robot1,
    '' at the root), anything else itself (with a trailing '/')."""
    if setting == 'auto':
        setting = namespace.strip('/')
    return f"{setting.strip('/')}/" if setting.strip('/') else ''


def robot_frame(prefix: str, robot: str, frame: str) -> str:
    """A frame id of one robot of a node (REP 105 under namespaces): the node's prefix, the
    robot's namespace within the node (a fleet's robot_0; '' for a one-robot node), the frame
    ('robot1/odom', 'robot_0/base_link')."""
    return prefix + (f'{robot}/' if robot else '') + frame


def qos_profile(spec: topics.QosSpec) -> QoSProfile:
    """The rclpy profile of a QoS of the topic table."""
    return QoSProfile(depth=spec.depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=(ReliabilityPolicy.RELIABLE if spec.reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local
                                  else DurabilityPolicy.VOLATILE))


READINGS_QOS = qos_profile(topics.READINGS)
LATCHED_QOS = qos_profile(topics.LATCHED)
COMMANDS_QOS = qos_profile(topics.COMMANDS)


def msg_class(msg_type: str):
    """The message class of a type name such as 'nav_msgs/msg/Odometry'."""
    pkg, _, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def topic_class(name: str):
    """The message class of a topic of the contract."""
    return msg_class(topics.topic(name).msg_type)


class GyreNode(Node):
    """A Node with the contract's subscriptions and the lockstep busy poll."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._polled: Node | None = None  # hidden helper node of the polled subscriptions
        self.busy_poll = 0.0
        self.poll_until = 0.0
        self.failure: tuple[int, str] | None = None
        """(exit status, message) once the node cannot go on (a full disk): spin_node stops
        it, runs on_exit and returns that status with the message, without a traceback."""
        self.undecodable: collections.Counter[str] = collections.Counter()
        """Messages dropped because they could not be decoded, per topic."""
        self._drop_logged: dict[str, float] = {}
        warn_discovery_range(self)

    # ---------------------------------------------------------------- faults of peers
    def publisher_names(self, topic: str) -> list[str]:
        """The nodes (namespace/name) that the graph says publish on a topic."""
        try:
            endpoints = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
        except Exception:  # noqa: BLE001 - a graph query during shutdown
            return []
        return sorted(f'{ep.node_namespace.rstrip("/")}/{ep.node_name}' for ep in endpoints)

    def publishers_of(self, topic: str) -> str:
        """The nodes publishing on a topic, for log lines about its messages (the message
        info of rclpy's raw subscriptions does not name the sender)."""
        names = self.publisher_names(topic)
        return f'one of the publishers {names}' if names else 'an unknown publisher'

    def dropped_message(self, topic: str, why: str) -> None:
        """Count and log (at most every 5 s per topic) a message that cannot be used: the
        node goes on."""
        self.undecodable[topic] += 1
        now = time.monotonic()
        if now - self._drop_logged.get(topic, -math.inf) >= 5.0:
            self._drop_logged[topic] = now
            self.get_logger().warning(
                f'{topic}: dropped a message from {self.publishers_of(topic)} ({why}); '
                f'{self.undecodable[topic]} dropped on this topic so far')

    def subscribe_messages(self, topic: str, callback: Callable[[Any], None],
                           qos: QoSProfile) -> None:
        """A subscription that hands callback the deserialised message of a contract topic;
        bytes that do not deserialise as its type are dropped and counted, never raised in
        the executor (which would end the node)."""
        msg_type = topic_class(topic)

        def on_data(data: bytes) -> None:
            try:
                msg = deserialize_message(data, msg_type)
            except Exception as e:  # noqa: BLE001 - rclpy raises RMWError and others
                self.dropped_message(topic, f'not a {msg_type.__name__}: '
                                                  f'{type(e).__name__}')
                return
            callback(msg)

        self.create_subscription(msg_type, topic, on_data, qos, raw=True)

    def subscribe_episode(self, assembler: ReadingAssembler, then: Callable[[], None],
                          on_episode: Callable[[EpisodeInfo, bool], None] | None = None,
                          namespace: str = '') -> None:
        """The latched episode and goal_pose topics (of the robot under `namespace`) into a
        ReadingAssembler, then() after each; on_episode(info, new_run) first for every
        episode message (new_run: it begins a new run). A bad episode message (malformed,
        another contract version) is logged and dropped."""
        def on_message(msg) -> None:
            try:
                info = EpisodeInfo.from_json(msg.data)
            except ValueError as e:
                self.dropped_message(topics.EPISODE, str(e))
                return
            new_run = assembler.on_episode(info)
            if on_episode is not None:
                on_episode(info, new_run)
            then()

        def on_goal(msg) -> None:
            goal = codec.goal_position(msg)
            if not np.isfinite(goal).all():
                self.dropped_message(topics.GOAL, f'non-finite goal {goal.tolist()}')
                return
            assembler.on_goal(codec.stamp_to_ns(msg.header.stamp), goal)
            then()

        self.subscribe_messages(topics.robot_topic(namespace, topics.EPISODE), on_message,
                                LATCHED_QOS)
        self.subscribe_messages(topics.robot_topic(namespace, topics.GOAL), on_goal,
                                LATCHED_QOS)

    def polled_subscription(self, topic: str, callback: Callable[[Any], None],
                            qos: QoSProfile, raw: bool = True) -> Callable[[], int]:
        """A subscription no executor serves; the returned drain() hands every queued
        message to callback and returns how many. The owner calls it from a timer: one batch
        per period instead of one executor dispatch per message, which costs more than a
        recorder or a viewer spends on the message.

        The subscription lives on a hidden helper node (`_<name>_polled`, no parameter
        services, no rosout) that is never added to an executor, under the topic name as
        this node resolves it (namespace and remapping included)."""
        if self._polled is None:
            self._polled = Node(f'_{self.get_name()}_polled', context=self.context,
                                use_global_arguments=False, enable_rosout=False,
                                start_parameter_services=False)
        msg_type = topic_class(topic)
        sub = self._polled.create_subscription(msg_type, self.resolve_topic_name(topic),
                                               callback, qos, raw=raw)

        def drain() -> int:
            taken = 0
            with sub.handle:
                while (msg_info := sub.handle.take_message(msg_type, raw)) is not None:
                    callback(msg_info[0])
                    taken += 1
            return taken

        return drain

    def steady_timer(self, period: float, callback: Callable[[], Any]):
        """A timer on wall time, also under use_sim_time (a lockstep sim runs its clock 50x
        faster than the wall)."""
        return self.create_timer(period, callback,
                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    def subscribe_readings(self, topic: str, sink: Callable[..., None],
                           read_as: str | None = None, poll_period: float = 0.0,
                           qos: QoSProfile = READINGS_QOS) -> Callable[[], int] | None:
        """Subscribe a per-step topic (odom, a sensor topic, cmd_vel/applied,
        cmd_vel/stamped) serialized and hand sink(stamp_ns, value) the value codec.fast_decode
        reads straight from the CDR bytes: no Python message objects on the hot path. Other
        encodings take the message-object path. read_as: the codec key when it is not the
        topic ('odom/state').

        poll_period > 0 (for a node that wants throughput, not latency: a live viewer): a
        polled_subscription drained every poll_period seconds of wall time. Returns its
        drain function (call it once more before closing, for the last messages), else
        None. Bytes that do not decode as the topic's type are counted and dropped."""
        key = read_as or topic
        msg_type = topic_class(topic)

        def on_data(data: bytes) -> None:
            decoded = codec.fast_decode(key, data)
            if decoded is None:
                try:
                    msg = deserialize_message(data, msg_type)
                    decoded = (codec.stamp_to_ns(msg.header.stamp), codec.decode(key, msg))
                except Exception as e:  # noqa: BLE001 - rclpy raises RMWError and others
                    self.dropped_message(topic, f'not a {msg_type.__name__}: '
                                                      f'{type(e).__name__}')
                    return
            sink(*decoded)

        if poll_period <= 0:
            self.create_subscription(msg_type, topic, on_data, qos, raw=True)
            return None
        drain = self.polled_subscription(topic, on_data, qos)
        self.steady_timer(poll_period, drain)
        return drain

    def declare_table(self, table: ParamTable, later: Iterable[str] = ()) -> dict[str, Any]:
        """Declare every parameter of the table, check the values given at start
        (ValueError naming the parameter: spin_node exits 2) and at every runtime set
        (refused with the reason); returns the values. A parameter given at start that
        neither the table nor `later` (what the node declares itself afterwards) has is
        refused, naming the nearest declared one."""
        for p in table:
            self.declare_parameter(p.name, p.default, p.descriptor())
        unknown = [n for n in undeclared_overrides(self) if n not in later]
        if unknown:
            names = sorted([*table.by_name, *later])
            near = difflib.get_close_matches(unknown[0], names, n=1)
            raise ValueError(f'{unknown[0]} is not a parameter of {self.get_name()}'
                             + (f'; did you mean {near[0]}?' if near else f'; it has {names}'))
        values = {p.name: table.typed(p.name, self.get_parameter(p.name).value)
                  for p in table}

        def on_set(params) -> SetParametersResult:
            for q in params:
                if q.name in table.by_name:
                    try:
                        table.typed(q.name, q.value)
                    except ValueError as e:
                        return SetParametersResult(successful=False, reason=str(e))
            return SetParametersResult(successful=True)

        self.add_on_set_parameters_callback(on_set)
        return values

    def use_busy_poll(self, value: float) -> None:
        """The busy_poll parameter's value (a row of the node's table, BUSY_POLL), followed
        at runtime."""
        self.busy_poll = value

        def on_set(params) -> SetParametersResult:
            for p in params:
                if p.name == 'busy_poll':
                    self.busy_poll = float(p.value)
            return SetParametersResult(successful=True)

        self.add_on_set_parameters_callback(on_set)

    def await_reply(self) -> None:
        """The node has published what another node answers within about a millisecond:
        the spin loop polls for callbacks without sleeping for busy_poll seconds. On a VM a
        process that sleeps between the steps of a lockstep loop wakes late (an idle virtual
        CPU halts), a third of the step (docs/performance.md)."""
        self.poll_until = time.monotonic() + self.busy_poll

    def destroy_node(self) -> None:
        if self._polled is not None:
            self._polled.destroy_node()
            self._polled = None
        super().destroy_node()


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
    single the SingleThreadedExecutor. The events executor does no per-wake-up Python work;
    the single-threaded one rebuilds its wait set from every entity of the node each time
    (docs/performance.md compares them: `GYRE_ROS_EXECUTOR=single gyre bench ros`)."""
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


YIELD_TAKEN = 50e-6
"""A sched_yield that returns later than this ran another thread: the CPU is contended."""
sched_yield = getattr(os, 'sched_yield', lambda: time.sleep(0))  # not on macOS
BUSY_POLL_PARAM = Param(
    'busy_poll', 'float', BUSY_POLL, 'wall seconds to poll for the answer to what the node '
    'just published (lockstep) before sleeping: polling keeps the CPU awake, so the answer is '
    'taken at once instead of after the wake-up of an idle CPU (0: always sleep)',
    low=0.0, high=0.1)


def print_help(prog: str, doc: str | None, params: list[tuple], argv: list[str]) -> bool:
    """`prog --help` (before any --ros-args): print the node's usage and parameters (name,
    type, default, description, read-only) and return True; the node is not started."""
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if not ({'-h', '--help'} & set(own)):
        return False
    lines = [f'usage: {prog} [--ros-args -p NAME:=VALUE ... -r __ns:=/NAMESPACE]\n',
             (doc or '').strip().split('\n\n')[0] + '\n',
             'parameters (ros2 param describe shows the same):']
    for name, kind, default, description, read_only in params:
        ro = ', read-only at runtime' if read_only else ''
        lines.append(f'  {name} ({kind}, default {default!r}{ro})\n      {description}')
    try:
        print('\n'.join(lines), flush=True)
    except BrokenPipeError:  # `--help | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return True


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
    except (ValueError, TypeError, ParameterException) as e:
        # ValueError: the node's own check; rclpy's: a wrong type or a read-only override
        print(f'{prog}: invalid parameter: {" ".join(str(e).split())}', file=sys.stderr)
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
        while not stop.requested and rclpy.ok() and node.failure is None and \
                not (future is not None and future.done()):
            if time.monotonic() < node.poll_until:
                executor.spin_once(timeout_sec=0.0)  # see await_reply
                yielded = time.perf_counter()
                sched_yield()  # the CPU stays awake, yet the DDS threads run at once
                if time.perf_counter() - yielded > YIELD_TAKEN:
                    # another process took this CPU: sleep instead, so that the answer
                    # wakes this thread (a wake-up preempts; a polling thread would wait
                    # for the other one's time slice)
                    node.poll_until = 0.0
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
            node.destroy_node()
            rclpy.try_shutdown()
    if node.failure is not None:
        print(f'{prog}: {node.failure[1]}', file=sys.stderr)
        return node.failure[0]
    return 0
