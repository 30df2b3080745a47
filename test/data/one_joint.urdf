<?xml version="1.0"?>
<!-- Test robot: strain-wave joints (article_nominal gear, ratio 80) behind topic_based_ros2_control/TopicBasedSystem with its default topics and threshold; position command interfaces. -->
<robot name="swg_test_one_joint">
  <link name="base_link"/>
  <link name="link1">
    <inertial><mass value="1.0"/><origin xyz="0 0 0.05"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="200" velocity="2.0"/>
  </joint>
  <ros2_control name="swg_test_one_jointSystem" type="system">
    <hardware>
      <plugin>topic_based_ros2_control/TopicBasedSystem</plugin>
    </hardware>
    <joint name="joint1">
      <param name="preset">article_nominal</param>
      <command_interface name="position"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
      <state_interface name="effort"/>
    </joint>
  </ros2_control>
  <transmission name="joint1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint1"><hardwareInterface>position</hardwareInterface></joint>
    <actuator name="joint1_motor"><mechanicalReduction>80</mechanicalReduction></actuator>
  </transmission>
</robot>
