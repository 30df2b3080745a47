"""controller_node as a real process: one command per state, the core law, live gains."""

import numpy as np
import pytest
from ros_harness import NodeProcess, Probe, stamp_ns
from sensor_msgs.msg import JointState

from swg_actuator.control import law
from swg_actuator.control.parameters import CONTROLLER_SCHEMA, gains_vector


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_controller_probe')
    yield p
    p.close()


@pytest.fixture(scope='module')
def controller(probe, tmp_path_factory):
    node = NodeProcess('controller_node', [], log_dir=tmp_path_factory.mktemp('ctrl'))
    try:
        probe.spin_until(lambda: probe.node.count_subscribers('/joint_states') >= 1, 20.0,
                         'controller_node subscription')
        yield node
    finally:
        node.stop()


def _state(stamp, theta_m, omega_m, theta_o, omega_o):
    m = JointState(name=['input_joint', 'output_joint'], position=[theta_m, theta_o],
                   velocity=[omega_m, omega_o], effort=[0.0, 0.0])
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    return m


def test_each_state_answered_once_with_the_core_law(probe, controller):
    commands = probe.collect(JointState, '/joint_commands', lambda m: (
        stamp_ns(m.header.stamp), tuple(m.name), m.effort[0]))
    pub = probe.node.create_publisher(JointState, '/joint_states', 10)
    probe.spin_until(lambda: probe.node.count_publishers('/joint_commands') >= 1
                     and pub.get_subscription_count() >= 1, 20.0, 'graph')
    # Reference: the same compiled law on the same inputs.  Without a setpoint the
    # controller holds the first feedback angle, so the velocity loop acts alone.
    gains = gains_vector(CONTROLLER_SCHEMA.defaults())
    mem = law.new_controller_state()
    inputs = [(0.8, 2.0, 0.01, 0.02), (0.81, 1.5, 0.0101, 0.018), (0.82, 1.0, 0.0102, 0.01)]
    hold = inputs[0][0] / gains[law.G_RATIO]
    expected = []
    for th_m, w_m, th_o, w_o in inputs:
        fb, fbv = law.feedback(gains, th_m, w_m, th_o, w_o)
        expected.append(law.controller_update(mem, gains, hold, 0.0, fb, fbv, 1e-3))
    stamps = [5_000_000_000 + k * 1_000_000 for k in range(3)]
    for k, (stamp, x) in enumerate(zip(stamps, inputs)):
        pub.publish(_state(stamp, *x))
        probe.spin_until(lambda: len(commands) >= k + 1, 10.0, f'command {k}')
    pub.publish(_state(stamps[2], *inputs[2]))          # the same state again
    probe.spin_until(lambda: len(commands) >= 4, 10.0, 'answer to the repeated state')
    assert [c[0] for c in commands] == stamps + [stamps[2]]
    assert all(c[1] == ('input_joint',) for c in commands)
    got = [c[2] for c in commands]
    assert got[:3] == expected           # bit-identical to the core law
    assert got[3] == got[2]              # repeated state: same answer, law not advanced
    assert np.all(np.abs(got) <= 7.0) and got[0] != 0.0


def test_gains_live_and_refused(probe, controller):
    client = probe.params('controller_node')
    for name, value in (('position.kp', -1.0), ('feedback', 'encoder'),
                        ('velocity.ki', float('nan')), ('gear_ratio', 0.0)):
        (res,) = probe.set_params(client, **{name.replace('.', '__'): value})
        assert not res.successful and res.reason, name
    results = probe.set_params(client, velocity__kp=50.0, feedback='output')
    assert all(r.successful for r in results), [r.reason for r in results]
    assert probe.get_params(client, ['velocity.kp', 'feedback']) == [50.0, 'output']
    assert controller.alive()


def test_bad_states_are_not_answered(probe, controller):
    commands = probe.collect(JointState, '/joint_commands', lambda m: stamp_ns(m.header.stamp))
    pub = probe.node.create_publisher(JointState, '/joint_states', 10)
    probe.spin_until(lambda: pub.get_subscription_count() >= 1, 20.0, 'graph')
    pub.publish(_state(7_000_000_000, float('nan'), 0.0, 0.0, 0.0))
    pub.publish(_state(7_001_000_000, 0.0, 0.0, 0.0, 0.0))
    probe.spin_until(lambda: 7_001_000_000 in commands, 10.0, 'answer to the good state')
    assert 7_000_000_000 not in commands
