<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>swg_actuator</name>
  <version>0.1.0</version>
  <description>
    Real-time simulation of a strain-wave (harmonic drive) gear actuator in a
    servo loop: nonlinear two-inertia gear dynamics (backlash, stiffness, mesh
    damping, friction, lubricant temperature), a position controller, setpoint
    generators, MCAP recording with online phase-lag analysis, and batch tools
    for parametric studies.
  </description>
  <maintainer email="maintainers@swg-actuator.dev">swg_actuator maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip-only keys exactly as rosdistro's rosdep/python.yaml spells them (checked
       2026-12-15): mcap-ros2-support (no python3- prefix, no -pip suffix) and
       python3-rosbags-pip below; every python3-* key here is listed there too. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- Robot mode and launch/swg_arm.launch.py (xacro, ros2_control stack). -->
  <exec_depend>python3-lxml</exec_depend>
  <exec_depend>urdfdom_py</exec_depend>
  <exec_depend>xacro</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>controller_manager</exec_depend>
  <exec_depend>joint_state_broadcaster</exec_depend>
  <exec_depend>joint_trajectory_controller</exec_depend>
  <exec_depend>topic_based_ros2_control</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
