"""recorder_node: record the contract topics to rosbag2 (MCAP storage) with rosbags.

  ros2 run gyre_trainer recorder_node --out bags/run1 [--split-size-mb 512]
      [--split-duration 600] [--ros-args -r __ns:=/robot1]

Messages are taken serialized (raw CDR, as `ros2 bag record` stores them) and written with the
time they are taken as log time: every --poll-period (0.05 s) a timer takes all queued
messages, topic by topic, latched topics first (one executor wake-up per batch instead of one
per message, which costs more than the write; docs/performance.md). Readers order
by the header stamps, not by the log time. The output is one standard rosbag2 directory
(metadata.yaml + .mcap), or with splitting a folder of them (OUT/part-0000, OUT/part-0001,
...). At every episode end
start the current MCAP chunk is closed and flushed, and so is whatever arrived before a pause
of 0.5 s: after a SIGKILL mid-stream the episodes before the last one or two are on disk, after
the stream stopped everything is. SIGINT or SIGTERM closes the bag cleanly. Every flag is
also a ROS parameter (out, split_size_mb, split_duration, topics, poll_period: -p, a params
file, a launch file's parameters=).
"""
from __future__ import annotations

import pathlib
import sys
import time

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from rosbags.rosbag2 import Writer

from gyre_agent.base_node import (LATCHED_QOS, READINGS_QOS, GyreNode, Param, ParamTable,
                                  print_help, spin_node, topic_class)
from gyre_agent.contract import topics
from gyre_trainer.data.mcap import COMPRESSIONS, offered_qos, open_writer, typestore
from gyre_trainer.locks import FolderLock, FolderLocked


CHECKPOINT_DELAY = 10  # odom messages after an episode start
IDLE_FLUSH_S = 0.5  # flush the open chunk after this long without a message


class BagSink:
    """rosbags Writer with splitting by size or duration (pure; no ROS)."""

    def __init__(self, out: pathlib.Path, split_bytes: int = 0,
                 split_seconds: float = 0.0, compression: str = 'none') -> None:
        self.lock = FolderLock(out, 'recorder_node').acquire()  # FolderLocked: a second one
        if out.exists():
            self.lock.release()
            raise FileExistsError(f'{out} exists already; recorder_node never overwrites')
        self.out = out
        self.split_bytes, self.split_seconds = split_bytes, split_seconds
        self.compression = compression
        self.split = bool(split_bytes or split_seconds)
        self.typestore = typestore()
        self.part = -1
        self.writer: Writer | None = None
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.bytes = 0
        self.opened = 0.0
        if self.split:
            out.mkdir(parents=True)
        self._open()

    def _open(self) -> None:
        self.part += 1
        path = self.out / f'part-{self.part:04d}' if self.split else self.out
        self.writer = open_writer(path, self.compression)
        self.connections = {}
        self.bytes = 0
        self.opened = time.monotonic()

    def write(self, topic: str, msgtype: str, log_ns: int, data: bytes) -> None:
        conn = self.connections.get(topic)
        if conn is None:
            conn = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                              offered_qos_profiles=offered_qos(topic))
            self.connections[topic] = conn
        self.writer.write(conn, log_ns, data)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.bytes += len(data)

    def flush(self) -> None:
        """Make what was written durable: close the open MCAP chunk and flush the file."""
        storage = getattr(self.writer, 'storage', None)
        if storage is not None and hasattr(storage, 'close_chunk'):
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()

    def checkpoint(self) -> bool:
        """flush() at an episode end and split if due. True if it split."""
        self.flush()
        due = (self.split_bytes and self.bytes >= self.split_bytes) or \
            (self.split_seconds and time.monotonic() - self.opened >= self.split_seconds)
        if due:
            self.writer.close()
            self._open()
            return True
        return False

    def close(self) -> None:
        try:
            if self.writer is not None:
                self.writer.close()
                self.writer = None
        finally:
            self.lock.release()


TABLE = ParamTable([
    Param('out', 'str', '', 'the bag directory to create (never overwritten)', read_only=True,
          flag=True),
    Param('split_size_mb', 'float', 0.0, 'start a new part at this size in MiB (0: never)',
          low=0.0, high=1e6, read_only=True, flag=True),
    Param('split_duration', 'float', 0.0, 'start a new part after this many wall seconds (0: '
          'never)', low=0.0, high=1e9, read_only=True, flag=True),
    Param('topics', 'strs', topics.recorded(), 'contract topics to record (default: all)',
          read_only=True, choices=tuple(topics.recorded()), flag=True),
    Param('compression', 'str', 'none', 'MCAP chunk compression: none, or zstd (about a fifth '
          'of the size; docs/performance.md)', read_only=True, choices=COMPRESSIONS,
          flag=True),
    Param('robots', 'int', 1, "a fleet's robots: every topic under each robot's namespace "
          "(robot_0 .. robot_{N-1}, as sim_node's; /clock and /tf once)", read_only=True,
          low=1, high=topics.MAX_ROBOTS),
    Param('robot_names', 'strs', [''], "the fleet's namespaces (['']: robot_0 .. "
          'robot_{N-1} for robots > 1)', read_only=True),
    Param('poll_period', 'float', 0.05, 'wall seconds between takes of the queued messages '
          '(0: a callback per message, which costs more CPU)', low=0.0, high=1.0,
          read_only=True, flag=True),
])


