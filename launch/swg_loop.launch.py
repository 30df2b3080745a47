"""Launch the servo loop: sim_node, controller_node, setpoint_node and analyzer_node.

Usage (a real ROS 2 Jazzy install)::

    ros2 launch swg_actuator swg_loop.launch.py preset:=article_nominal
    ros2 launch swg_actuator swg_loop.launch.py record:=false
    ros2 launch swg_actuator swg_loop.launch.py bag_dir:=/data/bags

``preset`` names a gear params file in share/swg_actuator/config/ and the controller
params file tuned for it (``controller_<preset>.yaml``), both generated from the
parameter schemas by ``make presets``; an unknown preset is refused with the list.
analyzer_node records the loop (about 1 GB/h) into ``bag_dir`` (default
``./swg_bags``) unless ``record:=false``; it analyses online either way.  The rules
live in :mod:`swg_actuator.nodes.launch_args`, tested without launch installed.
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from swg_actuator.nodes.launch_args import analyzer_parameters, preset_files


def _nodes(context):
    def arg(name):
        return LaunchConfiguration(name).perform(context)
    config = f'{get_package_share_directory("swg_actuator")}/config'
    # Raises with the list of presets: launch reports it and starts nothing.
    gear, controller = preset_files(config, arg('preset'))
    analyzer = analyzer_parameters(arg('record'), arg('bag_dir'))
    return [
        Node(package='swg_actuator', executable='sim_node', name='sim_node',
             parameters=[gear], output='screen'),
        Node(package='swg_actuator', executable='controller_node', name='controller_node',
             parameters=[controller], output='screen'),
        Node(package='swg_actuator', executable='setpoint_node', name='setpoint_node',
             parameters=[{'waveform': arg('waveform'), 'amplitude': 0.05, 'frequency': 1.0}],
             output='screen'),
        Node(package='swg_actuator', executable='analyzer_node', name='analyzer_node',
             parameters=[analyzer], output='screen'),
    ]


def generate_launch_description():
    """Return the launch description (four nodes, one preset params file)."""
    return LaunchDescription([
        DeclareLaunchArgument('preset', default_value='article_nominal',
                              description='gear preset: config/<preset>.yaml'),
        DeclareLaunchArgument('waveform', default_value='sine',
                              description='setpoint waveform (constant|step|square|sine|chirp)'),
        DeclareLaunchArgument('record', default_value='true',
                              description='analyzer_node records the loop to MCAP (true|false)'),
        DeclareLaunchArgument('bag_dir', default_value='',
                              description="directory of the bag (rosbag2_<date-time> inside); "
                                          "'' = ./swg_bags"),
        OpaqueFunction(function=_nodes),
    ])
