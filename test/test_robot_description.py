"""load_robot_description: the example arm, xacro, text vs path, every refusal with its message."""

from pathlib import Path

import numpy as np
import pytest

from swg_actuator.model.catalog import CATALOG_PRESETS
from swg_actuator.robot.simulator import RobotSimulator
from swg_actuator.robot.description import load_robot_description, RobotDescriptionError

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / 'urdf' / 'swg_arm.urdf.xacro'
ARM_JOINTS = tuple(f'joint_{k}' for k in range(1, 7))


def urdf(ros2_control='', transmissions='', joint_type='revolute'):
    """Two links, one joint j1 of ``joint_type`` and a fixed joint, plus the given tags."""
    limit = '<limit lower="-1" upper="1" effort="10" velocity="1"/>'
    return f"""<?xml version="1.0"?>
<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="j1" type="{joint_type}"><parent link="a"/><child link="b"/>
    <axis xyz="0 0 1"/>{limit}</joint>
  <joint name="fixed_j" type="fixed"><parent link="b"/><child link="c"/></joint>
  {transmissions}
  {ros2_control}
</robot>"""


def system(joints, hardware_params='', name='S', type_='system'):
    return (f'<ros2_control name="{name}" type="{type_}"><hardware><plugin>p/P</plugin>'
            f'{hardware_params}</hardware>{joints}</ros2_control>')


def joint(name='j1', params='<param name="preset">csf_25_100</param>',
          commands='<command_interface name="position"/>',
          states='<state_interface name="position"/>', extra=''):
    return f'<joint name="{name}">{commands}{states}{params}{extra}</joint>'


def refused(text, *, path=None, **kw):
    with pytest.raises(RobotDescriptionError) as info:
        load_robot_description(str(path) if path else text, **kw)
    message = str(info.value)
    assert '\n' not in message
    return message


# -- the example arm -------------------------------------------------------------------

def test_example_arm_has_six_joints_in_order_with_ratios_sizes_and_interfaces():
    spec = load_robot_description(str(ARM))
    assert spec.name == 'swg_arm' and spec.source == str(ARM)
    assert spec.names == ARM_JOINTS
    assert spec.hardware['plugin'] == 'topic_based_ros2_control/TopicBasedSystem'
    assert spec.hardware['joint_commands_topic'] == '/swg_arm/joint_commands'
    assert spec.hardware['joint_states_topic'] == '/swg_arm/joint_states'
    assert [j.preset for j in spec.joints] == ['csf_32_100'] * 2 + ['csf_25_100'] + \
        ['csf_14_100'] * 3
    for j in spec.joints:
        assert j.values['gear.ratio'] == 100.0
        assert j.command_interfaces == ('position',)
        assert j.state_interfaces == ('position', 'velocity', 'effort')
        assert j.values['gear.stiffness_model'] == 'piecewise'
    k1 = [j.values['gear.stiffness_k1'] for j in spec.joints]
    assert k1[0] == k1[1] > k1[2] > k1[3] == k1[4] == k1[5]  # larger gear at the base
    assert k1[0] == CATALOG_PRESETS['csf_32_100']['gear.stiffness_k1']


def test_xacro_arguments_reach_the_description():
    spec = load_robot_description(str(ARM), mappings={'prefix': 'left_',
                                                      'command_interface': 'velocity'})
    assert spec.names == tuple(f'left_{n}' for n in ARM_JOINTS)
    assert all(j.command_interfaces == ('velocity',) for j in spec.joints)


def test_text_and_path_give_the_same_robot(tmp_path):
    text = urdf(system(joint()), transmissions='')
    path = tmp_path / 'r.urdf'
    path.write_text(text)
    from_text, from_path = load_robot_description(text), load_robot_description(str(path))
    assert from_text.source == 'robot_description' and from_path.source == str(path)
    assert from_text.joints == from_path.joints


def test_arm_simulates_1000_periods_with_finite_outputs():
    sim = RobotSimulator(load_robot_description(str(ARM)))
    for j in range(sim.n):
        sim.set_command(j, 'position', 0.01 * (j + 1))
    for _ in range(1000):
        sim.step(1e-3)
    out = sim.outputs()
    assert out.shape[0] == 6 and np.all(np.isfinite(out))
    assert np.all(np.abs(out[:, 0]) > 0.0)  # every joint moved towards its target


