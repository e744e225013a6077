"""sim_node: the flow simulator as a ROS 2 node (docs/design.md, docs/ros.md).

Publishes the global /clock, odom, one topic per sensor of the sensor table (flow/velocity,
flow/vorticity), the latched goal_pose, flow/params and episode, and cmd_vel/applied;
subscribes cmd_vel/stamped (or cmd_vel); serves `reset` (std_srvs/Trigger).

A fleet (robots:=N, or robot_names): N robots in one flow with one /clock, each on the
contract's topics under its own namespace (robot_0/odom, ...) with its own frames
(robot_0/odom, robot_0/base_link), start, goal and episode record. One robot (the default)
uses the node's own topics. neighbours:=k adds each robot's neighbours topic: its k nearest
fleet-mates relative to it (geometry_msgs/PoseArray), for policies trained with neighbours.

lockstep: publish the readings of step k (one stamp), wait for the command of every robot
that answers them (cmd_vel/stamped with that stamp; or, with lockstep_source:=cmd_vel, the
first cmd_vel after them), step, repeat. Stale and duplicate commands are dropped and counted.
If an answer does not come within lockstep_resend seconds the readings are sent again (same
stamp); what it waits for is logged every few seconds. With lockstep_timeout > 0 one robot's
episode ends as aborted; a fleet robot that has not answered by then holds its command at
zero for that step (counted as timed_out and logged), and the fleet goes on.
realtime: a wall timer at real_time_factor / dt; zero-order hold of each robot's latest
cmd_vel, zero after cmd_timeout seconds without one.

No peer's fault stops the node: undecodable messages are counted and dropped, non-finite
commands rejected, several answering publishers named, an unwritable summary file logged.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from collections import deque
from typing import Callable

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from std_srvs.srv import Trigger

from gyre_agent.base_node import (BUSY_POLL_PARAM, COMMANDS_QOS, LATCHED_QOS, READINGS_QOS,
                                  GyreNode, Param, ParamTable, frame_prefix, print_help,
                                  robot_frame, spin_node, topic_class)
from gyre_agent.contract import codec, topics
from gyre_agent.contract.constants import DT, HORIZON
from gyre_agent.contract.readings import MAX_NEIGHBOURS
from gyre_agent.contract.sensors import SENSORS
from gyre_sim.dynamics import INTEGRATORS
from gyre_sim.episodes import PRESETS, TASK_RANGE_KEYS
from gyre_sim.flows import FLOWS
from gyre_sim.simulator import MODES, SimConfig, Simulator

NAN = float('nan')
FLOW_PARAMS = [(name, flow.param_descriptions[name], flow.param_bounds[name])
               for flow in FLOWS.values() for name in flow.param_names]
"""(name, description, bounds) of every parameter a preset's flow draws: one pin each."""
RANGE_KEYS = TASK_RANGE_KEYS + tuple(name for name, _, _ in FLOW_PARAMS)


