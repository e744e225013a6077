"""policy_node: runs a TD3 actor checkpoint (or a classical controller) as a ROS 2 node.

  ros2 run gyre_agent policy_node --ckpt velhist.pt [--noise-std 0.05] [--ros-args ...]
  ros2 run gyre_agent policy_node --controller flow_compensating

Subscribes the topics its observation spec needs (odom, goal_pose, episode, and flow/velocity,
flow/vorticity, flow/params as needed), builds observations with the shared
ObservationBuilder, and for each complete set of readings of one stamp publishes cmd_vel
(Twist) and cmd_vel/stamped (TwistStamped with the readings' stamp). The memory is reset at
every episode start.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from gyre_agent.base_node import LATCHED_QOS, READINGS_QOS, GyreNode, spin_node, topic_class
from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import ReadingAssembler
from gyre_agent.contract.constants import U_MAX
from gyre_agent.controllers import controller_names, make_controller, uses_readings
from gyre_agent.observations import ObservationBuilder
from gyre_agent.policy import CheckpointError, Policy


class PolicyNode(GyreNode):
    def __init__(self, actor, noise_std: float = 0.0, noise_seed: int = 0) -> None:
        super().__init__('policy_node')
        self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        self.declare_busy_poll()  # ValueError: reported by spin_node
        self.actor = actor
        self.spec = actor.spec
        self.noise_std = noise_std
        self.noise = np.random.default_rng(noise_seed)
        self.u_max = U_MAX
        self.encoder = codec.Encoder()
        self.assembler = ReadingAssembler(self.spec.needs)
        self.builder = ObservationBuilder(self.spec, 1)
        self.episode_start = None
        self.last_k = -1
        self.last_stamp = -1
        self.last_command: tuple[int, np.ndarray] | None = None
        self.gaps = 0
        self.pub_cmd = self.create_publisher(topic_class(topics.CMD_VEL), topics.CMD_VEL,
                                             READINGS_QOS)
        self.pub_stamped = self.create_publisher(topic_class(topics.CMD_STAMPED),
                                                 topics.CMD_STAMPED, READINGS_QOS)
        self.subscribe_episode(self.assembler, self._drain)
        # per-step readings serialized, read straight from CDR (no message objects)
        self.subscribe_readings(topics.ODOM, self._on_odom)
        sensor = self.spec.sensor
        if sensor is not None:
            self.subscribe_readings(sensor.topic, lambda ns, value, name=sensor.name:
                                    self._on_sensor(name, ns, value))
        needs = self.spec.needs
        if 'params' in needs:
            self.create_subscription(topic_class(topics.PARAMS), topics.PARAMS,
                                     self._on_params, LATCHED_QOS)
        s = self.spec
        self.get_logger().info(f'{getattr(actor, "name", "policy")}: {s.kind} M={s.memory} '
                               f'with_params={s.with_params}; reads {sorted(needs)}')

    def _on_params(self, msg) -> None:
        try:
            self.assembler.on_params(*codec.flow_params(msg))
        except ValueError as e:
            self.get_logger().error(f'ignoring flow/params: {e}')
            return
        self._drain()

    def _on_sensor(self, name: str, stamp_ns: int, value: np.ndarray) -> None:
        self.assembler.on_sensor(name, stamp_ns, value)
        self._drain()

    def _on_odom(self, ns: int, position: np.ndarray) -> None:
        if ns <= self.last_stamp:
            # A resend of readings already answered: repeat the same command (idempotent).
            if self.last_command is not None and self.last_command[0] == ns:
                self._publish(ns, self.last_command[1])
            return
        self.assembler.on_odom(ns, position)
        self._drain()

    def _drain(self) -> None:
        for step in self.assembler.pop_ready():
            self.last_stamp = step.stamp_ns
            if step.episode.start_ns != self.episode_start:
                if step.k != 0:
                    self.get_logger().warning(f'joined episode {step.episode.index} at step '
                                              f'{step.k}; memory padded from here')
                self.episode_start = step.episode.start_ns
                if hasattr(self.actor, 'reset'):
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
            if uses_readings(self.actor):
                u = self.actor.act_readings(step.readings)[0]
            else:
                u = self.actor.act(obs.astype(np.float32))[0]
            if self.noise_std > 0:
                u = np.clip(u + self.noise.normal(0.0, self.noise_std, 2), -self.u_max,
                            self.u_max)
            self.last_command = (step.stamp_ns, u)
            self._publish(step.stamp_ns, u)

    def _publish(self, ns: int, u: np.ndarray) -> None:
        # serialized straight from u (no message objects)
        self.pub_stamped.publish(self.encoder.twist_stamped(ns, u))
        self.pub_cmd.publish(codec.twist_cdr(u))
        self.await_reply()


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog='policy_node', description=__doc__.split('\n')[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument('--ckpt', help='policy checkpoint (gyre.policy/1)')
    src.add_argument('--controller', help='controller instead of a checkpoint: '
                     + ', '.join(controller_names()))
    p.add_argument('--noise-std', type=float, default=0.0,
                   help='Gaussian exploration noise on commands, m/s (data collection)')
    p.add_argument('--noise-seed', type=int, default=0)
    p.add_argument('--torch-threads', type=int, default=1,
                   help='torch intra-op threads of the actor (default 1: one observation at a '
                        'time gains nothing from more, and they take CPU from the other nodes)')
    return p.parse_args(argv)


def load_actor(args: argparse.Namespace):
    if args.ckpt:
        import torch  # noqa: PLC0415 - Policy has imported it already
        torch.set_num_threads(args.torch_threads)
        policy = Policy.load(args.ckpt)
        policy.name = args.ckpt
        return policy
    return make_controller(args.controller)


def main(args: list[str] | None = None) -> int:
    argv = remove_ros_args(args if args is not None else sys.argv)[1:]
    opts = parse_args(argv)
    if opts.noise_std < 0:
        print(f'policy_node: --noise-std must be >= 0, got {opts.noise_std}', file=sys.stderr)
        return 2
    if opts.torch_threads < 1:
        print(f'policy_node: --torch-threads must be >= 1, got {opts.torch_threads}',
              file=sys.stderr)
        return 2
    try:
        actor = load_actor(opts)
    except (CheckpointError, ValueError) as e:
        print(f'policy_node: {e}', file=sys.stderr)
        return 2
    return spin_node('policy_node', lambda: PolicyNode(actor, opts.noise_std, opts.noise_seed),
                     args)


if __name__ == '__main__':
    sys.exit(main())
