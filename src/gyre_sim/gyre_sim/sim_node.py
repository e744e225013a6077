"""sim_node: the double-gyre simulator as a ROS 2 node (DESIGN.md, topic contract).

Publishes clock, odom, goal_pose (latched), flow/velocity, flow/vorticity, flow/params
(latched), episode (latched JSON EpisodeInfo) and cmd_vel/applied; subscribes cmd_vel and
cmd_vel/stamped; serves `reset` (std_srvs/Trigger).

lockstep: publish the readings of step k (one stamp), wait for the command that answers them
(cmd_vel/stamped with that stamp; or, with lockstep_source:=cmd_vel, the first cmd_vel after
them), step, repeat. Stale and duplicate commands are dropped and counted. If no answer comes
within lockstep_resend seconds the readings are sent again (same stamp).
realtime: a wall timer at real_time_factor / dt; zero-order hold of the latest cmd_vel,
zero after cmd_timeout seconds without one.
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.task import Future
from std_srvs.srv import Trigger

from gyre_agent.base_node import (COMMANDS_QOS, LATCHED_QOS, READINGS_QOS, GyreNode, spin_node,
                                  topic_class)
from gyre_agent.contract import codec, topics
from gyre_agent.contract.constants import DT, HORIZON
from gyre_agent.contract.sensors import SENSORS
from gyre_sim.simulator import RANGE_KEYS, SimConfig, Simulator

PARAMETERS = [
    # name, default, description
    ('mode', 'lockstep', 'lockstep (wait for the command of each step) or realtime (timer)'),
    ('real_time_factor', 1.0, 'realtime mode: simulated seconds per wall second'),
    ('seed', 0, 'seed of the episode sequence (same draws as DoubleGyreNavEnv.reset(seed))'),
    ('episodes', 0, 'episodes to run, then exit; 0 runs forever'),
    ('preset', 'paper', 'flow preset: paper or paper-literal'),
    ('start', [float('nan')], 'pinned start [x, y] in m; [nan] draws it'),
    ('goal', [float('nan')], 'pinned goal [x, y] in m; [nan] draws it'),
    ('A', float('nan'), 'pinned flow amplitude A; nan draws it'),
    ('eps', float('nan'), 'pinned oscillation amplitude eps; nan draws it'),
    ('omega', float('nan'), 'pinned angular frequency omega (rad/s); nan draws it'),
    *[(f'ranges.{k}', [float('nan')], f'range [low, high] of {k}; [nan] keeps the preset\'s')
      for k in RANGE_KEYS],
    ('dt', DT, 'control step in s'),
    ('horizon', HORIZON, 'steps per episode'),
    ('integrator', 'rk4', 'rk4 or euler'),
    *[(s.noise_parameter, 0.0, f'std ({s.unit}) of Gaussian noise on {s.topic} readings')
      for s in SENSORS.values()],
    ('cmd_timeout', 0.5, 'realtime: wall seconds without cmd_vel after which u = 0'),
    ('lockstep_source', 'stamped', 'lockstep answers: stamped (cmd_vel/stamped) or cmd_vel'),
    ('lockstep_resend', 1.0, 'lockstep: resend the readings after this many wall seconds'),
    ('summary_path', '', 'append one JSON line per finished episode to this file'),
    ('wait_subscribers', 1, 'start once odom has this many subscriptions (both modes; 0: at '
     'once)'),
    ('start_delay', 1.0, 'wall seconds to wait after that (both modes), so the other nodes '
                         '(e.g. a recorder) finish discovering each other'),
    ('publish_clock', True, 'publish the global /clock (false for a second simulator on the '
                            'same domain: one clock per domain, as with Gazebo)'),
]
STARTUP_ONLY = {'mode', 'lockstep_source', 'publish_clock'}


def _nan_list(v) -> bool:
    return len(v) == 0 or all(isinstance(x, float) and math.isnan(x) for x in v)


def config_from(values: dict) -> SimConfig:
    """ROS parameter values -> validated SimConfig (ValueError names the bad parameter)."""
    pinned = []
    for key in ('start', 'goal'):
        v = list(values[key])
        if not _nan_list(v):
            if len(v) != 2:
                raise ValueError(f'parameter {key} must be [x, y], got {v}')
            pinned.append((key, (float(v[0]), float(v[1]))))
    for key in ('A', 'eps', 'omega'):
        v = float(values[key])
        if not math.isnan(v):
            pinned.append((key, v))
    ranges = []
    for key in RANGE_KEYS:
        v = list(values[f'ranges.{key}'])
        if not _nan_list(v):
            if len(v) != 2:
                raise ValueError(f'parameter ranges.{key} must be [low, high], got {v}')
            ranges.append((key, (float(v[0]), float(v[1]))))
    if values['lockstep_source'] not in ('stamped', 'cmd_vel'):
        raise ValueError(f"lockstep_source must be 'stamped' or 'cmd_vel', got "
                         f"{values['lockstep_source']!r}")
    if not values['start_delay'] >= 0:
        raise ValueError(f"start_delay must be >= 0, got {values['start_delay']}")
    if values['wait_subscribers'] < 0:
        raise ValueError(f"wait_subscribers must be >= 0, got {values['wait_subscribers']}")
    if not values['lockstep_resend'] > 0:
        raise ValueError(f"lockstep_resend must be > 0, got {values['lockstep_resend']}")
    return SimConfig(
        mode=values['mode'], real_time_factor=float(values['real_time_factor']),
        seed=int(values['seed']), episodes=int(values['episodes']), preset=values['preset'],
        pinned=tuple(pinned), ranges=tuple(ranges), dt=float(values['dt']),
        horizon=int(values['horizon']), integrator=values['integrator'],
        sensor_noise=tuple((name, float(values[sensor.noise_parameter]))
                           for name, sensor in SENSORS.items()),
        cmd_timeout=float(values['cmd_timeout']))


class SimNode(GyreNode):
    def __init__(self) -> None:
        super().__init__('sim_node')
        for name, default, description in PARAMETERS:
            self.declare_parameter(name, default, ParameterDescriptor(description=description))
        self.values = {name: self.get_parameter(name).value for name, _, _ in PARAMETERS}
        self.cfg = config_from(self.values)  # raises ValueError: reported by main()
        self.declare_busy_poll()
        self.sim = Simulator(self.cfg)
        self.encoder = codec.Encoder()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        def publisher(name: str, qos=READINGS_QOS):
            return self.create_publisher(topic_class(name), name, qos)

        self.pub_odom = publisher(topics.ODOM)
        self.pub_applied = publisher(topics.CMD_APPLIED)
        self.publishers_by_topic = {
            topics.ODOM: self.pub_odom, topics.CMD_APPLIED: self.pub_applied,
            **{s.topic: publisher(s.topic) for s in SENSORS.values()},
            **{name: publisher(name, LATCHED_QOS)
               for name in (topics.EPISODE, topics.GOAL, topics.PARAMS)}}
        if self.values['publish_clock']:
            self.publishers_by_topic[topics.CLOCK] = publisher(topics.CLOCK)
        # lockstep reads one of the two command topics; a subscription to the other would
        # cost both nodes a delivery per step for a message that is dropped
        source = self.values['lockstep_source'] if self.cfg.mode == 'lockstep' else ''
        if source != 'stamped':
            self.create_subscription(topic_class(topics.CMD_VEL), topics.CMD_VEL,
                                     self._on_cmd_vel, COMMANDS_QOS)
        if source != 'cmd_vel':
            # read straight from the CDR bytes, like the readings in policy_node
            self.subscribe_readings(topics.CMD_STAMPED, self._on_cmd_stamped, qos=COMMANDS_QOS)
        self.create_service(Trigger, topics.RESET_SERVICE, self._on_reset)

        self.done = Future()
        self.counts = {'rejected_nonfinite': 0, 'stale': 0, 'duplicate': 0, 'resent': 0}
        self.latencies: list[float] = []  # readings sent -> answer received, this episode
        self.episode_wall = time.monotonic()
        self.waiting = False  # lockstep: readings of the current step are out, no answer yet
        self.last_sent = 0.0
        self.latest_cmd = np.zeros(2)
        self.latest_cmd_time = -math.inf
        self.summary_path = self.values['summary_path']
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.wall = wall
        if self.cfg.mode == 'lockstep':
            self.timer = self.create_timer(0.01, self._lockstep_tick, clock=wall)
        else:
            self.timer = self.create_timer(self.cfg.dt / self.cfg.real_time_factor,
                                           self._realtime_tick, clock=wall)
        self.started = False
        self.ready_since: float | None = None
        self._last_answered = -1
        self._last_messages = ()
        self.get_logger().info(f'{self.cfg.mode} simulator, preset {self.cfg.preset}, seed '
                               f'{self.cfg.seed}, episodes {self.cfg.episodes or "forever"}')

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self.values)
        for p in params:
            if p.name in STARTUP_ONLY and p.value != self.values[p.name]:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} can only be set at start')
            values[p.name] = p.value
        try:
            cfg = config_from(values)
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.values, self.cfg = values, cfg
        self.sim.reconfigure(cfg)
        self.summary_path = values['summary_path']
        if cfg.mode == 'realtime':
            self.timer.cancel()
            self.timer = self.create_timer(cfg.dt / cfg.real_time_factor, self._realtime_tick,
                                           clock=self.wall)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ publishing
    def _publish_episode(self) -> None:
        self.sim.begin_episode()
        self._publish_latched()

    def _publish_latched(self) -> None:
        for name, msg in self.sim.episode_messages():
            self.publishers_by_topic[name].publish(msg)

    def _publish_readings(self) -> None:
        # serialized straight from the values: no message objects on the per-step path
        self._last_messages = self.sim.reading_messages(self.encoder)
        self._send_last_messages()

    def _send_last_messages(self) -> None:
        # the readings first (odom last of them), /clock while the policy computes
        for name, data in self._last_messages:
            if name == topics.CLOCK:
                self.last_sent = time.monotonic()
            pub = self.publishers_by_topic.get(name)
            if pub is not None:
                pub.publish(data)
        if self.cfg.mode == 'lockstep':
            self.await_reply()

    def _advance(self, u: np.ndarray) -> None:
        """Apply u to the current step, publish what follows (next step or next episode)."""
        applied_ns = self.sim.stamp_ns
        result = self.sim.step(u)
        self._publish_readings()  # step k+1 (k+1 == horizon: the final readings)
        self.pub_applied.publish(self.encoder.twist_stamped(applied_ns, result.applied))
        if result.done:
            self._finish_episode()

    def _finish_episode(self) -> None:
        s = dict(self.sim.finished[-1], **{k: v for k, v in self.counts.items()})
        s['wall_s'] = time.monotonic() - self.episode_wall
        if self.latencies:
            lat = np.array(self.latencies)
            s['latency_p50_ms'] = float(np.percentile(lat, 50) * 1e3)
            s['latency_p99_ms'] = float(np.percentile(lat, 99) * 1e3)
        self.latencies = []
        self.episode_wall = time.monotonic()
        self.get_logger().info(
            f"episode {s['episode']}: success={s['success']} hits={s['hits']} "
            f"return={s['return']:.2f} distance_cost={s['distance_cost']:.2f} "
            f"control_cost={s['control_cost']:.2f}")
        if self.summary_path:
            with open(self.summary_path, 'a') as f:
                f.write(json.dumps(s) + '\n')
        if self.sim.all_done:
            self.waiting = False
            self.timer.cancel()
            self._drain()
            if not self.done.done():
                self.done.set_result(True)
            return
        self._publish_episode()
        self._publish_readings()
        self.waiting = self.cfg.mode == 'lockstep'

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

    # ------------------------------------------------------------------ lockstep
    def _peers_ready(self) -> bool:
        if self.pub_odom.get_subscription_count() < self.values['wait_subscribers']:
            return False
        if self.cfg.mode == 'realtime':  # holds u = 0 until a command comes
            return True
        if self.values['lockstep_source'] == 'stamped':
            return self.count_publishers(self.resolve_topic_name(topics.CMD_STAMPED)) > 0
        return self.count_publishers(self.resolve_topic_name(topics.CMD_VEL)) > 0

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
            self.waiting = self.cfg.mode == 'lockstep'
        return True

    def _lockstep_tick(self) -> None:
        if self.done.done() or self._start():
            return
        if self.waiting and time.monotonic() - self.last_sent > self.values['lockstep_resend']:
            self.counts['resent'] += 1
            self._publish_readings_again()

    def _publish_readings_again(self) -> None:
        # The same messages again (same stamp, same noise draw); the latched ones too, for a
        # late joiner.
        self._publish_latched()
        self._send_last_messages()

    def _finite(self, u: np.ndarray) -> bool:
        if np.all(np.isfinite(u)):
            return True
        self.counts['rejected_nonfinite'] += 1
        self.get_logger().warning(f'rejected non-finite command {u.tolist()} '
                                  f"({self.counts['rejected_nonfinite']} so far)",
                                  throttle_duration_sec=1.0)
        return False

    def _on_cmd_stamped(self, ns: int, u: np.ndarray) -> None:
        if self.cfg.mode == 'realtime':
            self._hold(u)
            return
        if self.values['lockstep_source'] != 'stamped' or not self.started:
            return
        if not self.waiting or ns != self.sim.stamp_ns:
            key = 'duplicate' if ns == self._last_answered else 'stale'
            self.counts[key] += 1
            return
        if not self._finite(u):
            return
        self._answer(u)

    def _on_cmd_vel(self, msg) -> None:
        u = codec.twist_command(msg)
        if self.cfg.mode == 'realtime':
            self._hold(u)
            return
        if self.values['lockstep_source'] != 'cmd_vel' or not self.started:
            return
        if not self.waiting:
            self.counts['stale'] += 1
            return
        if self._finite(u):
            self._answer(u)

    def _answer(self, u: np.ndarray) -> None:
        self.latencies.append(time.monotonic() - self.last_sent)
        self.waiting = False
        self._last_answered = self.sim.stamp_ns
        self._advance(u)
        self.waiting = not self.done.done()  # the next readings are out, await their answer

    # ------------------------------------------------------------------ realtime
    def _hold(self, u: np.ndarray) -> None:
        if self._finite(u):
            self.latest_cmd = u
            self.latest_cmd_time = time.monotonic()

    def _realtime_tick(self) -> None:
        if self.done.done() or self._start():
            return
        fresh = time.monotonic() - self.latest_cmd_time <= self.cfg.cmd_timeout
        self._advance(self.latest_cmd if fresh else np.zeros(2))

    # ------------------------------------------------------------------ reset service
    def _on_reset(self, request, response):
        if not self.started:
            response.success = False
            response.message = 'simulation has not started yet'
            return response
        self._publish_episode()
        self._publish_readings()
        self.waiting = self.cfg.mode == 'lockstep'
        response.success = True
        response.message = self.sim.info.to_json()
        return response


def main(args: list[str] | None = None) -> int:
    return spin_node('sim_node', SimNode, args, until=lambda node: node.done)


if __name__ == '__main__':
    sys.exit(main())
