"""What one more subscriber (a recorder) costs the publisher: the wall time of rclpy's
publish() of a pre-serialized Odometry (sim_node's hot path) with one subscriber process
against two, alternated, in Fast DDS's default (synchronous) publication mode and, with
--async, in RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS. Loopback only, own domain.

    python scripts/dds_publish_cost.py [--rounds 2] [--messages 3000] [--async]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from gyre_trainer.closed_loop import ros_env

SUBSCRIBER = r'''
import sys
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile
rclpy.init()
node = rclpy.create_node('reader_' + sys.argv[1])
node.create_subscription(Odometry, 'odom', lambda data: None, QoSProfile(depth=1000), raw=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


def publish_times(readers: int, messages: int, env: dict[str, str]) -> np.ndarray:
    """Seconds per publish() of `messages` odometry messages to `readers` subscribers."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile

    from gyre_agent.contract import codec
    procs = [subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(i)], env=env)
             for i in range(readers)]
    try:
        rclpy.init()
        node = rclpy.create_node('publisher')
        pub = node.create_publisher(Odometry, 'odom', QoSProfile(depth=1000))
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < readers:
            if time.monotonic() > deadline:
                raise SystemExit(f'{readers} subscribers did not match within 30 s')
            time.sleep(0.05)
        time.sleep(1.0)  # discovery settles
        data = codec.Encoder().odom(5, np.zeros(2), np.zeros(2))
        out = np.empty(messages)
        for i in range(messages):
            t = time.perf_counter()
            pub.publish(data)
            out[i] = time.perf_counter() - t
            if i % 10 == 9:
                time.sleep(0.0005)  # bursts of 10, as a lockstep step's messages come
        node.destroy_node()
        rclpy.shutdown()
        return out
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rounds', type=int, default=2)
    ap.add_argument('--messages', type=int, default=3000)
    ap.add_argument('--async', dest='asynchronous', action='store_true',
                    help='Fast DDS asynchronous publication mode')
    args = ap.parse_args()
    env = ros_env()
    if args.asynchronous:
        env['RMW_FASTRTPS_PUBLICATION_MODE'] = 'ASYNCHRONOUS'
    os.environ.update(env)  # this process publishes under the same rules
    medians: dict[int, list[float]] = {1: [], 2: []}
    for r in range(args.rounds):
        for readers in (1, 2) if r % 2 == 0 else (2, 1):
            t = publish_times(readers, args.messages, env)
            medians[readers].append(float(np.median(t)) * 1e6)
            print(f'round {r}: {readers} subscriber(s): publish() median '
                  f'{medians[readers][-1]:.1f} us, p90 {np.percentile(t, 90) * 1e6:.1f} us',
                  flush=True)
    one, two = (float(np.median(medians[k])) for k in (1, 2))
    print(f'publish() with 2 subscribers / with 1: {two:.1f} / {one:.1f} us = {two / one:.2f}x '
          f'(+{two - one:.1f} us per message)')


if __name__ == '__main__':
    main()