TABLE = ParamTable([
    Param('mode', 'str', 'lockstep', f'{" | ".join(MODES)}: wait for the command of each step, '
          'or step on a wall timer', read_only=True, choices=MODES),
    Param('real_time_factor', 'float', 1.0, 'realtime mode: simulated seconds per wall second',
          low=1e-3, high=1e3),
    Param('seed', 'int', 0, 'seed of the episode sequence (the draws of '
          'DoubleGyreNavEnv.reset(seed))', read_only=True, low=0, high=2**63 - 1),
    Param('episodes', 'int', 0, 'episodes to run, then exit; 0 runs forever', low=0,
          high=2**31 - 1),
    Param('preset', 'str', 'paper', 'flow preset: ' + ' | '.join(sorted(PRESETS)),
          choices=tuple(sorted(PRESETS))),
    Param('start', 'floats', [NAN], 'pinned start [x, y] in m; [nan] draws it', nan=True),
    Param('goal', 'floats', [NAN], 'pinned goal [x, y] in m; [nan] draws it', nan=True),
    *[Param(name, 'float', NAN, f'pinned {desc}; nan draws it', low=lo, high=hi, nan=True)
      for name, desc, (lo, hi) in FLOW_PARAMS],
    *[Param(f'ranges.{k}', 'floats', [NAN], f"range [low, high] of {k}; [nan] keeps the "
            "preset's", nan=True) for k in RANGE_KEYS],
    Param('flow', 'str', 'double_gyre', 'the flow: double_gyre, or the path of a CF NetCDF / '
          'Zarr file of u, v over (time, y, x) (gyre flow check FILE)', read_only=True),
    Param('robots', 'int', 1, 'robots in the flow (a fleet: namespaces robot_0 .. '
          'robot_{N-1}; 1: the node\'s own topics)', read_only=True, low=1,
          high=topics.MAX_ROBOTS),
    Param('robot_names', 'strs', [''], "the fleet's namespaces, relative to the node's "
          "(['']: robot_0 .. robot_{N-1} for robots > 1)", read_only=True),
    Param('neighbours', 'int', 0, "a fleet: publish each robot's k nearest fleet-mates "
          '(relative positions, nearest first) on its neighbours topic, for a policy trained '
          'with neighbours (k < robots; 0: none)', read_only=True, low=0,
          high=MAX_NEIGHBOURS),
    Param('dt', 'float', DT, 'control step in s', low=1e-6, high=10.0),
    Param('horizon', 'int', HORIZON, 'steps per episode', low=1, high=10**7),
    Param('integrator', 'str', 'rk4', ' | '.join(INTEGRATORS), choices=tuple(INTEGRATORS)),
    *[Param(s.noise_parameter, 'float', 0.0, f'std ({s.unit}) of Gaussian noise on '
            f'{s.topic} readings', low=0.0, high=1e3) for s in SENSORS.values()],
    Param('cmd_timeout', 'float', 0.5, 'realtime: wall seconds without cmd_vel after which '
          'u = 0', low=1e-3, high=1e6),
    Param('lockstep_source', 'str', 'stamped', 'lockstep answers: stamped (cmd_vel/stamped) '
          'or cmd_vel (plain Twist, for third-party controllers)', read_only=True,
          choices=('stamped', 'cmd_vel')),
    Param('lockstep_resend', 'float', 1.0, 'lockstep: resend the readings after this many '
          'wall seconds without an answer', low=1e-3, high=1e6),
    Param('lockstep_timeout', 'float', 0.0, 'lockstep: end the episode as aborted after this '
          'many wall seconds without an answer (0: wait for ever, saying so)', low=0.0,
          high=1e9),
    Param('summary_path', 'str', '', 'append one JSON line per finished episode to this file '
          '(its folder must exist)'),
    Param('wait_subscribers', 'int', 1, 'start once odom has this many subscriptions and, in '
          'lockstep, a node publishes the commands (0: at once, nobody waited for)', low=0,
          high=1000),
    Param('start_delay', 'float', 1.0, 'wall seconds to wait after that (both modes), so the '
          'other nodes (a recorder) finish discovering each other', low=0.0, high=3600.0),
    Param('publish_clock', 'bool', True, 'publish the global /clock (false for a second '
          'simulator on the same domain: one clock per domain, as with Gazebo)',
          read_only=True),
    Param('publish_tf', 'bool', True, 'broadcast odom_frame -> base_frame on the global /tf '
          'at every step (for RViz, Nav2)', read_only=True),
    Param('fleet_topic', 'bool', False, 'simulation speed: every robot\'s readings of a step '
          'in one fleet/readings message and the answers from fleet/cmd (policy_node '
          'fleet_topic:=true), instead of the per-robot odom, sensor and command topics; '
          'episode, goal_pose and flow/params stay per robot (nothing to record or view per '
          'step)', read_only=True),
    Param('frame_prefix', 'str', 'auto', "prefix of both frames: auto (the node's namespace "
          "and '/': robot1/odom, robot1/base_link; none at the root, REP 105), or given",
          read_only=True),
    Param('odom_frame', 'str', codec.FRAME_ID, 'frame of odom, goal_pose, the readings and '
          'commands (REP 105: odom)', read_only=True),
    Param('base_frame', 'str', codec.CHILD_FRAME_ID, "the robot's frame, odom's "
          'child_frame_id (REP 105: base_link)', read_only=True),
    BUSY_POLL_PARAM,
])
def _nan_list(v) -> bool:
    return len(v) == 0 or all(isinstance(x, float) and math.isnan(x) for x in v)


