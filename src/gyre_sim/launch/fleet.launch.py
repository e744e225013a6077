"""A fleet in one flow: one sim_node with N robots and their policies.

  ros2 launch gyre_sim fleet.launch.py robots:=10 ckpt:=velhist.pt episodes:=3
  ros2 launch gyre_sim fleet.launch.py robots:=4 policies:=per_robot controller:=straight
  ros2 launch gyre_sim fleet.launch.py robots:=10 flow:=/data/currents.nc mode:=realtime
  ros2 launch gyre_sim fleet.launch.py robots:=100 fleet_topic:=true   # simulation speed
  ros2 launch gyre_sim fleet.launch.py robots:=4 neighbours:=2 ckpt:=runs/x/velocity_n2_s1/best.pt

policies:=fleet (default) runs one policy_node for all robots (batched inference);
policies:=per_robot one policy_node under each robot's namespace (robot_0, ...), as each
robot of a real fleet runs its own. fleet_topic:=true (with policies:=fleet) batches each
step into one fleet/readings and one fleet/cmd message (docs/ros.md). Discovery stays on this
machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the user set a range before
launching.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = {
    'robots': ('3', 'robots in the flow (namespaces robot_0 .. robot_{N-1})'),
    'policies': ('fleet', 'fleet (one policy_node for all) or per_robot (one each)'),
    'ckpt': ('', 'policy checkpoint (a path or a shipped name); empty: use controller'),
    'controller': ('flow_compensating', 'controller when ckpt is empty'),
    'mode': ('lockstep', 'lockstep or realtime'),
    'episodes': ('3', 'episodes to run (0: forever)'),
    'seed': ('0', 'episode seed'),
    'flow': ('double_gyre', 'the flow: double_gyre or a CF NetCDF / Zarr file'),
    'lockstep_timeout': ('1.0', 'seconds after which a robot without an answer holds still'),
    'fleet_topic': ('false', 'true: one fleet/readings and one fleet/cmd per step (speed)'),
    'neighbours': ('0', "each robot's k nearest fleet-mates on its neighbours topic (for a "
                   'checkpoint trained with neighbours)'),
}


def _nodes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    robots = int(get('robots'))
    policy = {'ckpt': get('ckpt')} if get('ckpt') else {'controller': get('controller')}
    if get('policies') not in ('fleet', 'per_robot'):
        raise ValueError(f"policies must be fleet or per_robot, got {get('policies')!r}")
    if get('fleet_topic') not in ('true', 'false'):
        raise ValueError(f"fleet_topic must be true or false, got {get('fleet_topic')!r}")
    batched = get('fleet_topic') == 'true'
    if batched and get('policies') != 'fleet':
        raise ValueError('fleet_topic:=true needs policies:=fleet (one node answers fleet/cmd)')
    actions = []
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ:
        actions.append(SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    if get('policies') == 'fleet':
        actions.append(Node(package='gyre_agent', executable='policy_node', output='screen',
                            parameters=[{**policy, 'robots': robots,
                                         'fleet_topic': batched}]))
    else:
        actions += [Node(package='gyre_agent', executable='policy_node', output='screen',
                         namespace=f'robot_{i}', parameters=[policy]) for i in range(robots)]
    actions.append(Node(
        package='gyre_sim', executable='sim_node', output='screen',
        on_exit=Shutdown(reason='sim_node finished its episodes'),
        parameters=[{'robots': robots, 'mode': get('mode'), 'episodes': int(get('episodes')),
                     'seed': int(get('seed')), 'flow': get('flow'),
                     'lockstep_timeout': float(get('lockstep_timeout')),
                     'fleet_topic': batched, 'neighbours': int(get('neighbours'))}]))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGS.items()]
        + [OpaqueFunction(function=_nodes)])
