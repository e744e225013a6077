"""policy_node: runs a TD3 actor checkpoint (or a controller) as a ROS 2 node.

  ros2 run gyre_agent policy_node --ckpt velhist.pt [--noise-std 0.05] [--ros-args ...]
  ros2 run gyre_agent policy_node --ros-args -p ckpt:=velhist.pt -p noise_std:=0.05
  ros2 run gyre_agent policy_node --controller flow_compensating

Every option is a declared ROS parameter (ckpt, controller, noise_std, noise_seed,
torch_threads, busy_poll), so it can come from the command line, a params file or a launch
file's `parameters=`; the flags are aliases of them. A bare checkpoint name resolves to the
shipped checkpoints; the file loaded is the read-only parameter checkpoint_path.

Subscribes the topics its observation spec needs (odom, goal_pose, episode, and the sensor
topic, flow/params and a fleet's neighbours as needed), builds observations with the shared
ObservationBuilder, and for each complete set of readings of one stamp publishes cmd_vel
(Twist) and cmd_vel/stamped (TwistStamped with the readings' stamp). The memory is reset at
every episode start. Undecodable messages are counted and dropped; readings that can never
complete (an episode cut short by a reset) are dropped and counted, never waited for.

A fleet (robots:=N, or robot_names, as sim_node's): one node serves N robots, each on its own
namespace's topics (robot_0/odom -> robot_0/cmd_vel/stamped) with its own memory, and one
actor call answers every robot whose readings of a step are complete (batched inference);
a robot whose readings are late is answered on its own within fleet_wait seconds.
"""
from __future__ import annotations

import collections
import sys
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from gyre_agent.base_node import (BUSY_POLL_PARAM, LATCHED_QOS, READINGS_QOS, GyreNode, Param,
                                  ParamTable, frame_prefix, print_help, robot_frame,
                                  spin_node, topic_class)
from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import NEIGHBOURS, ReadingAssembler
from gyre_agent.contract.constants import U_MAX
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.controllers import controller_names, make_controller, uses_readings
from gyre_agent.observations import ObservationBuilder

ANSWERED = 64
"""Commands kept for resends (the simulator resends the readings of the step it waits on)."""
TABLE = ParamTable([
    Param('ckpt', 'str', '', 'policy checkpoint: a path, or the name of a shipped one '
          '(velhist.pt)', read_only=True, flag=True),
    Param('controller', 'str', '', 'a registered controller instead of a checkpoint: '
          + ' | '.join(controller_names()), read_only=True, flag=True),
    Param('noise_std', 'float', 0.0, 'std (m/s) of Gaussian noise added to each command '
          'component (data collection); saturated after', low=0.0, high=U_MAX, flag=True),
    Param('noise_seed', 'int', 0, 'seed of that noise', read_only=True, low=0,
          high=2**63 - 1, flag=True),
    Param('torch_threads', 'int', 1, 'torch intra-op threads of the actor (one observation at '
          'a time gains nothing from more, and they take CPU from the other nodes)',
          read_only=True, low=1, high=256, flag=True),
    Param('frame_id', 'str', codec.FRAME_ID, 'frame of cmd_vel/stamped: the odometry frame '
          "(under a namespace prefixed by it, as sim_node's frames: robot1/odom)",
          read_only=True),
    Param('robots', 'int', 1, 'robots served (a fleet: namespaces robot_0 .. robot_{N-1}, '
          "as sim_node's; 1: the node's own topics)", read_only=True, low=1,
          high=topics.MAX_ROBOTS),
    Param('robot_names', 'strs', [''], "the fleet's namespaces, relative to the node's "
          "(['']: robot_0 .. robot_{N-1} for robots > 1)", read_only=True),
    Param('fleet_wait', 'float', 0.002, 'a fleet: wall seconds to wait for the other robots '
          'of a step before answering those that are ready', read_only=True, low=0.0,
          high=1.0),
    Param('fleet_topic', 'bool', False, 'simulation speed: read every robot\'s readings of a '
          'step from one fleet/readings message and answer them in one fleet/cmd (sim_node '
          'fleet_topic:=true) instead of the per-robot topics', read_only=True),
    BUSY_POLL_PARAM,
])


