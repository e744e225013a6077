"""The topic table of the contract: every topic's name, message type, QoS, rhythm and who
publishes it (docs/design.md, ROS 2 topic contract; docs/ros.md).

Names are relative (a namespace or remap moves them), except /clock, which is global like
Gazebo's. QoS is given as plain data (QosSpec); base_node turns it into rclpy profiles, so
this table is importable without ROS. Sensor topics come from the sensor table
(contract.sensors): one row per sensor.
"""
from __future__ import annotations

import dataclasses
import re

from gyre_agent.contract import sensors


@dataclasses.dataclass(frozen=True)
class QosSpec:
    depth: int
    reliable: bool = True
    transient_local: bool = False
    """Latched: the last message reaches a subscriber that joins late."""


READINGS = QosSpec(depth=1000)
"""Per-step topics. Deep history: a slow reader (a recorder) falls behind by up to 1000
samples without a drop."""
LATCHED = QosSpec(depth=1, transient_local=True)
"""Episode, goal and params: the last value reaches a node that joins late."""
COMMANDS = QosSpec(depth=50)
"""The simulator's command subscriptions."""


@dataclasses.dataclass(frozen=True)
class Topic:
    name: str
    msg_type: str
    qos: QosSpec
    per_step: bool
    """One message per control step (else per episode, latched)."""
    publisher: str
    meaning: str
    recorded: bool = True
    """In a recording by default (/tf is not: odom carries the same pose)."""
    only_with: str = ''
    """The node parameter that turns the topic on (fleet_topic, neighbours); '' for always."""


_BASE = (
    Topic('/clock', 'rosgraph_msgs/msg/Clock', READINGS, True, 'sim_node',
          'simulation time, global whatever the namespace (parameter publish_clock)'),
    Topic('odom', 'nav_msgs/msg/Odometry', READINGS, True, 'sim_node',
          'pose.position = (x, y, 0); twist.linear = ground velocity (flow + command)'),
    Topic('goal_pose', 'geometry_msgs/msg/PoseStamped', LATCHED, False, 'sim_node',
          'target of the current episode, stamped with its start'),
    Topic('flow/params', 'std_msgs/msg/Float64MultiArray', LATCHED, False, 'sim_node',
          "the flow's parameter vector of the episode, named by the layout label"),
    Topic('episode', 'std_msgs/msg/String', LATCHED, False, 'sim_node',
          'JSON EpisodeInfo: boundaries and flow time recoverable from a recording'),
    Topic('cmd_vel', 'geometry_msgs/msg/Twist', READINGS, True, 'policy_node',
          'commanded u in linear.x, linear.y (m/s, odometry frame)'),
    Topic('cmd_vel/stamped', 'geometry_msgs/msg/TwistStamped', READINGS, True, 'policy_node',
          'the command with the stamp of the readings it answers (lockstep)'),
    Topic('cmd_vel/applied', 'geometry_msgs/msg/TwistStamped', READINGS, True, 'sim_node',
          'the command integrated over the step with that stamp, after saturation'),
    Topic('/tf', 'tf2_msgs/msg/TFMessage', READINGS, True, 'sim_node',
          'odom frame -> robot frame at the robot (global; frames prefixed by the namespace: '
          'robot1/odom -> robot1/base_link)', recorded=False),
    Topic('neighbours', 'geometry_msgs/msg/PoseArray', READINGS, True, 'sim_node',
          'neighbours:=k (a fleet): the positions of the k nearest fleet-mates relative to '
          'the robot, nearest first (poses[j].position.x, .y in m; frame the robot\'s, '
          'robot_0/base_link); the observation block of a policy trained with neighbours',
          only_with='neighbours'),
    Topic('fleet/readings', 'std_msgs/msg/Float64MultiArray', READINGS, True, 'sim_node',
          'fleet_topic:=true (simulation speed): every robot\'s position and sensor readings '
          'of one stamp in one message, instead of the per-robot odom and sensor topics',
          recorded=False, only_with='fleet_topic'),
    Topic('fleet/cmd', 'std_msgs/msg/Float64MultiArray', READINGS, True, 'policy_node',
          'fleet_topic:=true: the commands of one stamp for the robots it answers (robot '
          'index, u_x, u_y), instead of the per-robot command topics', recorded=False,
          only_with='fleet_topic'),
)


