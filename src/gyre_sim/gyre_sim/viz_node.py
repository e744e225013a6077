"""viz_node: log the contract topics to rerun, live, on the simulation-time timeline.

  ros2 run gyre_sim viz_node [--ros-args -p sink:=save -p target:=run.rrd -r __ns:=/robot1]

Subscribes episode, goal_pose and odom (whose twist.linear, the ground velocity, gives the
command the simulator applied: u = twist - flow at the robot), takes odom in batches and
labels its stamps with the ReadingAssembler of policy_node (odom_runs, the batch form of
pop_ready), and draws each episode with gyre_sim.viz: vorticity background computed from
the episode's flow parameters, flow arrows, trajectory coloured by time, position, goal and
target circle, command and local flow arrows (the flow model at the robot), and the scalars
distance, control effort, cumulative reward and hits. One subtree per episode under the
node's namespace; a fleet (robots:=N or robot_names, as sim_node's): one subtree per fleet
episode, the field once, a track per robot. sink: spawn a viewer, connect to a running one
(target = url), serve the web viewer, or save an .rrd (target = path; the default where there
is no display).
"""
from __future__ import annotations

import dataclasses
import functools
import sys
import time

import numpy as np
from rclpy.serialization import deserialize_message
from rclpy.utilities import remove_ros_args

from gyre_agent.base_node import (READINGS_QOS, GyreNode, Param, ParamTable, print_help,
                                  qos_profile, spin_node, topic_class)
from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import ReadingAssembler
from gyre_sim import viz

POLL_PERIOD = 0.1
BEST_EFFORT_READINGS_QOS = qos_profile(dataclasses.replace(topics.READINGS, reliable=False))

C = viz.VizConfig
# every parameter is read when the node starts (a later change would have no effect)
Start = functools.partial(Param, read_only=True)
TABLE = ParamTable([
    Start('sink', 'str', 'auto', 'rerun sink: auto (spawn with a display, else save), save, '
          'spawn, connect, serve', choices=viz.SINKS),
    Start('target', 'str', '', 'save: the .rrd path (empty: gyre_viz.rrd); connect: the viewer '
          'url (empty: the default one); serve: the gRPC port (empty: 9876; web page on 9090)'),
    Start('field_nx', 'int', C.field_nx, 'columns of the vorticity image', low=2, high=2000),
    Start('field_period', 'float', C.field_period, 'sim seconds between field refreshes',
          low=1e-3, high=1e6),
    Start('arrows_nx', 'int', C.arrows_nx, 'flow arrows per row', low=2, high=200),
    Start('flush_every', 'int', C.flush_every, 'most steps buffered before they are sent',
          low=1, high=10**6),
    Start('flush_seconds', 'float', C.flush_seconds, 'wall seconds after which they are sent',
          low=0.0, high=3600.0),
    Start('arrow_seconds', 'float', C.arrow_seconds, 'arrows: velocity times this many seconds',
          low=0.0, high=1e3),
    Start('blueprint_tabs', 'int', C.blueprint_tabs, 'most recent episodes with a tab in the '
          'blueprint (older ones stay recorded)', low=1, high=1000),
    Start('flow', 'str', C.flow, 'the flow file the simulator runs (its field is drawn when '
          'its content hash is the episode\'s); double_gyre: other flows are not drawn'),
    Start('field_max_hz', 'float', 10.0, 'most field refreshes per wall second (0: every '
          'field_period)', low=0.0, high=1e3),
    Start('bind', 'str', '127.0.0.1', 'serve: the interface the data server listens on '
          '(0.0.0.0: all, for viewers on other machines; there is no authentication)'),
    Start('web_viewer', 'bool', False, 'serve: also host the web viewer app on port 9090. '
          "rerun's web server takes no bind address and listens on every interface (0.0.0.0): "
          'it serves the viewer app only, the data stays on bind; off by default'),
    Start('reliable', 'bool', False, 'odom QoS: reliable (every step, also when the viewer '
          'falls behind; the loop pays for the acknowledgements) or best effort (default)'),
    Start('robots', 'int', 1, "a fleet's robots (namespaces robot_0 .. robot_{N-1}, as "
          "sim_node's; 1: the node's own topics)", low=1, high=topics.MAX_ROBOTS),
    Start('robot_names', 'strs', [''], "the fleet's namespaces (['']: robot_0 .. "
          'robot_{N-1} for robots > 1)'),
    Start('poll_period', 'float', POLL_PERIOD, 'wall seconds between takes of the queued odom '
          'messages (0: one callback per message, which costs the loop more CPU)', low=0.0,
          high=1.0),
])