def load_actor(ckpt: str, controller: str, torch_threads: int):
    """The actor named by the ckpt or controller parameter (exactly one of them)."""
    if bool(ckpt) == bool(controller):
        raise ValueError('give exactly one of ckpt (a checkpoint) and controller (one of '
                         f'{controller_names()}); got ckpt={ckpt!r}, controller={controller!r}')
    if controller:
        return make_controller(controller), ''
    # torch only for a checkpoint: a controller's node starts without it (2 s less here)
    import torch  # noqa: PLC0415
    from gyre_agent.policy import Policy, resolve_checkpoint  # noqa: PLC0415
    torch.set_num_threads(torch_threads)
    path = resolve_checkpoint(ckpt)
    policy = Policy.load(path)
    policy.name = ckpt
    return policy, str(path.resolve())


class Seat:
    """One robot the node serves: its namespace, readings, memory and answers."""

    def __init__(self, node: 'PolicyNode', index: int, namespace: str, frame_id: str,
                 actor) -> None:
        self.index, self.namespace = index, namespace
        self.label = namespace or node.get_name()
        self.encoder = codec.Encoder(robot_frame(frame_prefix('auto', node.get_namespace()),
                                                 namespace, frame_id))
        self.assembler = ReadingAssembler(node.spec.needs)
        self.builder = ObservationBuilder(node.spec, 1)
        self.actor = actor
        self.episode_start: EpisodeInfo | None = None  # the episode of the memory
        self.episode = None  # the last episode message
        self.last_k = -1
        self.answered: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        """The commands of the stamps answered last (a resend of their readings gets the
        same command again); bounded."""
        if not node.fleet_topic:  # else the node answers every robot in fleet/cmd
            self.pub_cmd = node.create_publisher(topic_class(topics.CMD_VEL),
                                                 self.topic(topics.CMD_VEL), READINGS_QOS)
            self.pub_stamped = node.create_publisher(
                topic_class(topics.CMD_STAMPED), self.topic(topics.CMD_STAMPED), READINGS_QOS)

    def topic(self, name: str) -> str:
        return topics.robot_topic(self.namespace, name)


