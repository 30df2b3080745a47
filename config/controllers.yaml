# ros2_control controllers for the swg_arm (urdf/swg_arm.urdf.xacro), ROS 2 Jazzy.
#
# controller_manager runs read() -> update() -> write() at update_rate; with
# topic_based_ros2_control that is one /swg_arm/joint_states read and (when the
# commands moved) one /swg_arm/joint_commands message per period, matched by
# sim_node's 1 kHz loop.
controller_manager:
  ros__parameters:
    update_rate: 1000  # Hz

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    joint_trajectory_controller:
      type: joint_trajectory_controller/JointTrajectoryController

joint_trajectory_controller:
  ros__parameters:
    joints:
      - joint_1
      - joint_2
      - joint_3
      - joint_4
      - joint_5
      - joint_6
    # The joints' <command_interface name="position"/>: each drive closes its own
    # position/velocity/current loops (CSP), as an industrial servo drive does.
    command_interfaces:
      - position
    state_interfaces:
      - position
      - velocity
    allow_partial_joints_goal: false
    # Position command interface: the controller's PID gains are not used, the
    # sampled trajectory position goes out to each drive every period.
    constraints:
      stopped_velocity_tolerance: 0.01  # rad/s
      goal_time: 0.5                    # s beyond the trajectory's end
      joint_1: {trajectory: 0.05, goal: 0.005}  # rad
      joint_2: {trajectory: 0.05, goal: 0.005}
      joint_3: {trajectory: 0.05, goal: 0.005}
      joint_4: {trajectory: 0.05, goal: 0.005}
      joint_5: {trajectory: 0.05, goal: 0.005}
      joint_6: {trajectory: 0.05, goal: 0.005}