# -- values: preset, params, transmission ----------------------------------------------

def test_joint_params_override_the_preset_parsed_by_schema_type():
    params = ('<param name="preset">csf_25_100</param>'
              '<param name="gear.stiffness">2.5e4</param>'
              '<param name="drive.substeps">8</param>'
              '<param name="drive.feedback">output</param>'
              '<param name="mimic">j0</param>')  # a ros2_control param: accepted, unused
    j = load_robot_description(urdf(system(joint(params=params)))).joints[0]
    assert j.values['gear.stiffness'] == 2.5e4
    assert j.values['drive.substeps'] == 8 and isinstance(j.values['drive.substeps'], int)
    assert j.values['drive.feedback'] == 'output'
    assert j.values['gear.stiffness_k1'] == CATALOG_PRESETS['csf_25_100']['gear.stiffness_k1']


def test_hardware_swg_preset_serves_joints_without_their_own():
    text = urdf(system(joint(params=''), '<param name="swg_preset">csf_14_100</param>'))
    j = load_robot_description(text).joints[0]
    assert j.preset == 'csf_14_100'
    assert j.values['motor.torque_limit'] == CATALOG_PRESETS['csf_14_100']['motor.torque_limit']


ROS2_TRANSMISSION = ('<transmission name="t"><plugin>transmission_interface/SimpleTransmission'
                     '</plugin><actuator name="m" role="actuator1"/><joint name="j1" '
                     'role="joint1"><mechanical_reduction>{n}</mechanical_reduction></joint>'
                     '</transmission>')
ROS1_TRANSMISSION = ('<transmission name="t1"><type>transmission_interface/SimpleTransmission'
                     '</type><joint name="j1"><hardwareInterface>hardware_interface/'
                     'PositionJointInterface</hardwareInterface></joint><actuator name="m">'
                     '<mechanicalReduction>{n}</mechanicalReduction></actuator></transmission>')


def test_ratio_from_a_ros2_control_transmission_joint_side_reduction():
    text = urdf(system(joint() + ROS2_TRANSMISSION.format(n=-120)))
    assert load_robot_description(text).joints[0].values['gear.ratio'] == -120.0


def test_ratio_from_a_ros1_style_transmission():
    text = urdf(system(joint()), transmissions=ROS1_TRANSMISSION.format(n=80))
    assert load_robot_description(text).joints[0].values['gear.ratio'] == 80.0


def test_top_level_ros2_control_style_transmission_is_read_too():
    # urdf_parser_py raises on it (no <hardwareInterface>): it is taken out before parsing.
    text = urdf(system(joint()), transmissions=ROS2_TRANSMISSION.format(n=50))
    assert load_robot_description(text).joints[0].values['gear.ratio'] == 50.0


def test_joint_gear_ratio_param_wins_over_the_transmission():
    params = '<param name="preset">csf_25_100</param><param name="gear.ratio">60</param>'
    text = urdf(system(joint(params=params) + ROS2_TRANSMISSION.format(n=120)))
    assert load_robot_description(text).joints[0].values['gear.ratio'] == 60.0


def test_several_system_tags_give_all_joints_in_order():
    text = f"""<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
      <joint name="j1" type="continuous"><parent link="a"/><child link="b"/></joint>
      <joint name="j2" type="continuous"><parent link="b"/><child link="c"/></joint>
      {system(joint('j2'), name='A')}{system(joint('j1'), name='B')}
      {system('', name='IMU', type_='sensor')}</robot>"""
    assert load_robot_description(text).names == ('j2', 'j1')


# -- bad input: one line naming the source, the tag and the joint ---------------------

def test_missing_file():
    msg = refused(None, path='/nonexistent/arm.urdf')
    assert msg.startswith('/nonexistent/arm.urdf: no such file')


def test_malformed_xml():
    msg = refused('<robot name="r"><link name="a"></robot>')
    assert msg.startswith('robot_description: malformed XML:') and 'line 1' in msg