class PolicyNode(GyreNode):
    def __init__(self, overrides: list[Parameter] | None = None) -> None:
        super().__init__('policy_node', parameter_overrides=overrides or [])
        # use_sim_time: true unless the user set it (the readings' stamps are sim time)
        if 'use_sim_time' not in self._parameter_overrides:
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        values = self.declare_table(TABLE, later=('checkpoint_path',))  # ValueError: exit 2
        get = values.__getitem__
        self.use_busy_poll(values['busy_poll'])
        self.noise_std = values['noise_std']
        namespaces = topics.fleet_namespaces(get('robots'), get('robot_names'))
        actor, path = load_actor(get('ckpt'), get('controller'), get('torch_threads'))
        self.declare_parameter('checkpoint_path', path, ParameterDescriptor(
            description='the checkpoint file this node runs (empty: a controller)',
            read_only=True))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.actor = actor
        self.spec = actor.spec
        self.noise = np.random.default_rng(get('noise_seed'))
        self.u_max = U_MAX
        self.gaps = 0
        self.fleet = len(namespaces) > 1
        self.fleet_topic = get('fleet_topic')
        # a controller that plans from readings keeps a plan per robot: one each
        own = self.fleet and uses_readings(actor)
        self.seats = [Seat(self, i, ns, get('frame_id'),
                           load_actor('', get('controller'), 1)[0] if own else actor)
                      for i, ns in enumerate(namespaces)]
        self.fleet_wait = get('fleet_wait')
        self.pending: dict[int, tuple] = {}  # a fleet: seat -> (stamp, readings, obs) to answer
        self.pending_since = 0.0
        needs = self.spec.needs
        sensor = self.spec.sensor
        for seat in self.seats:
            self.subscribe_episode(seat.assembler, lambda seat=seat: self._drain(seat),
                                   lambda info, new_run, seat=seat:
                                   self._on_episode(seat, info, new_run), seat.namespace)
            if self.fleet_topic:
                continue  # the readings come in fleet/readings
            # per-step readings serialized, read straight from CDR (no message objects)
            self.subscribe_readings(seat.topic(topics.ODOM),
                                    lambda ns, pos, seat=seat: self._on_odom(seat, ns, pos),
                                    read_as=topics.ODOM)
            if sensor is not None:
                self.subscribe_readings(
                    seat.topic(sensor.topic), lambda ns, value, seat=seat, name=sensor.name:
                    self._on_sensor(seat, name, ns, value), read_as=sensor.topic)
            if NEIGHBOURS in needs:
                self.subscribe_messages(seat.topic(topics.NEIGHBOURS),
                                        lambda msg, seat=seat: self._on_neighbours(seat, msg),
                                        READINGS_QOS)
        for seat in self.seats:
            if 'params' in needs:
                self.subscribe_messages(seat.topic(topics.PARAMS),
                                        lambda msg, seat=seat: self._on_params(seat, msg),
                                        LATCHED_QOS)
        if self.fleet_topic:
            self.subscribe_messages(topics.FLEET_READINGS, self._on_fleet_readings,
                                    READINGS_QOS)
            self.pub_fleet = self.create_publisher(topic_class(topics.FLEET_CMD),
                                                   topics.FLEET_CMD, READINGS_QOS)
        if self.fleet:
            self.steady_timer(max(self.fleet_wait / 2, 1e-4), self._flush_late)
        s = self.spec
        fleet = f'; serves {len(self.seats)} robots' if self.fleet else ''
        near = (f'; observes {s.neighbours} neighbours (sim_node neighbours:={s.neighbours} or '
                'more)') if s.neighbours else ''
        self.get_logger().info(f'{getattr(actor, "name", "policy")}: {s.kind} M={s.memory} '
                               f'with_params={s.with_params}; reads {sorted(needs)}' + fleet
                               + near)

    def _on_episode(self, seat: Seat, info, new_run: bool) -> None:
        """A new episode message: what was answered belongs to the episode before (stamps
        never repeat within a run, and a new run, a restarted simulator, counts from 0
        again)."""
        if 'params' in self.spec.needs and not info.has_params:
            self.get_logger().error(f'this policy observes the flow parameters, and the '
                                    f'simulator runs flow {info.flow}, which has none')
            raise SystemExit(2)
        if info != seat.episode:
            seat.answered.clear()
        if new_run:
            seat.episode_start = None
            self.get_logger().info(f'{"" if not self.fleet else seat.label + ": "}a new run '
                                   'began (the simulator restarted?): following it')
        seat.episode = info

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:  # checked by the table before this runs
            if p.name == 'noise_std':
                self.noise_std = float(p.value)
        return SetParametersResult(successful=True)

    def _on_params(self, seat: Seat, msg) -> None:
        try:
            values = codec.flow_params(msg)
            if not np.isfinite([v for _, v in values]).all():
                raise ValueError(f'non-finite values {values}')
        except ValueError as e:
            self.dropped_message(seat.topic(topics.PARAMS), str(e))
            return
        seat.assembler.on_params(values)
        self._drain(seat)

    def _on_sensor(self, seat: Seat, name: str, stamp_ns: int, value: np.ndarray) -> None:
        seat.assembler.on_sensor(name, stamp_ns, value)
        self._drain(seat)

    def _on_neighbours(self, seat: Seat, msg) -> None:
        offsets = codec.neighbour_offsets(msg)
        if len(offsets) < 2 * self.spec.neighbours:
            self.dropped_message(seat.topic(topics.NEIGHBOURS),
                                 f'{len(offsets) // 2} neighbours, the policy observes '
                                 f'{self.spec.neighbours} (sim_node neighbours:=k)')
            return
        self._on_sensor(seat, NEIGHBOURS, codec.stamp_to_ns(msg.header.stamp), offsets)

    def _on_odom(self, seat: Seat, ns: int, position: np.ndarray) -> None:
        done = seat.answered.get(ns)
        if done is not None:
            # A resend of readings already answered: repeat the same command (idempotent).
            # Stamps are answered by identity, not by order, so a forged future stamp never
            # silences the real step before it.
            self._publish([(seat, ns, done)])
            return
        seat.assembler.on_odom(ns, position)
        self._drain(seat)

    def _on_fleet_readings(self, msg) -> None:
        try:
            ns, positions, sensed, near = codec.fleet_readings(msg)
            if len(positions) != len(self.seats):
                raise ValueError(f'{len(positions)} robots, this node serves '
                                 f'{len(self.seats)}')
            k = 0 if near is None else near.shape[1] // 2
            if k < self.spec.neighbours:
                raise ValueError(f'{k} neighbours, the policy observes {self.spec.neighbours} '
                                 '(sim_node neighbours:=k)')
        except ValueError as e:
            self.dropped_message(topics.FLEET_READINGS, str(e))
            return
        again = [(seat, ns, seat.answered[ns]) for seat in self.seats if ns in seat.answered]
        if again:  # a resend: the same commands again
            self._publish(again)
            return
        if self.spec.neighbours:
            sensed = {**sensed, NEIGHBOURS: near}
        for name, values in sensed.items():
            if name in self.spec.needs:
                for seat, value in zip(self.seats, values):
                    seat.assembler.on_sensor(name, ns, value)
        for seat, position in zip(self.seats, positions):
            seat.assembler.on_odom(ns, position)
            self._drain(seat)

    def _drain(self, seat: Seat) -> None:
        assembler = seat.assembler
        dropped = assembler.dropped
        steps = assembler.pop_ready()
        if assembler.dropped > dropped:
            self.get_logger().warning(
                f'{"" if not self.fleet else seat.label + ": "}dropped '
                f'{assembler.dropped - dropped} readings that can never complete (an episode '
                f'cut short, a lost episode message); {assembler.dropped} so far',
                throttle_duration_sec=5.0)
        for step in steps:
            # a new episode, compared by value: a restarted simulator's first episode starts
            # at the same stamp as the old one's
            if step.episode != seat.episode_start:
                if step.k != 0:
                    self.get_logger().warning(f'joined episode {step.episode.index} at step '
                                              f'{step.k}; memory padded from here')
                seat.episode_start = step.episode
                if not self.fleet or seat.actor is not self.actor:
                    seat.actor.reset()
                obs = seat.builder.reset(step.readings)
            else:
                if step.k != seat.last_k + 1:
                    self.gaps += 1
                    self.get_logger().warning(f'missing steps {seat.last_k + 1}..{step.k - 1} '
                                              f'in episode {step.episode.index}',
                                              throttle_duration_sec=1.0)
                obs = seat.builder.push(step.readings)
            seat.last_k = step.k
            if step.k >= step.episode.horizon:
                continue  # final readings of the episode: nothing to command
            if not np.isfinite(obs).all():
                self.dropped_message(seat.topic(topics.ODOM), f'non-finite readings at stamp '
                                                              f'{step.stamp_ns}: no command')
                continue
            if not self.fleet:
                self._answer([(seat, step.stamp_ns, step.readings, obs)])
                continue
            if seat.index in self.pending:  # a newer step of a robot not answered yet
                self._answer([(self.seats[seat.index], *self.pending.pop(seat.index))])
            if not self.pending:
                self.pending_since = time.monotonic()
            self.pending[seat.index] = (step.stamp_ns, step.readings, obs)
        if self.fleet and len(self.pending) == len(self.seats):
            self._flush()

    def _flush_late(self) -> None:
        if self.pending and time.monotonic() - self.pending_since >= self.fleet_wait:
            self._flush()

    def _flush(self) -> None:
        batch = [(self.seats[i], *item) for i, item in sorted(self.pending.items())]
        self.pending.clear()
        self._answer(batch)

    def _answer(self, batch: list[tuple]) -> None:
        """Commands for (seat, stamp, readings, obs) items in one actor call, published."""
        if uses_readings(self.actor):
            u = np.concatenate([seat.actor.act_readings(r) for seat, _, r, _ in batch])
        else:
            obs = np.concatenate([o for _, _, _, o in batch]).astype(np.float32)
            u = self.actor.act(obs)
        answers = []
        for (seat, stamp_ns, _, _), ui in zip(batch, u):
            if self.noise_std > 0:
                ui = np.clip(ui + self.noise.normal(0.0, self.noise_std, 2), -self.u_max,
                             self.u_max)
            seat.answered[stamp_ns] = ui
            while len(seat.answered) > ANSWERED:
                seat.answered.popitem(last=False)
            answers.append((seat, stamp_ns, ui))
        self._publish(answers)

    def _publish(self, answers: list[tuple]) -> None:
        """(seat, stamp, command) answers: per robot (serialized straight from u, no message
        objects), or with fleet_topic one fleet/cmd per stamp."""
        if self.fleet_topic:
            for ns in dict.fromkeys(ns for _, ns, _ in answers):
                rows = [[seat.index, *u] for seat, s, u in answers if s == ns]
                self.pub_fleet.publish(codec.fleet_batch_msg(ns, codec.FLEET_CMD_FIELDS, rows))
        else:
            for seat, ns, u in answers:
                seat.pub_stamped.publish(seat.encoder.twist_stamped(ns, u))
                seat.pub_cmd.publish(codec.twist_cdr(u))
        self.await_reply()


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if print_help('policy_node', __doc__, TABLE.help_rows(), argv):
        return 0
    overrides = TABLE.flag_overrides('policy_node', remove_ros_args(argv)[1:])
    return spin_node('policy_node', lambda: PolicyNode(overrides), args)


if __name__ == '__main__':
    sys.exit(main())