def config_from(raw: dict) -> SimConfig:
    """ROS parameter values -> validated SimConfig (ValueError names the bad parameter)."""
    values = {name: TABLE.typed(name, v) for name, v in raw.items() if name in TABLE.by_name}
    pinned = []
    for key in ('start', 'goal'):
        v = values[key]
        if not _nan_list(v):
            if len(v) != 2:
                raise ValueError(f'parameter {key} must be [x, y], got {v}')
            pinned.append((key, (v[0], v[1])))
    for key, _, _ in FLOW_PARAMS:
        if not math.isnan(values[key]):
            pinned.append((key, values[key]))
    ranges = []
    for key in RANGE_KEYS:
        v = values[f'ranges.{key}']
        if not _nan_list(v):
            if len(v) != 2:
                raise ValueError(f'parameter ranges.{key} must be [low, high], got {v}')
            ranges.append((key, (v[0], v[1])))
    check_summary_path(values['summary_path'])
    return SimConfig(
        mode=values['mode'], real_time_factor=values['real_time_factor'],
        seed=values['seed'], episodes=values['episodes'], preset=values['preset'],
        pinned=tuple(pinned), ranges=tuple(ranges), dt=values['dt'],
        horizon=values['horizon'], integrator=values['integrator'],
        sensor_noise=tuple((name, values[s.noise_parameter]) for name, s in SENSORS.items()),
        cmd_timeout=values['cmd_timeout'], flow=values['flow'],
        robots=topics.fleet_namespaces(values['robots'], values['robot_names']),
        neighbours=values['neighbours'])


def check_summary_path(path: str) -> None:
    if not path:
        return
    if os.path.isdir(path):
        raise ValueError(f'parameter summary_path = {path!r} is a directory, not a file')
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f'parameter summary_path = {path!r}: folder {folder} does not exist')
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise ValueError(f'parameter summary_path = {path!r}: not writable')


EPISODE_COUNTS = ('rejected_nonfinite', 'stale', 'duplicate', 'resent')
FLEET_COUNTS = ('timed_out',)
"""A fleet robot's steps without an answer within lockstep_timeout (held at zero)."""
ANSWERED_MEMORY = 256
"""How many of a robot's last answered stamps are kept: a second answer to any of them counts as
duplicate (a second policy, up to this many steps late), not stale."""


class Robot:
    """One robot's end of the node: its topics (under its namespace), frames, publishers,
    and what its lockstep waits for."""

    def __init__(self, node: 'SimNode', index: int, namespace: str, prefix: str) -> None:
        self.index, self.namespace = index, namespace
        self.label = namespace or node.get_name()
        self.odom_frame = robot_frame(prefix, namespace, node.values['odom_frame'])
        self.base_frame = robot_frame(prefix, namespace, node.values['base_frame'])
        self.encoder = codec.Encoder(self.odom_frame, self.base_frame)
        self.fleet = namespace != ''
        self.counts = dict.fromkeys(EPISODE_COUNTS + (FLEET_COUNTS if self.fleet else ()), 0)
        self.latencies: list[float] = []  # readings sent -> answer received, this episode
        self.waiting = False  # lockstep: the readings of the current step await its answer
        self.last_answered = -1  # realtime: the newest stamp whose latency was measured
        self.answered: deque[int] = deque(maxlen=ANSWERED_MEMORY)  # lockstep stamps answered
        self.latest_cmd = np.zeros(2)
        self.latest_cmd_time = -math.inf
        self.messages: list[tuple[str, bytes]] = []  # the current step's readings

    def topic(self, name: str) -> str:
        return topics.robot_topic(self.namespace, name)

    def reset_counts(self) -> None:
        self.counts = dict.fromkeys(self.counts, 0)
        self.latencies = []


class TappedPublisher:
    """A publisher that also queues what it sent, (topic, type, CDR bytes), for a writer
    (SimNode.tap)."""

    def __init__(self, publisher, msg_type: str, queue: list) -> None:
        self.publisher, self.msg_type, self.queue = publisher, msg_type, queue
        self.topic_name = publisher.topic_name  # resolved once (a property of rclpy's)

    def publish(self, msg) -> None:
        self.publisher.publish(msg)
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        self.queue.append((self.topic_name, self.msg_type, data))

    def __getattr__(self, name: str):  # the rest of the Publisher interface
        return getattr(self.publisher, name)