def table() -> dict[str, Topic]:
    """Every topic of the contract, sensor topics included (name -> Topic)."""
    rows = list(_BASE)
    for s in sensors.SENSORS.values():
        rows.append(Topic(s.topic, s.msg_type, READINGS, True, 'sim_node',
                          f'{s.description} ({", ".join(s.features)}, {s.unit})'))
    return {t.name: t for t in rows}


def topic(name: str) -> Topic:
    """The contract's row of a topic, by its name or under a robot's namespace
    ('robot_0/odom' is odom)."""
    rows = table()
    if name in rows:
        return rows[name]
    parts = name.strip('/').split('/')
    for i in range(1, len(parts)):
        row = rows.get('/'.join(parts[i:]))
        if row is not None and not row.name.startswith('/'):
            return row
    raise ValueError(f'{name!r} is not a topic of the contract')


def latched() -> frozenset[str]:
    return frozenset(n for n, t in table().items() if not t.per_step)


def recorded() -> list[str]:
    """What a recording holds by default: every topic but /tf (/clock included)."""
    return sorted(n for n, t in table().items() if t.recorded)


EPISODE = 'episode'
GOAL = 'goal_pose'
PARAMS = 'flow/params'
ODOM = 'odom'
CLOCK = '/clock'
TF = '/tf'
CMD_VEL = 'cmd_vel'
CMD_STAMPED = 'cmd_vel/stamped'
CMD_APPLIED = 'cmd_vel/applied'
NEIGHBOURS = 'neighbours'
FLEET_READINGS = 'fleet/readings'
FLEET_CMD = 'fleet/cmd'
RESET_SERVICE = 'reset'
"""std_srvs/srv/Trigger: start a new episode."""


MAX_ROBOTS = 1000
_NAMESPACE = re.compile(r'[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*')


def fleet_namespaces(robots: int, names=()) -> tuple[str, ...]:
    """The namespaces of a fleet's robots, relative to the node's (sim_node and policy_node
    parameters robots and robot_names): the names given, else robot_0 .. robot_{N-1} for
    N > 1, else ('',): one robot on the node's own topics. A ValueError names a bad one."""
    names = tuple(n for n in names if n)
    if names:
        if robots not in (1, len(names)):
            raise ValueError(f'parameter robots = {robots} but robot_names lists {len(names)}')
    elif not 1 <= robots <= MAX_ROBOTS:
        raise ValueError(f'parameter robots must lie in [1, {MAX_ROBOTS}], got {robots}')
    else:
        names = ('',) if robots == 1 else tuple(f'robot_{i}' for i in range(robots))
    check_namespaces(names)
    return names


def check_namespaces(names: tuple[str, ...]) -> None:
    if not 1 <= len(names) <= MAX_ROBOTS:
        raise ValueError(f'a fleet has 1 to {MAX_ROBOTS} robots, got {len(names)}')
    if names == ('',):
        return
    for name in names:
        if not isinstance(name, str) or not _NAMESPACE.fullmatch(name):
            raise ValueError(f'robot namespace {name!r} is not a relative ROS name '
                             '(letters, digits, _ and /, starting with a letter)')
    if len(set(names)) != len(names):
        dup = sorted({r for r in names if names.count(r) > 1})
        raise ValueError(f'robot namespaces must differ, {dup} repeat')


def robot_topic(namespace: str, name: str) -> str:
    """A contract topic of the robot under `namespace` (global topics stay global)."""
    return name if name.startswith('/') or not namespace else f'{namespace}/{name}'