@dataclasses.dataclass(frozen=True)
class VizNodeConfig:
    sink: str
    target: str
    viz: viz.VizConfig
    poll_period: float = POLL_PERIOD
    reliable: bool = False
    bind: str = '127.0.0.1'
    web_viewer: bool = False
    robots: tuple[str, ...] = ('',)


class RobotView:
    """One robot's odom on its way to the viewer: undecoded bytes, then decoded rows waiting
    for their episode, then its logger's track."""

    def __init__(self, namespace: str, logger: viz.StreamLogger) -> None:
        self.namespace, self.logger = namespace, logger
        # odom alone completes a step: the local-flow arrow comes from the flow model (the
        # sensed flow/velocity differs only by the sensor noise, default 0)
        self.assembler = ReadingAssembler(frozenset())
        self.raw: list[bytes] = []
        self.stamps = np.zeros(0, np.int64)  # decoded odom waiting for its episode, sorted
        self.states = np.zeros((0, 4))  # their positions and ground velocities
        self.drain_odom = None

    def assemble(self) -> None:
        if self.raw:
            stamps, states, ok = codec.fast_decode_many('odom/state', self.raw)
            for i in np.flatnonzero(~ok):  # another layout: as a message
                msg = deserialize_message(self.raw[i], topic_class(topics.ODOM))
                stamps[i] = codec.stamp_to_ns(msg.header.stamp)
                states[i] = np.concatenate(codec.decode('odom/state', msg))
            self.raw.clear()
            stamps = np.concatenate([self.stamps, stamps])
            stamps, first = np.unique(stamps, return_index=True)  # sorted, resends once
            self.stamps, self.states = stamps, np.concatenate([self.states, states])[first]
        ready, runs = self.assembler.odom_runs(self.stamps)
        for info, rows, ks in runs:
            self.logger.on_steps(info, ks, self.states[rows, :2],
                                 ground_velocities=self.states[rows, 2:])
        self.stamps, self.states = self.stamps[ready:], self.states[ready:]
        if len(self.stamps) > 10000:  # readings that never complete (no episode message)
            self.stamps, self.states = self.stamps[-10000:], self.states[-10000:]


