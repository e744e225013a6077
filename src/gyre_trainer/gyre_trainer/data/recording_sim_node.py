"""recording_sim_node: sim_node that records what it publishes into a bag in its own process.

  ros2 run gyre_trainer recording_sim_node --record bags/run1 [--compression zstd]
      [--split-size-mb 512] [--split-duration 600] [--ros-args -p episodes:=10 ...]

The same node as sim_node (name, parameters, topics, behaviour), and every message it
publishes on a recorded topic (/clock, odom, the sensors, neighbours, cmd_vel/applied,
goal_pose, flow/params, episode; every robot's in a fleet) is also written to a rosbag2
directory (metadata.yaml + MCAP, the format recorder_node writes). A recorder in another
process costs the lockstep loop a DDS delivery per message on the critical path (a second
reader makes Fast DDS's publish() about 4x slower: docs/performance.md); here a step's
messages are written once they are all out, while the policy computes. What other nodes
publish (the policy's cmd_vel and cmd_vel/stamped) is not in this bag: cmd_vel/applied, the
command the simulator integrated, is what the dataset builder and `gyre train-offline` read.
Each episode's data is flushed when the next one starts; with --split-size-mb or
--split-duration a new part (OUT/part-0000, part-0001, ...) starts at an episode start once
the part is that large or old, beginning with the latched messages again, as recorder_node's
do. SIGINT or SIGTERM closes the bag; a disk that fails stops the node with exit 1 (the
flushed episodes stay readable: `gyre bag repair`).
"""
from __future__ import annotations

import pathlib
import sys
import time

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from gyre_agent.base_node import Param, ParamTable, print_help, spin_node
from gyre_agent.contract import topics
from gyre_sim.sim_node import TABLE as SIM_TABLE
from gyre_sim.sim_node import SimNode
from gyre_trainer.data.mcap import COMPRESSIONS
from gyre_trainer.data.recorder_node import BagSink
from gyre_trainer.locks import FolderLocked

TABLE = ParamTable([
    *SIM_TABLE,
    Param('record', 'str', '', 'the bag directory to create (never overwritten)',
          read_only=True, flag=True),
    Param('compression', 'str', 'none', 'MCAP chunk compression: none or zstd',
          read_only=True, choices=COMPRESSIONS, flag=True),
    Param('split_size_mb', 'float', 0.0, 'start a new part at an episode start once the part '
          'holds this many MiB (0: never)', low=0.0, high=1e6, read_only=True, flag=True),
    Param('split_duration', 'float', 0.0, 'start a new part at an episode start once the part '
          'is this many wall seconds old (0: never)', low=0.0, high=1e9, read_only=True,
          flag=True),
])


class RecordingSimNode(SimNode):
    def __init__(self, overrides: list[Parameter] | None = None) -> None:
        super().__init__(overrides, TABLE)  # ValueError: exit 2, before anything is written
        out = self.values['record']
        if self.fleet_topic:
            raise ValueError('parameter fleet_topic = true: the fleet topic publishes no '
                             'per-robot readings, so there is nothing per step to record')
        if not out:
            raise ValueError('parameter record (--record): the bag directory to create is '
                             'needed')
        try:
            self.sink = BagSink(pathlib.Path(out), int(self.values['split_size_mb'] * 2**20),
                                self.values['split_duration'], self.values['compression'])
        except (OSError, FolderLocked) as e:  # it exists, a recorder writes it, no access
            raise ValueError(f'parameter record = {out!r}: {e}') from None
        self.tap(self._write)
        self.latched = {pub.topic_name for (_, name), pub in self.publishers_by_topic.items()
                        if name in topics.latched()}
        self.latched_cache: dict[str, tuple[str, bytes]] = {}  # topic -> its last message
        self.get_logger().info(f'recording what it publishes to {out}')

    def _write(self, topic: str, msg_type: str, data: bytes) -> None:
        if self.failure is not None:
            return
        try:
            if topic.endswith('/' + topics.EPISODE) and self.sink.counts.get(topic) and \
                    self.sink.checkpoint():  # the episode before is complete: durable
                for name, (t, d) in self.latched_cache.items():  # a new part starts
                    self.sink.write(name, t, time.time_ns(), d)
            self.sink.write(topic, msg_type, time.time_ns(), data)
            if topic in self.latched:
                self.latched_cache[topic] = (msg_type, data)
        except OSError as e:
            self.failure = (1, f'cannot write {self.sink.out} ({e.strerror or e}): stopped. '
                               'The episodes flushed before are readable; `gyre bag repair '
                               f'{self.sink.out} --out NEW` makes them a complete bag')

    def close(self) -> None:
        self.flush_tap()  # the last step's messages
        try:
            self.sink.close()
        except OSError as e:
            print(f'recording_sim_node: cannot close {self.sink.out}: {e}', file=sys.stderr)
            return
        print(f'recording_sim_node: closed {self.sink.out} ({sum(self.sink.counts.values())} '
              f'messages on {len(self.sink.counts)} topics)', file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if print_help('recording_sim_node', __doc__, TABLE.help_rows(), argv):
        return 0
    overrides = TABLE.flag_overrides('recording_sim_node', remove_ros_args(argv)[1:])
    return spin_node('recording_sim_node', lambda: RecordingSimNode(overrides), args,
                     until=lambda node: node.done, on_exit=lambda node: node.close())


if __name__ == '__main__':
    sys.exit(main())
