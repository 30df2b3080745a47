<?xml version="1.0"?>
<!--
  ros2_control tag of the swg_arm: one strain-wave actuator per joint, served by
  topic_based_ros2_control's TopicBasedSystem talking to swg_actuator's sim_node.

  Each joint names its gear preset (swg_actuator.model.catalog: csf_14_100,
  csf_25_100, csf_32_100, or a model preset) and may override any gear.* or
  drive.* parameter with a <param>; the transmission's joint-side
  mechanical_reduction is the gear ratio, as ros2_control's SimpleTransmission
  reads it.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">

  <!-- One joint of the ros2_control tag, with its SimpleTransmission. -->
  <xacro:macro name="swg_joint" params="name preset reduction command_interface">
    <joint name="${name}">
      <command_interface name="${command_interface}"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="effort"/>
      <param name="preset">${preset}</param>
    </joint>
    <transmission name="${name}_transmission">
      <plugin>transmission_interface/SimpleTransmission</plugin>
      <actuator name="${name}_motor" role="actuator1"/>
      <joint name="${name}" role="joint1">
        <mechanical_reduction>${reduction}</mechanical_reduction>
      </joint>
    </transmission>
  </xacro:macro>

  <xacro:macro name="swg_arm_ros2_control"
               params="name prefix command_interface joint_commands_topic joint_states_topic">
    <ros2_control name="${name}" type="system">
      <hardware>
        <plugin>topic_based_ros2_control/TopicBasedSystem</plugin>
        <!--
          Not the plugin's defaults (/robot_joint_commands, /robot_joint_states)
          and not /joint_states: joint_state_broadcaster publishes /joint_states
          from the state interfaces, and a second publisher of the same joints
          there (sim_node) would interleave two streams for every subscriber,
          robot_state_publisher included.  sim_node takes these names through its
          joint_commands_topic / joint_states_topic parameters.
        -->
        <param name="joint_commands_topic">${joint_commands_topic}</param>
        <param name="joint_states_topic">${joint_states_topic}</param>
      </hardware>
      <!-- Base and shoulder: CSF-32-100; elbow: CSF-25-100; wrist: CSF-14-100. -->
      <xacro:swg_joint name="${prefix}joint_1" preset="csf_32_100" reduction="100"
                       command_interface="${command_interface}"/>
      <xacro:swg_joint name="${prefix}joint_2" preset="csf_32_100" reduction="100"
                       command_interface="${command_interface}"/>
      <xacro:swg_joint name="${prefix}joint_3" preset="csf_25_100" reduction="100"
                       command_interface="${command_interface}"/>
      <xacro:swg_joint name="${prefix}joint_4" preset="csf_14_100" reduction="100"
                       command_interface="${command_interface}"/>
      <xacro:swg_joint name="${prefix}joint_5" preset="csf_14_100" reduction="100"
                       command_interface="${command_interface}"/>
      <xacro:swg_joint name="${prefix}joint_6" preset="csf_14_100" reduction="100"
                       command_interface="${command_interface}"/>
    </ros2_control>
  </xacro:macro>

</robot>
