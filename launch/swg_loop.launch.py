"""Launch the servo loop: sim_node, controller_node, setpoint_node and analyzer_node.

Usage (a real ROS 2 Jazzy install)::

    ros2 launch swg_actuator swg_loop.launch.py preset:=article_nominal

``preset`` names a gear params file in share/swg_actuator/config/ and the controller
params file tuned for it (``controller_<preset>.yaml``), both generated from the
parameter schemas by ``make presets``.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    share = get_package_share_directory('swg_actuator')
    preset = LaunchConfiguration('preset').perform(context)
    params = os.path.join(share, 'config', f'{preset}.yaml')
    return [
        Node(package='swg_actuator', executable='sim_node', name='sim_node',
             parameters=[params], output='screen'),
        Node(package='swg_actuator', executable='controller_node', name='controller_node',
             parameters=[os.path.join(share, 'config', f'controller_{preset}.yaml')],
             output='screen'),
        Node(package='swg_actuator', executable='setpoint_node', name='setpoint_node',
             parameters=[{'waveform': LaunchConfiguration('waveform').perform(context),
                          'amplitude': 0.05, 'frequency': 1.0}], output='screen'),
        Node(package='swg_actuator', executable='analyzer_node', name='analyzer_node',
             output='screen'),
    ]


def generate_launch_description():
    """Return the launch description (four nodes, one preset params file)."""
    return LaunchDescription([
        DeclareLaunchArgument('preset', default_value='article_nominal',
                              description='gear preset: config/<preset>.yaml'),
        DeclareLaunchArgument('waveform', default_value='sine',
                              description='setpoint waveform (constant|step|square|sine|chirp)'),
        OpaqueFunction(function=_nodes),
    ])
