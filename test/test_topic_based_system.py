"""The ros2_control emulation (test/topic_based_system.py) against its sources' rules.

TopicBasedSystem: defaults, the skip rule of write() (position states vs position
commands, Σ|·| ≤ threshold), name matching in read(), the layout write() sends.
JointTrajectoryStreamer: JTC's splines (linear for positions only, cubic with
velocities) against closed forms.  Last, one round trip over DDS with the loop.
"""

import math

import pytest
from ros_harness import DOMAIN_ID, Probe
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from sensor_msgs.msg import JointState
from topic_based_system import (COMMAND_QOS, ControllerManagerLoop, DEFAULT_COMMANDS_TOPIC,
                                DEFAULT_STATES_TOPIC, DEFAULT_THRESHOLD, hardware_info,
                                HardwareInfo, interpolate_between_points, JointInfo,
                                JointTrajectoryStreamer, STATE_QOS, TopicBasedSystem,
                                TrajectoryPoint)

ALL_STATES = ('position', 'velocity', 'effort')


def _info(*joints, **params):
    return HardwareInfo('sys', [JointInfo(n, c, ALL_STATES) for n, c in joints],
                        {k: str(v) for k, v in params.items()})


def _state(names, position, velocity=(), effort=()):
    return JointState(name=list(names), position=list(position), velocity=list(velocity),
                      effort=list(effort))


# -- defaults ------------------------------------------------------------------------------
def test_defaults_are_the_plugins():
    hw = TopicBasedSystem(_info(('j1', ['position'])))
    assert hw.commands_topic == DEFAULT_COMMANDS_TOPIC == '/robot_joint_commands'
    assert hw.states_topic == DEFAULT_STATES_TOPIC == '/robot_joint_states'
    assert hw.threshold == DEFAULT_THRESHOLD == 1e-5
    assert (COMMAND_QOS.depth, COMMAND_QOS.reliability, COMMAND_QOS.durability,
            COMMAND_QOS.history) == (1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE,
                                     HistoryPolicy.KEEP_LAST)
    assert (STATE_QOS.depth, STATE_QOS.reliability, STATE_QOS.durability) == (
        5, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)


def test_hardware_params_from_urdf_override_defaults(tmp_path):
    urdf = tmp_path / 'r.urdf'
    urdf.write_text(
        '<robot name="r"><link name="a"/><ros2_control name="S" type="system"><hardware>'
        '<plugin>topic_based_ros2_control/TopicBasedSystem</plugin>'
        '<param name="joint_commands_topic">/c</param>'
        '<param name="joint_states_topic">/s</param>'
        '<param name="trigger_joint_command_threshold">-1</param></hardware>'
        '<joint name="j1"><command_interface name="effort"/>'
        '<state_interface name="position"><param name="initial_value">0.25</param>'
        '</state_interface></joint></ros2_control></robot>')
    info = hardware_info(str(urdf))
    hw = TopicBasedSystem(info)
    assert (hw.commands_topic, hw.states_topic, hw.threshold) == ('/c', '/s', -1.0)
    assert info.joints[0].command_interfaces == ('effort',)
    # initial_value sets the state and the command of that interface
    assert hw.state(0, 'position') == 0.25 and hw.joint_commands[0][0] == 0.25


def test_test_robots_use_the_plugin_defaults():
    info = hardware_info('test/data/arm6.urdf')
    assert info.plugin == 'topic_based_ros2_control/TopicBasedSystem'
    assert info.hardware_parameters == {}
    assert info.joint_names == [f'joint{k}' for k in range(1, 7)]
    assert all(j.command_interfaces == ('position',) for j in info.joints)


# -- write(): the skip rule ------------------------------------------------------------------
def test_effort_only_joint_at_rest_never_publishes_with_the_default_threshold():
    hw = TopicBasedSystem(_info(('j1', ['effort'])))
    hw.on_joint_state(_state(['j1'], [0.0], [0.0], [0.3]))
    hw.read()
    for effort in (0.0, 1.0, -50.0):
        hw.set_command(0, 'effort', effort)
        assert hw.write() is None
    assert hw.published == 0 and hw.skipped == 3


def test_threshold_minus_one_always_sends():
    hw = TopicBasedSystem(_info(('j1', ['effort']), trigger_joint_command_threshold=-1))
    hw.set_command(0, 'effort', 2.0)
    msg = hw.write()
    assert msg is not None and list(msg.effort) == [2.0]
    assert hw.write() is not None     # unchanged command: sent again


def test_skip_rule_sums_position_differences_over_joints():
    hw = TopicBasedSystem(_info(('a', ['position']), ('b', ['position'])))
    hw.on_joint_state(_state(['a', 'b'], [1.0, -2.0]))
    hw.read()
    hw.set_command(0, 'position', 1.0 + 0.4e-5)
    hw.set_command(1, 'position', -2.0 - 0.4e-5)
    assert math.isclose(hw.position_difference(), 0.8e-5, rel_tol=1e-6)
    assert hw.write() is None
    hw.set_command(1, 'position', -2.0 - 0.7e-5)      # 1.1e-5 in total
    assert hw.write() is not None