class VizNode(GyreNode):
    def __init__(self) -> None:
        super().__init__('viz_node')
        self.config = self._read_config(self.declare_table(TABLE))  # ValueError: exit 2
        ns = self.get_namespace().strip('/')
        self.namespace = ns
        self.rec = viz.open_recording('gyre', self.config.sink, self.config.target,
                                      bind=self.config.bind,
                                      web_viewer=self.config.web_viewer)
        # a file is looked at once written: its blueprint goes in once, at close
        to_file = viz.resolve_sink(self.config.sink) == 'save'
        robots = self.config.robots
        fleet = viz.FleetScenes() if len(robots) > 1 else None
        self.views = [RobotView(r, viz.StreamLogger(
            self.rec, '/'.join(p for p in (ns, r) if p), self.config.viz,
            blueprint='finish' if to_file else 'episode', fleet=fleet,
            colour=viz.TRACK_COLOURS[i % len(viz.TRACK_COLOURS)] if fleet else None))
            for i, r in enumerate(robots)]
        # matplotlib's colour maps load at the first episode otherwise, inside the loop
        viz.colourise(np.zeros(1), 1.0)
        viz.time_colours(2)
        self.cpu0, self.main0 = time.process_time(), time.thread_time()
        # best effort by default, as a viewer of sensor data usually is: the sim then keeps
        # no acknowledgement state for this reader
        qos = READINGS_QOS if self.config.reliable else BEST_EFFORT_READINGS_QOS
        for view in self.views:
            self.subscribe_episode(view.assembler, view.assemble, namespace=view.namespace)
            # odom alone carries what is drawn per step: position, and in twist.linear the
            # ground velocity, which gives the command held over the step before (one message
            # per step instead of two: the node takes half the CPU). Kept as bytes and
            # decoded, assembled and logged per batch (fast_decode_many, odom_runs,
            # on_steps), not per message.
            odom = topics.robot_topic(view.namespace, topics.ODOM)
            if self.config.poll_period > 0:
                # taken in batches: one wake-up per message would cost the lockstep loop,
                # which shares the CPU, a third of its speed
                view.drain_odom = self.polled_subscription(odom, view.raw.append, qos)
            else:
                self.create_subscription(topic_class(topics.ODOM), odom,
                                         lambda data, v=view: self._on_odom(v, data), qos,
                                         raw=True)
        if self.config.poll_period > 0:
            self.steady_timer(self.config.poll_period, self._take_odom)
        where = self.config.target if self.config.sink in ('auto', 'save') else ''
        self.get_logger().info(f'rerun sink {self.config.sink} {where}'.rstrip())

    def _read_config(self, p: dict) -> VizNodeConfig:
        cfg = viz.VizConfig(field_nx=int(p['field_nx']), field_period=float(p['field_period']),
                            arrows_nx=int(p['arrows_nx']), flush_every=int(p['flush_every']),
                            flush_seconds=float(p['flush_seconds']),
                            arrow_seconds=float(p['arrow_seconds']),
                            blueprint_tabs=int(p['blueprint_tabs']),
                            field_max_hz=float(p['field_max_hz']), flow=p['flow'])
        target = p['target'] or ('gyre_viz.rrd' if p['sink'] in ('auto', 'save') else '')
        return VizNodeConfig(p['sink'], target, cfg, p['poll_period'], p['reliable'], p['bind'],
                             p['web_viewer'],
                             topics.fleet_namespaces(p['robots'], p['robot_names']))

    # ---------------------------------------------------------------- topics
    def _on_odom(self, view: RobotView, data: bytes) -> None:
        view.raw.append(data)
        view.assemble()

    def _take_odom(self) -> None:
        for view in self.views:
            view.drain_odom()
            view.assemble()

    def close(self) -> None:
        for view in self.views:
            if view.drain_odom is not None:
                view.drain_odom()  # what arrived since the last take
            view.assemble()
            view.logger.finish()
        self.rec.flush()
        self.rec.disconnect()
        logged = sum(v.logger.steps for v in self.views)
        episodes = len({root for v in self.views for root in v.logger.roots})
        steps = max(logged, 1)
        cpu_ms = 1e3 * (time.process_time() - self.cpu0) / steps
        main_ms = 1e3 * (time.thread_time() - self.main0) / steps
        self.get_logger().info(f'logged {logged} steps of '
                               f'{episodes} episodes; {cpu_ms:.3f} ms CPU per '
                               f'step ({main_ms:.3f} ms in the node thread, the rest in '
                               "Fast DDS's receive and rerun's encoder and writer threads)")


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if print_help('viz_node', __doc__, TABLE.help_rows(), argv):
        return 0
    TABLE.flag_overrides('viz_node', remove_ros_args(argv)[1:])  # it has none: refuses any
    viz.disable_analytics()
    return spin_node('viz_node', VizNode, args, on_exit=lambda node: node.close())


if __name__ == '__main__':
    sys.exit(main())
