"""Fixtures for multi-process ROS tests: a listener node of the test's own (own rclpy Context,
own domain, loopback only) that records what the simulator publishes."""
from __future__ import annotations

import os
import threading
import time
import zlib
from collections import defaultdict

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from gyre_agent.contract.codec import odom_position, stamp_to_ns, twist_command  # noqa
from gyre_agent.contract.episode import EpisodeInfo  # noqa: E402
from gyre_agent.base_node import LATCHED_QOS, READINGS_QOS  # noqa: E402
from gyre_trainer.closed_loop import ros_env  # noqa: E402


class Listener:
    """Records odom positions and applied commands per namespace, with arrival times."""

    def __init__(self, domain_id: int, namespaces=('',), tf: bool = False) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node('test_listener', context=self.ctx)
        self.odom = defaultdict(list)  # ns -> [(stamp_ns, (x, y), arrival)]
        self.applied = defaultdict(list)  # ns -> [(stamp_ns, (ux, uy), arrival)]
        self.episodes = defaultdict(dict)  # ns -> {index: EpisodeInfo}
        self.lock = threading.Lock()
        for ns in namespaces:
            prefix = f'{ns}/' if ns else ''
            self.node.create_subscription(Odometry, f'{prefix}odom',
                                          lambda m, ns=ns: self._odom(ns, m), READINGS_QOS)
            self.node.create_subscription(TwistStamped, f'{prefix}cmd_vel/applied',
                                          lambda m, ns=ns: self._applied(ns, m), READINGS_QOS)
            self.node.create_subscription(String, f'{prefix}episode',
                                          lambda m, ns=ns: self._episode(ns, m), LATCHED_QOS)
        self.tf = []  # (frame_id, child_frame_id, stamp_ns, (x, y)) of every /tf transform
        if tf:
            from tf2_msgs.msg import TFMessage  # built by scripts/build_tf2_msgs.py
            self.node.create_subscription(TFMessage, '/tf', self._tf, READINGS_QOS)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context is shut down at teardown
            pass

    def _odom(self, ns, m) -> None:
        with self.lock:
            self.odom[ns].append((stamp_to_ns(m.header.stamp), tuple(odom_position(m)),
                                  time.monotonic()))

    def _tf(self, m) -> None:
        with self.lock:
            for t in m.transforms:
                p = t.transform.translation
                self.tf.append((t.header.frame_id, t.child_frame_id,
                                stamp_to_ns(t.header.stamp), (p.x, p.y)))

    def _applied(self, ns, m) -> None:
        with self.lock:
            self.applied[ns].append((stamp_to_ns(m.header.stamp), tuple(twist_command(m)),
                                     time.monotonic()))

    def _episode(self, ns, m) -> None:
        info = EpisodeInfo.from_json(m.data)
        with self.lock:
            self.episodes[ns][info.index] = info

    def wait_for_odom(self, ns: str, count: int, timeout: float = 15.0) -> int:
        """Block until `count` odom messages of `ns` arrived (a loaded listener lags)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                have = len(self.odom[ns])
            if have >= count:
                return have
            time.sleep(0.05)
        return have

    def wait_for_readers(self, publishers, timeout: float) -> list:
        """Block until every publisher is matched with a subscription other than this
        listener's own (DDS discovers each topic on its own); returns the topics still
        unmatched at the deadline."""
        own = {sub.topic_name for sub in self.node.subscriptions}
        deadline = time.monotonic() + timeout
        while True:
            missing = [p.topic_name for p in publishers
                       if p.get_subscription_count() < 1 + (p.topic_name in own)]
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.05)

    def publisher(self, msg_type, topic):
        return self.node.create_publisher(msg_type, topic, READINGS_QOS)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(timeout=2.0)


_tests_run = 0


@pytest.fixture(autouse=True)
def test_domain(monkeypatch, request):
    """A ROS domain of this test's own, exported as ROS_DOMAIN_ID (so every ros_env() and gyre
    command of the test uses it): each pytest-xdist worker cycles through its own share of
    1-100, offset per test run so that two runs side by side rarely meet."""
    global _tests_run
    _tests_run += 1
    workers = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    worker = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
    span = max(1, 100 // max(workers, 1))
    run = getattr(request.config, 'workerinput', {}).get('testrunuid', str(os.getpid()))
    base = zlib.crc32(run.encode())
    domain = 1 + (base + worker * span + _tests_run % span) % 100
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    return domain


@pytest.fixture
def ros_domain(test_domain):
    return test_domain, ros_env()


@pytest.fixture
def listener_factory(ros_domain):
    made = []

    def make(namespaces=('',), domain=None, tf=False):
        lst = Listener(ros_domain[0] if domain is None else domain, namespaces, tf)
        made.append(lst)
        return lst
    yield make
    for lst in made:
        lst.close()



@pytest.fixture
def script(monkeypatch, capsys):
    """script('flow_transfer.py') -> a runner of that scripts/ file's main() in this process
    (torch imported once, not per run), returning a subprocess.CompletedProcess."""
    import importlib.util
    import pathlib
    import subprocess
    import sys

    def load(name: str):
        path = pathlib.Path(__file__).resolve().parents[1] / 'scripts' / name
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)

        def run(*args) -> subprocess.CompletedProcess:
            argv = [str(path), *map(str, args)]
            monkeypatch.setattr(sys, 'argv', argv)
            try:
                code = module.main()
            except SystemExit as e:  # argparse's refusals: exit 2
                code = e.code
            out = capsys.readouterr()
            return subprocess.CompletedProcess(argv, code, out.out, out.err)
        return run
    return load


__all__ = ['Listener', 'Twist']
