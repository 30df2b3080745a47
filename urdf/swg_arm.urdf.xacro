<?xml version="1.0"?>
<!--
  swg_arm: a 6-joint arm whose joints are strain-wave gear actuators of three
  sizes (Harmonic Drive CSF-32-100 at base and shoulder, CSF-25-100 at the elbow,
  CSF-14-100 at the wrist), simulated by swg_actuator's sim_node behind
  topic_based_ros2_control.

  Frames follow REP-103 (x forward, y left, z up; metres, kilograms, radians).
  At zero the arm stands straight up: joint_1 turns about z (base pan), joint_2
  and joint_3 about y (shoulder and elbow pitch), joint_4 about z (forearm
  roll), joint_5 about y (wrist pitch), joint_6 about z (flange roll).

  Expand:  xacro swg_arm.urdf.xacro [prefix:=left_] [command_interface:=position]
-->
<robot name="swg_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">

  <xacro:arg name="prefix" default=""/>
  <xacro:arg name="command_interface" default="position"/>
  <xacro:arg name="joint_commands_topic" default="/swg_arm/joint_commands"/>
  <xacro:arg name="joint_states_topic" default="/swg_arm/joint_states"/>
  <xacro:property name="prefix" value="$(arg prefix)"/>

  <xacro:include filename="swg_arm.ros2_control.xacro"/>

  <!-- A link as a solid cylinder of mass m, radius r, length h along its z axis. -->
  <xacro:macro name="cylinder_link" params="name m r h">
    <link name="${name}">
      <inertial>
        <origin xyz="0 0 ${h / 2}" rpy="0 0 0"/>
        <mass value="${m}"/>
        <inertia ixx="${m * (3 * r * r + h * h) / 12}" ixy="0" ixz="0"
                 iyy="${m * (3 * r * r + h * h) / 12}" iyz="0" izz="${m * r * r / 2}"/>
      </inertial>
      <visual>
        <origin xyz="0 0 ${h / 2}" rpy="0 0 0"/>
        <geometry><cylinder radius="${r}" length="${h}"/></geometry>
      </visual>
      <collision>
        <origin xyz="0 0 ${h / 2}" rpy="0 0 0"/>
        <geometry><cylinder radius="${r}" length="${h}"/></geometry>
      </collision>
    </link>
  </xacro:macro>

  <!--
    A gear joint; effort is the gear's repeated peak torque (N·m) and velocity the
    output speed of a 3000 rpm servo through the 100:1 gear (3.14 rad/s).
  -->
  <xacro:macro name="gear_joint" params="name type parent child xyz axis effort">
    <joint name="${name}" type="${type}">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <xacro:if value="${type == 'revolute'}">
        <limit lower="${-pi}" upper="${pi}" effort="${effort}" velocity="3.14"/>
      </xacro:if>
      <xacro:unless value="${type == 'revolute'}">
        <limit effort="${effort}" velocity="3.14"/>
      </xacro:unless>
      <dynamics damping="0.0" friction="0.0"/>
    </joint>
  </xacro:macro>

  <link name="world"/>
  <joint name="${prefix}world_joint" type="fixed">
    <parent link="world"/>
    <child link="${prefix}base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <xacro:cylinder_link name="${prefix}base_link" m="6.0" r="0.08" h="0.10"/>
  <xacro:cylinder_link name="${prefix}link_1" m="4.0" r="0.07" h="0.12"/>
  <xacro:cylinder_link name="${prefix}link_2" m="5.0" r="0.06" h="0.40"/>
  <xacro:cylinder_link name="${prefix}link_3" m="3.0" r="0.05" h="0.35"/>
  <xacro:cylinder_link name="${prefix}link_4" m="1.5" r="0.04" h="0.10"/>
  <xacro:cylinder_link name="${prefix}link_5" m="1.0" r="0.04" h="0.08"/>
  <xacro:cylinder_link name="${prefix}link_6" m="0.3" r="0.03" h="0.03"/>
  <link name="${prefix}tool0"/>

  <xacro:gear_joint name="${prefix}joint_1" type="revolute" parent="${prefix}base_link"
                    child="${prefix}link_1" xyz="0 0 0.10" axis="0 0 1" effort="333"/>
  <xacro:gear_joint name="${prefix}joint_2" type="revolute" parent="${prefix}link_1"
                    child="${prefix}link_2" xyz="0 0 0.12" axis="0 1 0" effort="333"/>
  <xacro:gear_joint name="${prefix}joint_3" type="revolute" parent="${prefix}link_2"
                    child="${prefix}link_3" xyz="0 0 0.40" axis="0 1 0" effort="157"/>
  <xacro:gear_joint name="${prefix}joint_4" type="revolute" parent="${prefix}link_3"
                    child="${prefix}link_4" xyz="0 0 0.35" axis="0 0 1" effort="28"/>
  <xacro:gear_joint name="${prefix}joint_5" type="revolute" parent="${prefix}link_4"
                    child="${prefix}link_5" xyz="0 0 0.10" axis="0 1 0" effort="28"/>
  <xacro:gear_joint name="${prefix}joint_6" type="continuous" parent="${prefix}link_5"
                    child="${prefix}link_6" xyz="0 0 0.08" axis="0 0 1" effort="28"/>
  <joint name="${prefix}flange_joint" type="fixed">
    <parent link="${prefix}link_6"/>
    <child link="${prefix}tool0"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
  </joint>

  <xacro:swg_arm_ros2_control name="SwgArm" prefix="${prefix}"
                              command_interface="$(arg command_interface)"
                              joint_commands_topic="$(arg joint_commands_topic)"
                              joint_states_topic="$(arg joint_states_topic)"/>

</robot>