class SimNode(GyreNode):
    def __init__(self, overrides: list[Parameter] | None = None,
                 table: ParamTable = TABLE) -> None:
        """table: TABLE, or TABLE with a wrapper's own parameters added (recording)."""
        super().__init__('sim_node', parameter_overrides=overrides or [])
        self.values = self.declare_table(table)  # ValueError: reported by spin_node
        self.cfg = config_from(self.values)
        self.use_busy_poll(self.values['busy_poll'])
        self.sim = Simulator(self.cfg)
        prefix = frame_prefix(self.values['frame_prefix'], self.get_namespace())
        self.robots = [Robot(self, i, name, prefix) for i, name in enumerate(self.cfg.robots)]
        self.fleet = self.sim.n > 1
        self.add_on_set_parameters_callback(self._on_set_parameters)

        def publisher(name: str, qos=READINGS_QOS):
            return self.create_publisher(topic_class(name), name, qos)

        # (robot index, contract topic) -> publisher; the node's own ones under index None
        self.publishers_by_topic: dict[tuple[int | None, str], object] = {}
        self.fleet_topic = self.values['fleet_topic']
        self._tapped: list[tuple[str, str, bytes]] = []  # tap: published, not yet written
        self._fleet_message = None  # fleet_topic: the current step's fleet/readings
        if self.fleet_topic:
            self.publishers_by_topic[None, topics.FLEET_READINGS] = \
                publisher(topics.FLEET_READINGS)
        for r in self.robots:
            per_step = () if self.fleet_topic else \
                (topics.ODOM, topics.CMD_APPLIED, *(s.topic for s in SENSORS.values()),
                 *((topics.NEIGHBOURS,) if self.cfg.neighbours else ()))
            for name in per_step:
                self.publishers_by_topic[r.index, name] = publisher(r.topic(name))
            for name in (topics.EPISODE, topics.GOAL, topics.PARAMS):
                self.publishers_by_topic[r.index, name] = publisher(r.topic(name), LATCHED_QOS)
        if self.values['publish_clock']:
            self.publishers_by_topic[None, topics.CLOCK] = publisher(topics.CLOCK)
        if self.values['publish_tf']:
            try:
                self.publishers_by_topic[None, topics.TF] = publisher(topics.TF)
            except ImportError:  # tf2_msgs: not a PyPI wheel; make setup builds it
                self.get_logger().warning('tf2_msgs is not importable: /tf is not broadcast '
                                          '(python scripts/build_tf2_msgs.py builds it)')
        # lockstep reads one of the two command topics; a subscription to the other would
        # cost both nodes a delivery per step for a message that is dropped
        source = self.values['lockstep_source'] if self.cfg.mode == 'lockstep' else ''
        self.command_topic = topics.CMD_VEL if source == 'cmd_vel' else topics.CMD_STAMPED
        if self.fleet_topic:
            self.command_topic = topics.FLEET_CMD
            self.subscribe_messages(topics.FLEET_CMD, self._on_fleet_cmd, COMMANDS_QOS)
        for r in self.robots if not self.fleet_topic else ():
            if source != 'stamped':
                self.subscribe_messages(r.topic(topics.CMD_VEL),
                                        lambda msg, r=r: self._on_cmd_vel(r, msg),
                                        COMMANDS_QOS)
            if source != 'cmd_vel':
                # read straight from the CDR bytes, like the readings in policy_node
                self.subscribe_readings(r.topic(topics.CMD_STAMPED),
                                        lambda ns, u, r=r: self._on_cmd_stamped(r, ns, u),
                                        read_as=topics.CMD_STAMPED, qos=COMMANDS_QOS)
        self.create_service(Trigger, topics.RESET_SERVICE, self._on_reset)

        self.done = Future()
        self.episode_wall = time.monotonic()
        self.last_sent = 0.0
        self.wait_since = 0.0  # lockstep: when the readings now awaiting answers went out
        self.answers = np.zeros((self.sim.n, 2))  # lockstep: the current step's commands
        self.created = time.monotonic()
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.wall = wall
        if self.cfg.mode == 'lockstep':
            self.timer = self.create_timer(0.01, self._lockstep_tick, clock=wall)
        else:
            self.timer = self.create_timer(self.cfg.dt / self.cfg.real_time_factor,
                                           self._realtime_tick, clock=wall)
        self.started = False
        self.ready_since: float | None = None
        self._clock_message: bytes | None = None
        self._tf_batch = codec.TfBatch([(r.odom_frame, r.base_frame) for r in self.robots])
        self._tf_message: bytes | None = None
        self.unanswered = 0  # lockstep: robots whose answer to the current step is awaited
        self.sent_at: dict[int, float] = {}  # realtime: stamp -> when its readings went out
        fleet = f', a fleet of {self.sim.n} robots' if self.fleet else ''
        self.get_logger().info(f'{self.cfg.mode} simulator, preset {self.cfg.preset}, seed '
                               f'{self.cfg.seed}, episodes {self.cfg.episodes or "forever"}'
                               + fleet)

    def tap(self, write: Callable[[str, str, bytes], None]) -> None:
        """Hand write(topic, message type, CDR bytes) every message this node publishes on a
        recorded topic, in order: an in-process recorder (gyre_trainer's recording_sim_node),
        which costs the lockstep loop no DDS delivery to another process. The messages of a
        step are written once they are all out, while the policies compute (flush_tap);
        latched ones are serialized once each."""
        self._tap_write = write
        for key, pub in list(self.publishers_by_topic.items()):
            row = topics.topic(key[1])
            if row.recorded:
                self.publishers_by_topic[key] = TappedPublisher(pub, row.msg_type,
                                                                self._tapped)

    def flush_tap(self) -> None:
        """Write what the tapped publishers sent since the last flush."""
        queued, self._tapped[:] = self._tapped[:], []
        for item in queued:
            self._tap_write(*item)

    @property
    def waiting(self) -> bool:
        """lockstep: some robot's answer to the current step is still awaited."""
        return self.unanswered > 0

    def _await_all(self) -> None:
        lockstep = self.cfg.mode == 'lockstep'
        for r in self.robots:
            r.waiting = lockstep
        self.unanswered = len(self.robots) if lockstep else 0

    def _answered(self, r: Robot) -> None:
        if r.waiting:
            r.waiting = False
            self.unanswered -= 1

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self.values)
        for p in params:
            if p.name in TABLE.by_name:
                values[p.name] = p.value
        try:
            cfg = config_from(values)
            values = {name: TABLE.typed(name, v) if name in TABLE.by_name else v
                      for name, v in values.items()}
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.values, self.cfg = values, cfg
        self.sim.reconfigure(cfg)
        if cfg.mode == 'realtime':
            self.timer.cancel()
            self.timer = self.create_timer(cfg.dt / cfg.real_time_factor, self._realtime_tick,
                                           clock=self.wall)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ publishing
    def _publish_episode(self) -> None:
        self.sim.begin_episode()
        for r in self.robots:
            self._publish_latched(r)

    def _publish_latched(self, r: Robot) -> None:
        for name, msg in self.sim.episode_messages(r.odom_frame, r.index):
            self.publishers_by_topic[r.index, name].publish(msg)

    def _publish_readings(self) -> None:
        ns = self.sim.stamp_ns
        if self.fleet_topic:
            r = self.sim.readings()
            self._fleet_message = codec.fleet_readings_msg(
                ns, r.position, r.sensors, r.neighbours if self.cfg.neighbours else None)
        else:
            # serialized straight from the values: no message objects on the per-step path
            per_robot = self.sim.robot_messages([r.encoder for r in self.robots])
            for r, messages in zip(self.robots, per_robot):
                r.messages = messages
        if (None, topics.TF) in self.publishers_by_topic:
            self._tf_message = self._tf_batch.encode(ns, self.sim.core.position)
        self._clock_message = self.robots[0].encoder.clock(ns)
        self._send_last_messages(self.robots)
        self.wait_since = self.last_sent

    def _send_last_messages(self, robots: list[Robot]) -> None:
        # the readings first (odom last of each robot's), /tf (every robot's transform in one
        # message), /clock while the policies compute
        if self.fleet_topic:
            self.publishers_by_topic[None, topics.FLEET_READINGS].publish(self._fleet_message)
        for r in robots if not self.fleet_topic else ():
            for name, data in r.messages:
                self.publishers_by_topic[r.index, name].publish(data)
        tf = self.publishers_by_topic.get((None, topics.TF))
        if tf is not None:
            tf.publish(self._tf_message)
        self.last_sent = time.monotonic()
        if self.cfg.mode == 'realtime':  # when each recent stamp went out: the latencies
            self.sent_at[self.sim.stamp_ns] = self.last_sent
            while len(self.sent_at) > 64:
                del self.sent_at[next(iter(self.sent_at))]
        clock = self.publishers_by_topic.get((None, topics.CLOCK))
        if clock is not None:
            clock.publish(self._clock_message)
        if self._tapped:
            self.flush_tap()
        if self.cfg.mode == 'lockstep':
            self.await_reply()

    def _advance(self, u: np.ndarray) -> None:
        """Apply u (N, 2) to the current step, publish what follows (next step or next
        episode)."""
        applied_ns = self.sim.stamp_ns
        result = self.sim.step_fleet(u)
        self._publish_readings()  # step k+1 (k+1 == horizon: the final readings)
        for r in self.robots if not self.fleet_topic else ():
            self.publishers_by_topic[r.index, topics.CMD_APPLIED].publish(
                r.encoder.twist_stamped(applied_ns, result.applied[r.index]))
        if result.done:
            self._finish_episode(self.sim.finished[-self.sim.n:])

    def _summary(self, r: Robot, base: dict) -> dict:
        s = dict(base, **r.counts)
        s['wall_s'] = time.monotonic() - self.episode_wall
        s['command_publishers'] = self.publisher_names(self._command_topic(r))
        s['undecodable'] = dict(self.undecodable)
        if r.latencies:
            lat = np.array(r.latencies)
            s['latency_p50_ms'] = float(np.percentile(lat, 50) * 1e3)
            s['latency_p99_ms'] = float(np.percentile(lat, 99) * 1e3)
        return s

    def _finish_episode(self, rows: list[dict], then_next: bool = True) -> None:
        """Log and record the episode that ended (a row per robot), reset the per-episode
        counters, and start the next episode (or stop when all are done)."""
        rows = [self._summary(r, row) for r, row in zip(self.robots, rows)]
        for r in self.robots:
            r.reset_counts()
        self.episode_wall = time.monotonic()
        s = rows[0]
        why = f" ABORTED ({s['aborted']})" if 'aborted' in s else ''
        if self.fleet:
            self.get_logger().info(
                f"episode {s['episode']}{why}: {sum(x['success'] for x in rows)} of "
                f"{len(rows)} robots succeeded, mean return "
                f"{np.mean([x['return'] for x in rows]):.2f}, smallest separation "
                f"{s['min_separation']:.3f} m, {sum(x['timed_out'] for x in rows)} "
                'robot-steps timed out')
        else:
            self.get_logger().info(
                f"episode {s['episode']}{why}: success={s['success']} hits={s['hits']} "
                f"return={s['return']:.2f} distance_cost={s['distance_cost']:.2f} "
                f"control_cost={s['control_cost']:.2f}")
        self._write_summary(rows)
        if self.sim.all_done:
            for r in self.robots:
                self._answered(r)
            self.timer.cancel()
            self._drain()
            if not self.done.done():
                self.done.set_result(True)
            return
        if then_next:
            self._publish_episode()
            self._publish_readings()
            self._await_all()

    def _write_summary(self, rows: list[dict]) -> None:
        path = self.values['summary_path']
        if not path:
            return
        try:
            with open(path, 'a') as f:
                f.write(''.join(json.dumps(s) + '\n' for s in rows))
        except OSError as e:  # a full disk, a folder removed since: the run goes on
            self.get_logger().error(f'cannot write the episode summary to {path}: {e}',
                                    throttle_duration_sec=10.0)

    def _drain(self, timeout_s: float = 5.0) -> None:
        """Wait until every reliable subscriber acknowledged what was published.

        Without it an exiting node can take its last readings with it: a recorder or a
        listener slower than the policy misses the tail of the final episode.
        """
        deadline = time.monotonic() + timeout_s
        for pub in self.publishers_by_topic.values():
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.get_logger().warning(
                    f'{pub.topic_name}: not every subscriber acknowledged the last messages '
                    f'within {timeout_s:g} s')

    # ------------------------------------------------------------------ peers
    def _peers_ready(self) -> bool:
        want = self.values['wait_subscribers']
        if want == 0:
            return True  # at once, whoever listens or answers
        missing = []
        for r in self.robots:
            readings = (None, topics.FLEET_READINGS) if self.fleet_topic else \
                (r.index, topics.ODOM)
            have = self.publishers_by_topic[readings].get_subscription_count()
            topic = self._command_topic(r)
            answers = self.cfg.mode == 'realtime' or \
                self.count_publishers(self.resolve_topic_name(topic)) > 0
            if have < want:
                name = topics.FLEET_READINGS if self.fleet_topic else r.topic(topics.ODOM)
                missing.append(f'{name} has {have} of {want} subscribers')
            if not answers:
                missing.append(f'nobody publishes {topic}')
        if missing:
            waited = time.monotonic() - self.created
            if waited > 5.0:
                more = f' (and {len(missing) - 4} more)' if len(missing) > 4 else ''
                self.get_logger().warning(f'waiting {waited:.0f} s to start: '
                                          + ', '.join(missing[:4]) + more,
                                          throttle_duration_sec=10.0)
            return False
        return True

    def _start_due(self) -> bool:
        """Step 0 goes out once the peers have been there for start_delay seconds (a
        recorder would miss it otherwise)."""
        if not self._peers_ready():
            self.ready_since = None
            return False
        if self.ready_since is None:
            self.ready_since = time.monotonic()
        return time.monotonic() - self.ready_since >= self.values['start_delay']

    def _start(self) -> bool:
        """Publish the first episode once the peers are ready; True while not started."""
        if self.started:
            return False
        if self._start_due():
            self.started = True
            self.episode_wall = time.monotonic()
            self._publish_episode()
            self._publish_readings()
            self._await_all()
        return True

    # ------------------------------------------------------------------ lockstep
    def _lockstep_tick(self) -> None:
        if self.done.done() or self._start() or not self.waiting:
            return
        now = time.monotonic()
        waited = now - self.wait_since
        late = [r for r in self.robots if r.waiting]
        timeout = self.values['lockstep_timeout']
        if timeout > 0 and waited > timeout:
            if not self.fleet:
                self._answered(self.robots[0])
                self._finish_episode(self.sim.abort(
                    f'no valid answer on {self.command_topic} to stamp {self.sim.stamp_ns} in '
                    f'{waited:.1f} s (lockstep_timeout)'))
                return
            for r in late:
                self._answered(r)
                r.counts['timed_out'] += 1
                self.answers[r.index] = 0.0
            self.get_logger().warning(
                f'no answer to stamp {self.sim.stamp_ns} within {timeout:g} s from '
                f'{", ".join(r.label for r in late[:8])}'
                + (f' and {len(late) - 8} more' if len(late) > 8 else '')
                + ': they hold still (zero command) for this step', throttle_duration_sec=5.0)
            self._step_fleet()
            return
        if now - self.last_sent > self.values['lockstep_resend']:
            for r in late:
                r.counts['resent'] += 1
            self._publish_readings_again(late)
            r = late[0]
            names = self.publisher_names(self._command_topic(r))
            who = f'{len(late)} of {self.sim.n} robots ({", ".join(x.label for x in late[:8])})' \
                if self.fleet else ''
            self.get_logger().warning(
                f'waiting {waited:.0f} s for the answer on {self._command_topic(r)} to '
                f'stamp {self.sim.stamp_ns} (episode {self.sim.episode_index}, step '
                f'{self.sim.k}){" from " + who if who else ""}; publishers: '
                f'{", ".join(names) or "none"}; this episode '
                f"{r.counts['rejected_nonfinite']} non-finite, {r.counts['stale']} stale "
                f"commands; resent {r.counts['resent']} times"
                + (f'; {"holds it still" if self.fleet else "aborts"} at {timeout:g} s'
                   if timeout > 0 else ''),
                throttle_duration_sec=5.0)

    def _publish_readings_again(self, robots: list[Robot]) -> None:
        # The same messages again (same stamp, same noise draw); the latched ones too, for a
        # late joiner.
        for r in robots:
            self._publish_latched(r)
        self._send_last_messages(robots)

    def _finite(self, r: Robot, u: np.ndarray) -> bool:
        if math.isfinite(u[0]) and math.isfinite(u[1]):
            return True
        r.counts['rejected_nonfinite'] += 1
        self.get_logger().warning(f'rejected non-finite command {u.tolist()} '
                                  f'{"from " + r.label + " " if self.fleet else ""}'
                                  f"({r.counts['rejected_nonfinite']} this episode)",
                                  throttle_duration_sec=1.0)
        return False

    def _command_topic(self, r: Robot) -> str:
        """Where robot r's answers come from (the fleet's one topic with fleet_topic)."""
        return self.command_topic if self.fleet_topic else r.topic(self.command_topic)

    def _on_fleet_cmd(self, msg) -> None:
        try:
            ns, _, rows = codec.fleet_batch(msg, codec.FLEET_CMD_FIELDS)
            index = rows[:, 0]
            if not np.all((index >= 0) & (index < self.sim.n) & (index == np.round(index))):
                raise ValueError(f'robot indices {index[:8].tolist()} outside the fleet of '
                                 f'{self.sim.n}')
        except ValueError as e:
            self.dropped_message(topics.FLEET_CMD, str(e))
            return
        for i, ux, uy in rows:
            self._stamped_command(self.robots[int(i)], ns, np.array([ux, uy]))

    def _on_cmd_stamped(self, r: Robot, ns: int, u: np.ndarray) -> None:
        if self.cfg.mode != 'realtime' and self.values['lockstep_source'] != 'stamped':
            return
        self._stamped_command(r, ns, u)

    def _stamped_command(self, r: Robot, ns: int, u: np.ndarray) -> None:
        if self.cfg.mode == 'realtime':
            sent = self.sent_at.get(ns)
            if sent is not None and ns > r.last_answered:  # its latency, once per stamp
                r.latencies.append(time.monotonic() - sent)
                r.last_answered = ns
            self._hold(r, u)
            return
        if not self.started:
            return
        if not r.waiting or ns != self.sim.stamp_ns:
            key = 'duplicate' if ns in r.answered else 'stale'
            r.counts[key] += 1
            if key == 'duplicate' and r.counts['duplicate'] > r.counts['resent'] + 1:
                # more answers to a step than the step was sent: a second policy answers
                topic = self._command_topic(r)
                names = self.publisher_names(topic)
                self.get_logger().warning(
                    f'{r.counts["duplicate"]} duplicate answers in this episode: more than '
                    f'one node answers the readings on {topic} '
                    f'({", ".join(names)}); the first answer to each step wins',
                    throttle_duration_sec=10.0)
            return
        if not self._finite(r, u):
            return
        self._answer(r, u)

    def _on_cmd_vel(self, r: Robot, msg) -> None:
        u = codec.twist_command(msg)
        if self.cfg.mode == 'realtime':
            self._hold(r, u)
            return
        if self.values['lockstep_source'] != 'cmd_vel' or not self.started:
            return
        if not r.waiting:
            r.counts['stale'] += 1
            return
        if self._finite(r, u):
            self._answer(r, u)

    def _answer(self, r: Robot, u: np.ndarray) -> None:
        r.latencies.append(time.monotonic() - self.last_sent)
        self._answered(r)
        r.answered.append(self.sim.stamp_ns)
        self.answers[r.index] = u
        if not self.waiting:
            self._step_fleet()

    def _step_fleet(self) -> None:
        """Every robot answered (or timed out): step, and await the next answers."""
        self._advance(self.answers.copy())
        if not self.done.done():
            self._await_all()  # the next readings are out, await their answers

    # ------------------------------------------------------------------ realtime
    def _hold(self, r: Robot, u: np.ndarray) -> None:
        if self._finite(r, u):
            r.latest_cmd = u
            r.latest_cmd_time = time.monotonic()

    def _realtime_tick(self) -> None:
        if self.done.done() or self._start():
            return
        now = time.monotonic()
        u = np.array([r.latest_cmd if now - r.latest_cmd_time <= self.cfg.cmd_timeout
                      else np.zeros(2) for r in self.robots])
        self._advance(u)

    # ------------------------------------------------------------------ reset service
    def _on_reset(self, request, response):
        if not self.started or self.done.done():
            response.success = False
            response.message = ('simulation has not started yet' if not self.started
                                else 'simulation has finished')
            return response
        self._finish_episode(self.sim.abort('reset service', counts=False), then_next=False)
        self._publish_episode()
        self._publish_readings()
        self._await_all()
        response.success = True
        response.message = self.sim.info.to_json()
        return response


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if print_help('sim_node', __doc__, TABLE.help_rows(), argv):
        return 0
    TABLE.flag_overrides('sim_node', remove_ros_args(argv)[1:])  # it has none: refuses any
    return spin_node('sim_node', SimNode, args, until=lambda node: node.done)


if __name__ == '__main__':
    sys.exit(main())