def test_skip_rule_is_less_or_equal():
    hw = TopicBasedSystem(_info(('a', ['position'])))
    hw.set_command(0, 'position', 1e-5)               # |0 − 1e-5| = threshold exactly
    assert hw.position_difference() == hw.threshold
    assert hw.write() is None


def test_skip_rule_compares_states_not_the_last_sent_command():
    hw = TopicBasedSystem(_info(('a', ['position'])))
    hw.set_command(0, 'position', 0.5)
    assert hw.write() is not None
    # Same command again, the joint has not moved: sent again (the older revision
    # compared with the last sent command and would skip here).
    assert hw.write() is not None
    hw.on_joint_state(_state(['a'], [0.5]))
    hw.read()
    assert hw.write() is None                         # arrived: skip


# -- read(): name matching ---------------------------------------------------------------------
def test_read_matches_names_in_any_order_and_ignores_unknown():
    hw = TopicBasedSystem(_info(('a', ['position']), ('b', ['position']), ('c', ['position'])))
    hw.on_joint_state(_state(['c', 'x', 'a'], [3.0, 99.0, 1.0], [0.3, 9.9, 0.1],
                             [30.0, 99.0, 10.0]))
    hw.read()
    assert [hw.state(j, 'position') for j in range(3)] == [1.0, 0.0, 3.0]
    assert [hw.state(j, 'velocity') for j in range(3)] == [0.1, 0.0, 0.3]
    assert [hw.state(j, 'effort') for j in range(3)] == [10.0, 0.0, 30.0]
    # a subset without velocity/effort arrays updates positions only
    hw.on_joint_state(_state(['b'], [2.0]))
    hw.read()
    assert [hw.state(j, 'position') for j in range(3)] == [1.0, 2.0, 3.0]
    assert [hw.state(j, 'velocity') for j in range(3)] == [0.1, 0.0, 0.3]


def test_read_uses_only_the_latest_message():
    hw = TopicBasedSystem(_info(('a', ['position']), ('b', ['position'])))
    hw.on_joint_state(_state(['a'], [1.0]))
    hw.on_joint_state(_state(['b'], [2.0]))
    hw.read()
    assert [hw.state(0, 'position'), hw.state(1, 'position')] == [0.0, 2.0]


# -- write(): the layout ---------------------------------------------------------------------
def test_message_carries_every_joint_in_tag_order_declared_interfaces_only():
    hw = TopicBasedSystem(_info(('a', ['position']), ('b', ['position']),
                                trigger_joint_command_threshold=-1))
    hw.set_command(0, 'position', 0.1)
    hw.set_command(1, 'position', 0.2)
    hw.set_command(1, 'effort', 5.0)                  # not declared: not sent
    msg = hw.write()
    assert list(msg.name) == ['a', 'b']
    assert list(msg.position) == [0.1, 0.2]
    assert list(msg.velocity) == [] and list(msg.effort) == []


def test_mixed_interfaces_give_arrays_shorter_than_name():
    hw = TopicBasedSystem(_info(('a', ['position']), ('b', ['effort']), ('c', ['position']),
                                trigger_joint_command_threshold=-1))
    hw.set_command(0, 'position', 0.1)
    hw.set_command(1, 'effort', 4.0)
    hw.set_command(2, 'position', 0.3)
    msg = hw.write()
    assert list(msg.name) == ['a', 'b', 'c']
    assert list(msg.position) == [0.1, 0.3]           # not aligned with name
    assert list(msg.effort) == [4.0]


# -- joint_trajectory_controller's spline ----------------------------------------------------
S = 1_000_000_000


