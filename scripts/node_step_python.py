"""The per-step Python of the lockstep loop's two nodes, without DDS between them.

sim_node's share: `Simulator.step` and the CDR of the next readings and of cmd_vel/applied.
policy_node's share: decode flow/velocity and odom from their CDR, assemble, observe, run the
actor, publish cmd_vel and cmd_vel/stamped; its callbacks are called directly on a PolicyNode
that is never spun (its publishers have no subscribers). Prints the median microseconds per
step of each, over `--repeats` blocks. Run a tree against another by putting its src folders
first on PYTHONPATH, alternating the two in one command (the machines are noisy):

    python scripts/node_step_python.py --ckpt checkpoints/velhist.pt
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def sim_step_us(steps: int, repeats: int) -> list[float]:
    from gyre_agent.contract import codec  # noqa: PLC0415 - after the environment is set
    from gyre_sim.simulator import SimConfig, Simulator  # noqa: PLC0415
    sim, enc = Simulator(SimConfig(seed=0, episodes=0)), codec.Encoder()
    sim.begin_episode()
    u = np.array([0.3, -0.2])

    def one() -> None:
        ns = sim.stamp_ns
        result = sim.step(u)
        if result.done:
            sim.begin_episode()
        sim.reading_messages(enc)
        enc.twist_stamped(ns, result.applied)

    return _blocks(one, steps, repeats)


def policy_step_us(ckpt: str, steps: int, repeats: int) -> list[float]:
    import rclpy  # noqa: PLC0415
    from rclpy.parameter import Parameter  # noqa: PLC0415

    from gyre_agent.contract import codec  # noqa: PLC0415
    from gyre_agent.contract.episode import EpisodeInfo  # noqa: PLC0415
    from gyre_agent.policy_node import PolicyNode  # noqa: PLC0415
    rclpy.init()
    node = PolicyNode([Parameter('ckpt', value=ckpt)])
    seat = node.seats[0]  # the one robot
    try:
        sensor = node.spec.sensor
        dt_ns = 100_000_000
        total = steps * (repeats + 1)
        info = EpisodeInfo(index=0, start_ns=0, dt_ns=dt_ns, horizon=total + 1,
                           start=(0.5, 0.5), goal=(1.5, 0.5),
                           params=(('A', 0.1), ('eps', 0.2), ('omega', 0.63)), preset='paper',
                           seed=0)
        seat.assembler.on_episode(info)
        seat.assembler.on_goal(0, np.array(info.goal))
        rng = np.random.default_rng(0)
        enc = codec.Encoder()
        messages = iter([
            (enc.odom(k * dt_ns, rng.uniform(0, 1, 2), np.zeros(2)),
             None if sensor is None else
             enc.sensor(sensor, k * dt_ns, rng.normal(0, 0.3, sensor.channels)))
            for k in range(total)])

        def one() -> None:
            odom, reading = next(messages)
            if reading is not None:
                node._on_sensor(seat, sensor.name, *codec.fast_decode(sensor.topic, reading))
            node._on_odom(seat, *codec.fast_decode('odom', odom))

        out = _blocks(one, steps, repeats)
        if seat.last_k != total - 1:
            raise RuntimeError(f'the policy answered up to step {seat.last_k} of {total}')
        return out
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _blocks(one, steps: int, repeats: int) -> list[float]:
    for _ in range(steps):  # warm-up block
        one()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            one()
        out.append((time.perf_counter() - t0) / steps * 1e6)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--ckpt', default='velhist.pt', help='policy checkpoint (a shipped name)')
    ap.add_argument('--steps', type=int, default=4000, help='steps per timed block')
    ap.add_argument('--repeats', type=int, default=7, help='timed blocks')
    args = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', '91')
    for name, times in (('sim_node step', sim_step_us(args.steps, args.repeats)),
                        ('policy_node step', policy_step_us(args.ckpt, args.steps,
                                                            args.repeats))):
        print(f'{name}: median {statistics.median(times):.1f} us per step '
              f'(blocks: {", ".join(f"{t:.0f}" for t in times)})')


if __name__ == '__main__':
    main()