def test_xacro_failure_names_the_file(tmp_path):
    bad = tmp_path / 'bad.urdf.xacro'
    bad.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                   '<link name="${undefined_property}"/></robot>')
    msg = refused(None, path=bad)
    assert msg.startswith(f'{bad}: xacro expansion failed:') and 'undefined_property' in msg


def test_mappings_for_urdf_text_refused():
    msg = refused(urdf(system(joint())), mappings={'prefix': 'x'})
    assert 'xacro arguments' in msg and 'URDF text' in msg


def test_urdf_without_ros2_control():
    assert refused(urdf()) == ('robot_description: no <ros2_control> tag: add <ros2_control '
                               'name="…" type="system"> with the joints to simulate')


def test_ros2_control_without_system_tag():
    msg = refused(urdf(system(joint(), type_='sensor')))
    assert msg.startswith('robot_description: no <ros2_control type="system"> tag')


def test_ros2_control_without_joints():
    msg = refused(urdf(system('')))
    assert msg == ('robot_description: <ros2_control name="S">: no <joint> in the tag: add one '
                   '<joint name="…"> per simulated joint')


def test_joint_not_in_the_urdf():
    msg = refused(urdf(system(joint('elbow'))))
    assert msg == ('robot_description: <ros2_control name="S"> joint elbow: not a <joint> of '
                   'the URDF (revolute/continuous joints: j1)')


def test_joint_not_revolute():
    msg = refused(urdf(system(joint()), joint_type='prismatic'))
    assert msg.startswith('robot_description: <ros2_control name="S"> joint j1: URDF type '
                          "'prismatic' refused")


def test_joint_without_gear_data():
    msg = refused(urdf(system(joint(params=''))))
    assert msg.startswith('robot_description: <ros2_control name="S"> joint j1: has no gear '
                          'data: add <param name="preset"> (one of article_nominal,')
    assert 'csf_32_100' in msg and '<param name="swg_preset"> to <hardware>' in msg


def test_unknown_preset_lists_the_known_ones():
    msg = refused(urdf(system(joint(params='<param name="preset">csf_99</param>'))))
    assert msg.startswith('robot_description: <ros2_control name="S"> joint j1: <param '
                          "name=\"preset\">: unknown preset 'csf_99'; known: article_nominal")
    assert msg.endswith('csf_14_100, csf_25_100, csf_32_100')


def test_unknown_param_gets_did_you_mean():
    params = '<param name="preset">csf_25_100</param><param name="gear.stifness">1</param>'
    msg = refused(urdf(system(joint(params=params))))
    assert msg.startswith('robot_description: <ros2_control name="S"> joint j1: gear.stifness '
                          'refused: unknown gear or drive parameter')
    assert 'did you mean gear.stiffness' in msg


def test_refused_param_value_names_range():
    params = '<param name="preset">csf_25_100</param><param name="gear.backlash">0.5</param>'
    msg = refused(urdf(system(joint(params=params))))
    assert 'joint j1: gear.backlash = 0.5 refused: is out of range, allowed [0, 0.1] rad' in msg


def test_param_that_is_not_a_number():
    params = '<param name="preset">csf_25_100</param><param name="gear.stiffness">stiff</param>'
    msg = refused(urdf(system(joint(params=params))))
    assert msg.endswith('joint j1: <param name="gear.stiffness"> = \'stiff\' refused: not a '
                        'double')


def test_command_interface_the_drive_cannot_serve():
    msg = refused(urdf(system(joint(commands='<command_interface name="acceleration"/>'))))
    assert msg == ('robot_description: <ros2_control name="S"> joint j1: <command_interface '
                   'name="acceleration"> refused: the drive serves position, velocity, effort')


def test_joint_without_command_interface():
    msg = refused(urdf(system(joint(commands=''))))
    assert msg.endswith('joint j1: no <command_interface>: declare one of position, velocity, '
                        'effort')


def test_unknown_state_interface():
    msg = refused(urdf(system(joint(states='<state_interface name="temperature"/>'))))
    assert 'joint j1: <state_interface name="temperature"> refused' in msg


