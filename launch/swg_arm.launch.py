"""Launch the swg_arm under ros2_control: controller_manager, robot_state_publisher, sim_node.

Usage (a real ROS 2 Jazzy install with ros2_control, ros2_controllers, xacro,
robot_state_publisher and topic_based_ros2_control)::

    ros2 launch swg_actuator swg_arm.launch.py

Then, for example, send a trajectory (one command line)::

    ros2 action send_goal /joint_trajectory_controller/follow_joint_trajectory
        control_msgs/action/FollowJointTrajectory
        "{trajectory: {joint_names: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6],
          points: [{positions: [0.3, 0.2, -0.4, 0.5, 0.3, 0.6], time_from_start: {sec: 3}}]}}"

What runs:

- ``xacro urdf/swg_arm.urdf.xacro`` gives ``robot_description``;
- robot_state_publisher publishes it on /robot_description (and /tf from
  /joint_states);
- ros2_control_node (controller_manager, config/controllers.yaml) reads the
  description from /robot_description, as Jazzy's controller_manager does, and
  loads topic_based_ros2_control/TopicBasedSystem, which talks to sim_node on
  /swg_arm/joint_commands and /swg_arm/joint_states (the hardware params of the
  URDF's <ros2_control> tag);
- sim_node simulates one strain-wave actuator with its servo drive per joint of
  that tag; it reads the same ``robot_description`` and takes its topic names from
  the same hardware params;
- spawners start joint_state_broadcaster (/joint_states) and then
  joint_trajectory_controller (position command interface).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.substitutions import Command, FindExecutable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    """Return the launch description (controller_manager, robot_state_publisher, sim_node)."""
    share = FindPackageShare('swg_actuator')
    description = ParameterValue(
        Command([PathJoinSubstitution([FindExecutable(name='xacro')]), ' ',
                 PathJoinSubstitution([share, 'urdf', 'swg_arm.urdf.xacro'])]),
        value_type=str)
    controllers = PathJoinSubstitution([share, 'config', 'controllers.yaml'])

    robot_state_publisher = Node(
        package='robot_state_publisher', executable='robot_state_publisher',
        parameters=[{'robot_description': description}], output='screen')
    controller_manager = Node(
        package='controller_manager', executable='ros2_control_node',
        parameters=[controllers],
        # Jazzy: the controller manager takes the description from the topic.
        remappings=[('~/robot_description', '/robot_description')],
        output='screen')
    sim_node = Node(
        package='swg_actuator', executable='sim_node', name='sim_node',
        parameters=[{'robot_description': description,
                     'rate': LaunchConfiguration('rate')}],
        output='screen')
    joint_state_broadcaster = Node(
        package='controller_manager', executable='spawner',
        arguments=['joint_state_broadcaster', '--controller-manager', '/controller_manager'])
    joint_trajectory_controller = Node(
        package='controller_manager', executable='spawner',
        arguments=['joint_trajectory_controller', '--controller-manager',
                   '/controller_manager'])
    return LaunchDescription([
        DeclareLaunchArgument('rate', default_value='1000.0',
                              description='sim_node integration and publish rate (Hz)'),
        robot_state_publisher,
        sim_node,
        controller_manager,
        joint_state_broadcaster,
        # The trajectory controller after the broadcaster, as ros2_control_demos do.
        RegisterEventHandler(OnProcessExit(target_action=joint_state_broadcaster,
                                           on_exit=[joint_trajectory_controller])),
    ])
