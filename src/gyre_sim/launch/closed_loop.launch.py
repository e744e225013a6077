"""sim_node + policy_node closed loop (container: ros2 launch gyre_sim closed_loop.launch.py).

  ros2 launch gyre_sim closed_loop.launch.py ckpt:=/ws/checkpoints/velhist.pt episodes:=3
  ros2 launch gyre_sim closed_loop.launch.py controller:=flow_compensating mode:=realtime
  ros2 launch gyre_sim closed_loop.launch.py viz:=true viz_sink:=spawn   # live rerun view
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = {
    'ckpt': ('', 'policy checkpoint; empty: use controller'),
    'controller': ('flow_compensating', 'classical controller when ckpt is empty'),
    'mode': ('lockstep', 'lockstep or realtime'),
    'episodes': ('3', 'episodes to run (0: forever)'),
    'seed': ('0', 'episode seed'),
    'preset': ('paper', 'paper or paper-literal'),
    'real_time_factor': ('1.0', 'realtime mode speed-up'),
    'namespace': ('', 'robot namespace, e.g. robot1'),
    'viz': ('false', 'also run viz_node (rerun)'),
    'viz_sink': ('auto', 'viz_node sink: auto, save, spawn, connect, serve'),
    'viz_target': ('gyre_viz.rrd', 'viz_node target: .rrd path (save) or viewer url'),
}


def _nodes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    ckpt = get('ckpt')
    policy_args = ['--ckpt', ckpt] if ckpt else ['--controller', get('controller')]
    ns = get('namespace')
    viz = get('viz').lower() in ('true', '1', 'yes')
    extra = [Node(package='gyre_sim', executable='viz_node', namespace=ns, output='screen',
                  parameters=[{'sink': get('viz_sink'), 'target': get('viz_target')}])] \
        if viz else []
    return extra + [
        Node(package='gyre_agent', executable='policy_node', namespace=ns,
             arguments=policy_args, output='screen'),
        Node(package='gyre_sim', executable='sim_node', namespace=ns, output='screen',
             parameters=[{'mode': get('mode'), 'episodes': int(get('episodes')),
                          'seed': int(get('seed')), 'preset': get('preset'),
                          'real_time_factor': float(get('real_time_factor')),
                          'wait_subscribers': 2 if viz else 1}]),
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGS.items()]
        + [OpaqueFunction(function=_nodes)])