def test_linear_between_position_only_points():
    a, b = TrajectoryPoint(0, [0.0, 1.0]), TrajectoryPoint(2 * S, [1.0, -1.0])
    out = interpolate_between_points(0, a, 2 * S, b, S // 2)
    assert out.positions == pytest.approx([0.25, 0.5])
    assert out.velocities == pytest.approx([0.5, -1.0])


def test_cubic_with_velocities_is_the_rest_to_rest_cubic():
    a, b = TrajectoryPoint(0, [0.0], [0.0]), TrajectoryPoint(2 * S, [0.4], [0.0])
    for frac in (0.0, 0.25, 0.5, 0.9, 1.0):
        out = interpolate_between_points(0, a, 2 * S, b, int(frac * 2 * S))
        s = frac
        assert out.positions[0] == pytest.approx(0.4 * (3 * s * s - 2 * s ** 3), abs=1e-15)
        assert out.velocities[0] == pytest.approx(0.4 * (6 * s - 6 * s * s) / 2.0, abs=1e-15)


def test_sample_outside_segment_is_clamped_and_linear():
    a, b = TrajectoryPoint(0, [0.0], [0.0]), TrajectoryPoint(S, [1.0], [0.0])
    assert interpolate_between_points(0, a, S, b, 3 * S).positions == [1.0]
    assert interpolate_between_points(0, a, S, b, -S).positions == [0.0]


def _streamer(n=2, rate=100):
    hw = TopicBasedSystem(_info(*[(f'j{k}', ['position']) for k in range(n)],
                                trigger_joint_command_threshold=-1))
    return hw, JointTrajectoryStreamer(hw)


def test_streamer_starts_a_zero_stamped_trajectory_at_its_first_update():
    hw, jtc = _streamer()
    hw.on_joint_state(_state(['j0', 'j1'], [0.0, 0.0], [0.0, 0.0]))
    hw.read()
    goal = [TrajectoryPoint(0, [0.0, 0.0], [0.0, 0.0]),
            TrajectoryPoint(2 * S, [0.4, -0.2], [0.0, 0.0])]
    jtc.set_trajectory(goal)
    t0 = 5 * S
    jtc.update(t0, S // 100)
    assert hw.joint_commands[0][:2] == [0.0, 0.0]
    jtc.update(t0 + S, S // 100)                      # half way: the cubic's midpoint
    assert hw.joint_commands[0][:2] == pytest.approx([0.2, -0.1])
    jtc.update(t0 + 3 * S, S // 100)                  # past the end: holds the last point
    assert hw.joint_commands[0][:2] == [0.4, -0.2]


def test_streamer_interpolates_from_the_current_state_before_the_first_point():
    hw, jtc = _streamer(1)
    hw.on_joint_state(_state(['j0'], [0.1], [0.0]))
    hw.read()
    jtc.set_trajectory([TrajectoryPoint(S, [0.5])])   # position only: linear from the state
    jtc.update(10 * S, 0)
    assert hw.joint_commands[0][0] == pytest.approx(0.1)
    jtc.update(10 * S + S // 2, 0)
    assert hw.joint_commands[0][0] == pytest.approx(0.3)


def test_sample_ahead_shifts_the_command_by_one_period():
    hw, jtc = _streamer(1)
    hw_b, jtc_b = _streamer(1)
    jtc_b.sample_ahead = True
    goal = [TrajectoryPoint(0, [0.0]), TrajectoryPoint(S, [1.0])]
    jtc.set_trajectory(goal, stamp_ns=S)
    jtc_b.set_trajectory(goal, stamp_ns=S)
    jtc.update(S + 20_000_000, 10_000_000)
    jtc_b.update(S + 10_000_000, 10_000_000)
    assert hw.joint_commands[0][0] == pytest.approx(hw_b.joint_commands[0][0]) == \
        pytest.approx(0.02)


# -- over DDS -----------------------------------------------------------------------------------
def test_loop_round_trip_over_dds():
    """A probe plays the robot: states in on /robot_joint_states, commands out."""
    probe = Probe('tbs_probe')
    try:
        commands = probe.collect(JointState, DEFAULT_COMMANDS_TOPIC)
        pub = probe.node.create_publisher(JointState, DEFAULT_STATES_TOPIC, 10)
        hw = TopicBasedSystem(_info(('j0', ['position']), ('j1', ['position'])))
        jtc = JointTrajectoryStreamer(hw)
        jtc.set_trajectory([TrajectoryPoint(0, [0.0, 0.0], [0.0, 0.0]),
                            TrajectoryPoint(S // 2, [0.1, -0.1], [0.0, 0.0])])
        cm = ControllerManagerLoop(hw, jtc, 200, domain_id=DOMAIN_ID)
        try:
            probe.spin_until(lambda: pub.get_subscription_count() > 0, 20.0, 'the plugin')
            state = _state(['j1', 'j0'], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
            pub.publish(state)
            cm.start()
            probe.spin_until(lambda: commands and commands[-1].position[0] == 0.1, 20.0,
                             'commands reaching the goal')
            # The robot "arrives": once the state equals the command, writes stop.
            skipped = hw.skipped
            pub.publish(_state(['j0', 'j1'], [0.1, -0.1]))
            probe.spin_until(lambda: hw.skipped > skipped + 10, 10.0, 'skipped writes')
            sent = len(cm.sent)
            probe.spin_until(lambda: hw.skipped > skipped + 20, 10.0, 'skipped writes')
            assert len(cm.sent) == sent
            assert cm.error is None
        finally:
            cm.stop()
        assert all(list(m.name) == ['j0', 'j1'] and len(m.position) == 2 for m in commands)
        assert list(commands[-1].position) == pytest.approx([0.1, -0.1])
        pos = [m.position[0] for m in commands]
        assert all(b >= a for a, b in zip(pos, pos[1:]))
        # QoS(1) may overwrite an unacknowledged sample: most, not all, arrive.
        assert len(cm.sent) >= 50 and len(commands) >= len(cm.sent) // 2
    finally:
        probe.close()