def test_transmission_other_than_simple():
    bad = ROS2_TRANSMISSION.format(n=10).replace('SimpleTransmission', 'DifferentialTransmission')
    msg = refused(urdf(system(joint() + bad)))
    assert msg.startswith('robot_description: <ros2_control name="S"> joint j1: '
                          '<transmission name="t"> of type '
                          "'transmission_interface/DifferentialTransmission'")
    assert 'refused: only transmission_interface/SimpleTransmission' in msg


def test_actuator_side_reduction_refused_as_ros2_control_ignores_it():
    t = ('<transmission name="t"><plugin>transmission_interface/SimpleTransmission</plugin>'
         '<actuator name="m" role="actuator1"><mechanical_reduction>100</mechanical_reduction>'
         '</actuator><joint name="j1" role="joint1"/></transmission>')
    msg = refused(urdf(system(joint() + t)))
    assert 'joint j1: <transmission name="t">: actuator <mechanical_reduction> = 100 refused' \
        in msg


def test_transmissions_that_disagree():
    text = urdf(system(joint() + ROS2_TRANSMISSION.format(n=100)),
                transmissions=ROS1_TRANSMISSION.format(n=80))
    msg = refused(text)
    assert msg.endswith('joint j1: <transmission name="t"> (reduction 100) and <transmission '
                        'name="t1"> (reduction 80) disagree')


def test_joint_repeated_across_tags():
    text = urdf(system(joint(), name='A') + system(joint(), name='B'))
    assert "joint names repeated: ['j1']" in refused(text)


def test_root_is_not_robot():
    assert refused('<sdf version="1.9"/>').startswith('robot_description: root element <sdf>')


# -- what a Jazzy install gets: launch file, controllers, install rules ---------------

def test_arm_launch_file_starts_the_ros2_control_stack_and_sim_node():
    """launch/launch_ros are not installable here; check what a Jazzy install will run."""
    import ast
    text = (ROOT / 'launch' / 'swg_arm.launch.py').read_text()
    tree = ast.parse(text)
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
    for exe in ('ros2_control_node', 'robot_state_publisher', 'sim_node', 'spawner'):
        assert f"executable='{exe}'" in text, exe
    for word in ("'swg_arm.urdf.xacro'", "'controllers.yaml'", "'joint_state_broadcaster'",
                 "'joint_trajectory_controller'", "FindExecutable(name='xacro')"):
        assert word in text, word


def test_controllers_yaml_drives_the_arm_joints_on_the_position_interface():
    import yaml
    cfg = yaml.safe_load((ROOT / 'config' / 'controllers.yaml').read_text())
    cm = cfg['controller_manager']['ros__parameters']
    assert cm['update_rate'] >= 500
    assert cm['joint_state_broadcaster']['type'] == \
        'joint_state_broadcaster/JointStateBroadcaster'
    assert cm['joint_trajectory_controller']['type'] == \
        'joint_trajectory_controller/JointTrajectoryController'
    jtc = cfg['joint_trajectory_controller']['ros__parameters']
    spec = load_robot_description(str(ARM))
    assert tuple(jtc['joints']) == spec.names
    assert jtc['command_interfaces'] == ['position']
    assert all(j.command_interfaces == ('position',) for j in spec.joints)
    assert set(jtc['state_interfaces']) <= set(spec.joints[0].state_interfaces)
    assert set(jtc['constraints']) >= set(spec.names)


def test_urdf_and_xacro_files_are_installed_and_dependencies_declared():
    from catkin_pkg.package import parse_package
    setup = (ROOT / 'setup.py').read_text()
    assert "'/urdf', glob('urdf/*.xacro')" in setup
    assert "glob('config/*.yaml')" in setup  # covers config/controllers.yaml
    deps = {d.name for d in parse_package(str(ROOT / 'package.xml')).exec_depends}
    for key in ('xacro', 'urdfdom_py', 'python3-lxml', 'robot_state_publisher',
                'controller_manager', 'joint_state_broadcaster', 'joint_trajectory_controller',
                'topic_based_ros2_control'):
        assert key in deps, key
