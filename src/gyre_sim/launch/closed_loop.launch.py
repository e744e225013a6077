"""sim_node + policy_node closed loop, with an optional recorder and live rerun view.

  ros2 launch gyre_sim closed_loop.launch.py ckpt:=velhist.pt episodes:=3
  ros2 launch gyre_sim closed_loop.launch.py controller:=flow_compensating mode:=realtime
  ros2 launch gyre_sim closed_loop.launch.py params_file:=/path/lockstep_eval.yaml
  ros2 launch gyre_sim closed_loop.launch.py namespace:=robot1 record:=/bags/run1 viz:=true
  ros2 launch gyre_sim closed_loop.launch.py flow:=/data/currents.nc viz:=true

Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the user
set a range before launching. The shipped parameter files are in share/gyre_sim/config.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = {
    'params_file': ('', 'a ROS parameters YAML for the nodes (share/gyre_sim/config has some)'),
    'ckpt': ('', 'policy checkpoint (a path or a shipped name); empty: use controller'),
    'controller': ('flow_compensating', 'controller when ckpt is empty'),
    'mode': ('lockstep', 'lockstep or realtime'),
    'episodes': ('3', 'episodes to run (0: forever)'),
    'seed': ('0', 'episode seed'),
    'preset': ('paper', 'paper or paper-literal'),
    'flow': ('double_gyre', 'the flow: double_gyre or a CF NetCDF / Zarr file (sim and viz)'),
    'real_time_factor': ('1.0', 'realtime mode speed-up'),
    'namespace': ('', 'robot namespace, e.g. robot1'),
    'record': ('', 'a bag directory to record to (recorder_node); empty: no recording'),
    'compression': ('none', 'recorder MCAP chunk compression: none or zstd'),
    'viz': ('false', 'also run viz_node (rerun)'),
    'viz_sink': ('auto', 'viz_node sink: auto, save, spawn, connect, serve'),
    'viz_target': ('gyre_viz.rrd', 'viz_node target: .rrd path (save) or viewer url'),
}


def _nodes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    files = [get('params_file')] if get('params_file') else []
    ns = get('namespace')
    viz = get('viz').lower() in ('true', '1', 'yes')
    record = get('record')
    policy = {'ckpt': get('ckpt')} if get('ckpt') else {'controller': get('controller')}
    actions = []
    if 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ:
        actions.append(SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'))
    if viz:
        actions.append(Node(package='gyre_sim', executable='viz_node', namespace=ns,
                            output='screen', parameters=[*files, {
                                'sink': get('viz_sink'), 'target': get('viz_target'),
                                'flow': get('flow')}]))
    if record:
        actions.append(Node(package='gyre_trainer', executable='recorder_node', namespace=ns,
                            output='screen', parameters=[{
                                'out': record, 'compression': get('compression')}]))
    actions += [
        Node(package='gyre_agent', executable='policy_node', namespace=ns, output='screen',
             parameters=[*files, policy]),
        # the launch ends when the simulator has run its episodes (the recorder then closes
        # its bag on the SIGINT launch sends)
        Node(package='gyre_sim', executable='sim_node', namespace=ns, output='screen',
             on_exit=Shutdown(reason='sim_node finished its episodes'),
             parameters=[*files, {'mode': get('mode'), 'episodes': int(get('episodes')),
                                  'seed': int(get('seed')), 'preset': get('preset'),
                                  'flow': get('flow'),
                                  'real_time_factor': float(get('real_time_factor')),
                                  'wait_subscribers': 1 + viz + bool(record)}]),
    ]
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGS.items()]
        + [OpaqueFunction(function=_nodes)])