class RecorderNode(GyreNode):
    def __init__(self, overrides: list[Parameter] | None = None) -> None:
        super().__init__('recorder_node', parameter_overrides=overrides or [])
        values = self.declare_table(TABLE)  # ValueError: exit 2, before anything is written
        if not values['out']:
            raise ValueError('parameter out (--out): the bag directory to create is needed')
        names, poll_period = values['topics'], values['poll_period']
        namespaces = topics.fleet_namespaces(values['robots'], values['robot_names'])
        names = list(dict.fromkeys(topics.robot_topic(ns, t) for ns in namespaces
                                   for t in names))
        try:
            self.sink = BagSink(pathlib.Path(values['out']),
                                int(values['split_size_mb'] * 2**20), values['split_duration'],
                                values['compression'])
        except (OSError, FolderLocked) as e:  # it exists, a recorder writes it, no write access
            raise ValueError(f'parameter out = {values["out"]!r}: {e}') from None
        try:
            self._subscribe(names, poll_period)
        except BaseException:
            self.sink.close()
            raise

    def _subscribe(self, names: list[str], poll_period: float) -> None:
        sink = self.sink
        self.latched_cache: dict[str, tuple[str, bytes]] = {}
        self._checkpoint_in = 0
        self._checkpoint_due = False
        self._unflushed = False
        self._last_write = 0.0
        self.drains: list = []
        self.latched = topics.latched()
        # latched topics first: in a batch, an episode message is written before its steps
        for topic in sorted(names, key=lambda t: topics.topic(t).name not in self.latched):
            base = topics.topic(topic).name  # the contract's name (robot_0/odom: odom)
            msgtype = topics.topic(topic).msg_type
            qos = LATCHED_QOS if base in self.latched else READINGS_QOS
            name = self.resolve_topic_name(topic)
            if poll_period > 0:
                on_data = (lambda data, n=name, t=msgtype, b=base: self._on(n, t, b, data))
                self.drains.append(self.polled_subscription(topic, on_data, qos))
            else:  # one message is a batch
                def on_message(data: bytes, n=name, t=msgtype, b=base) -> None:
                    self._on(n, t, b, data)
                    self._after_batch()
                self.create_subscription(topic_class(topic), topic, on_message, qos, raw=True)
        if self.drains:
            self.steady_timer(poll_period, self.drain)
        self.steady_timer(IDLE_FLUSH_S / 2, self._flush_when_idle)
        self.cpu0 = time.process_time()
        self.get_logger().info(f'recording {len(names)} topics to {sink.out}')

    def drain(self) -> None:
        """Take every queued message, topic by topic (polled mode)."""
        for drain in self.drains:
            drain()
        self._after_batch()

    def _flush_when_idle(self) -> None:
        # When the stream pauses (the run ended, the sim waits) make the tail durable, so
        # even a SIGKILL then loses no message, only the footer.
        if self._unflushed and time.monotonic() - self._last_write >= IDLE_FLUSH_S \
                and self.failure is None:
            try:
                self.sink.flush()
            except OSError as e:
                self._disk_failed(e)
            self._unflushed = False

    def _disk_failed(self, e: OSError) -> None:
        """The bag cannot be written (a full disk, a lost mount): stop recording; what the
        flushed chunks hold stays readable."""
        if self.failure is None:
            self.failure = (1, f'cannot write {self.sink.out} ({e.strerror or e}): recording '
                               'stopped. The episodes flushed before are readable; `gyre bag '
                               f'repair {self.sink.out} --out NEW` makes them a complete bag')

    def _on(self, name: str, msgtype: str, base: str, data: bytes) -> None:
        if self.failure is not None:
            return
        try:
            self._write(name, msgtype, base, data)
        except OSError as e:
            self._disk_failed(e)

    def _write(self, name: str, msgtype: str, base: str, data: bytes) -> None:
        self.sink.write(name, msgtype, time.time_ns(), data)
        self._unflushed, self._last_write = True, time.monotonic()
        if base in self.latched:
            self.latched_cache[name] = (msgtype, data)
        if base == topics.EPISODE and self.sink.counts.get(name, 0) > 1:
            # A new episode began. The last readings of the previous one can still arrive
            # on other topics just after this message, so make the data durable a few odom
            # messages later (after the batch they are in), when the previous episode is
            # surely complete.
            self._checkpoint_in = CHECKPOINT_DELAY
        elif base == topics.ODOM and self._checkpoint_in > 0:
            self._checkpoint_in -= 1
            self._checkpoint_due = self._checkpoint_in == 0

    def _after_batch(self) -> None:
        if self._checkpoint_due and self.failure is None:
            self._checkpoint_due = False
            try:
                if self.sink.checkpoint():
                    # a new part: it starts with the latched messages again
                    for n, (t, d) in self.latched_cache.items():
                        self.sink.write(n, t, time.time_ns(), d)
            except OSError as e:
                self._disk_failed(e)

    def close(self) -> None:
        if self.drains and self.failure is None:
            self.drain()  # what arrived since the last batch
        try:
            self.sink.close()
        except OSError as e:
            self._disk_failed(e)
            return
        counts = ', '.join(f'{k} {v}' for k, v in sorted(self.sink.counts.items()))
        steps = max(max((v for k, v in self.sink.counts.items() if k.endswith('/odom')),
                        default=0), 1)
        cpu_ms = 1e3 * (time.process_time() - self.cpu0) / steps
        print(f'recorder_node: closed {self.sink.out} ({counts}); {cpu_ms:.3f} ms CPU per '
              f'step', file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if print_help('recorder_node', __doc__, TABLE.help_rows(), argv):
        return 0
    overrides = TABLE.flag_overrides('recorder_node', remove_ros_args(argv)[1:])
    return spin_node('recorder_node', lambda: RecorderNode(overrides), args,
                     on_exit=lambda node: node.close())


if __name__ == '__main__':
    sys.exit(main())
