"""policy_node: runs a TD3 actor checkpoint (or a controller) as a ROS 2 node.

  ros2 run gyre_agent policy_node --ckpt velhist.pt [--noise-std 0.05] [--ros-args ...]
  ros2 run gyre_agent policy_node --ros-args -p ckpt:=velhist.pt -p noise_std:=0.05
  ros2 run gyre_agent policy_node --controller flow_compensating

Every option is a declared ROS parameter (ckpt, controller, noise_std, noise_seed,
torch_threads, busy_poll), so it can come from the command line, a params file or a launch
file's `parameters=`; the flags are aliases of them. A bare checkpoint name resolves to the
shipped checkpoints; the file loaded is the read-only parameter checkpoint_path.

Subscribes the topics its observation spec needs (odom, goal_pose, episode, and the sensor
topic and flow/params as needed), builds observations with the shared ObservationBuilder, and
for each complete set of readings of one stamp publishes cmd_vel (Twist) and cmd_vel/stamped
(TwistStamped with the readings' stamp). The memory is reset at every episode start.
Undecodable messages are counted and dropped; readings that can never complete (an episode
cut short by a reset) are dropped and counted, never waited for.
"""
from __future__ import annotations

import collections
import sys

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from gyre_agent.base_node import (BUSY_POLL_PARAM, LATCHED_QOS, READINGS_QOS, GyreNode, Param,
                                  ParamTable, print_help, spin_node, topic_class)
from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import ReadingAssembler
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
        actor, path = load_actor(get('ckpt'), get('controller'), get('torch_threads'))
        self.declare_parameter('checkpoint_path', path, ParameterDescriptor(
            description='the checkpoint file this node runs (empty: a controller)',
            read_only=True))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.actor = actor
        self.spec = actor.spec
        self.noise = np.random.default_rng(get('noise_seed'))
        self.u_max = U_MAX
        ns = self.get_namespace().strip('/')
        self.encoder = codec.Encoder(f'{ns}/{get("frame_id")}' if ns else get('frame_id'))
        self.assembler = ReadingAssembler(self.spec.needs)
        self.builder = ObservationBuilder(self.spec, 1)
        self.episode_start: EpisodeInfo | None = None  # the episode of the memory
        self.episode = None  # the last episode message
        self.last_k = -1
        self.answered: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        """The commands of the stamps answered last (a resend of their readings gets the
        same command again); bounded."""
        self.gaps = 0
        self.pub_cmd = self.create_publisher(topic_class(topics.CMD_VEL), topics.CMD_VEL,
                                             READINGS_QOS)
        self.pub_stamped = self.create_publisher(topic_class(topics.CMD_STAMPED),
                                                 topics.CMD_STAMPED, READINGS_QOS)
        self.subscribe_episode(self.assembler, self._drain, self._on_episode)
        # per-step readings serialized, read straight from CDR (no message objects)
        self.subscribe_readings(topics.ODOM, self._on_odom)
        sensor = self.spec.sensor
        if sensor is not None:
            self.subscribe_readings(sensor.topic, lambda ns, value, name=sensor.name:
                                    self._on_sensor(name, ns, value))
        needs = self.spec.needs
        if 'params' in needs:
            self.subscribe_messages(topics.PARAMS, self._on_params, LATCHED_QOS)
        s = self.spec
        self.get_logger().info(f'{getattr(actor, "name", "policy")}: {s.kind} M={s.memory} '
                               f'with_params={s.with_params}; reads {sorted(needs)}')

    def _on_episode(self, info, new_run: bool) -> None:
        """A new episode message: what was answered belongs to the episode before (stamps
        never repeat within a run, and a new run, a restarted simulator, counts from 0
        again)."""
        if 'params' in self.spec.needs and not info.has_params:
            self.get_logger().error(f'this policy observes the flow parameters, and the '
                                    f'simulator runs flow {info.flow}, which has none')
            raise SystemExit(2)
        if info != self.episode:
            self.answered.clear()
        if new_run:
            self.episode_start = None
            self.get_logger().info('a new run began (the simulator restarted?): following it')
        self.episode = info

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:  # checked by the table before this runs
            if p.name == 'noise_std':
                self.noise_std = float(p.value)
        return SetParametersResult(successful=True)

    def _on_params(self, msg) -> None:
        try:
            values = codec.flow_params(msg)
            if not np.isfinite(values).all():
                raise ValueError(f'non-finite values {values}')
        except ValueError as e:
            self.dropped_message(topics.PARAMS, str(e))
            return
        self.assembler.on_params(*values)
        self._drain()

    def _on_sensor(self, name: str, stamp_ns: int, value: np.ndarray) -> None:
        self.assembler.on_sensor(name, stamp_ns, value)
        self._drain()

    def _on_odom(self, ns: int, position: np.ndarray) -> None:
        done = self.answered.get(ns)
        if done is not None:
            # A resend of readings already answered: repeat the same command (idempotent).
            # Stamps are answered by identity, not by order, so a forged future stamp never
            # silences the real step before it.
            self._publish(ns, done)
            return
        self.assembler.on_odom(ns, position)
        self._drain()

    def _drain(self) -> None:
        dropped = self.assembler.dropped
        steps = self.assembler.pop_ready()
        if self.assembler.dropped > dropped:
            self.get_logger().warning(
                f'dropped {self.assembler.dropped - dropped} readings that can never complete '
                f'(an episode cut short, a lost episode message); {self.assembler.dropped} '
                'so far', throttle_duration_sec=5.0)
        for step in steps:
            # a new episode, compared by value: a restarted simulator's first episode starts
            # at the same stamp as the old one's
            if step.episode != self.episode_start:
                if step.k != 0:
                    self.get_logger().warning(f'joined episode {step.episode.index} at step '
                                              f'{step.k}; memory padded from here')
                self.episode_start = step.episode
                self.actor.reset()
                obs = self.builder.reset(step.readings)
            else:
                if step.k != self.last_k + 1:
                    self.gaps += 1
                    self.get_logger().warning(f'missing steps {self.last_k + 1}..{step.k - 1} '
                                              f'in episode {step.episode.index}',
                                              throttle_duration_sec=1.0)
                obs = self.builder.push(step.readings)
            self.last_k = step.k
            if step.k >= step.episode.horizon:
                continue  # final readings of the episode: nothing to command
            if not np.isfinite(obs).all():
                self.dropped_message(topics.ODOM, f'non-finite readings at stamp '
                                                  f'{step.stamp_ns}: no command')
                continue
            if uses_readings(self.actor):
                u = self.actor.act_readings(step.readings)[0]
            else:
                u = self.actor.act(obs.astype(np.float32))[0]
            if self.noise_std > 0:
                u = np.clip(u + self.noise.normal(0.0, self.noise_std, 2), -self.u_max,
                            self.u_max)
            self.answered[step.stamp_ns] = u
            while len(self.answered) > ANSWERED:
                self.answered.popitem(last=False)
            self._publish(step.stamp_ns, u)

    def _publish(self, ns: int, u: np.ndarray) -> None:
        # serialized straight from u (no message objects)
        self.pub_stamped.publish(self.encoder.twist_stamped(ns, u))
        self.pub_cmd.publish(codec.twist_cdr(u))
        self.await_reply()


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if print_help('policy_node', __doc__, TABLE.help_rows(), argv):
        return 0
    overrides = TABLE.flag_overrides('policy_node', remove_ros_args(argv)[1:])
    return spin_node('policy_node', lambda: PolicyNode(overrides), args)


if __name__ == '__main__':
    sys.exit(main())
