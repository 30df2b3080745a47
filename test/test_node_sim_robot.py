"""sim_node's robot mode as a real process: a URDF's joints, commands by name, live physics."""

from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import finite, NodeProcess, Probe, stamp_ns
from sensor_msgs.msg import JointState

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / 'urdf' / 'swg_arm.urdf.xacro'
STATES = '/swg_arm/joint_states'
COMMANDS = '/swg_arm/joint_commands'
NAMES = tuple(f'joint_{k}' for k in range(1, 7))
VOLATILE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_sim_robot_probe')
    yield p
    p.close()


@pytest.fixture(scope='module')
def sim(probe, tmp_path_factory):
    node = NodeProcess('sim_node', ['-p', f'robot_description:={ARM}'],
                       log_dir=tmp_path_factory.mktemp('sim_robot'))
    try:
        probe.wait_publishers(STATES)
        yield node
    finally:
        node.stop()


def _collect(probe, topic):
    return probe.collect(JointState, topic, lambda m: (
        stamp_ns(m.header.stamp), tuple(m.name), tuple(m.position), tuple(m.velocity),
        tuple(m.effort), time.time_ns()), qos=VOLATILE)


def test_states_carry_the_urdf_joints_and_are_volatile(probe, sim):
    states = _collect(probe, STATES)
    probe.spin_until(lambda: len(states) > 0, 10.0, 'first joint state')
    stamp, names, pos, vel, eff, received = states[0]
    assert names == NAMES
    assert len(pos) == len(vel) == len(eff) == 6 and finite(pos + vel + eff)
    # Volatile: the first sample a late subscriber gets is the current one, not
    # seconds of history (what `ros2 topic echo --once` shows).
    assert abs(received - stamp) < 0.5e9, (received - stamp) * 1e-9


def test_commands_by_name_in_any_order_for_a_subset(probe, sim):
    states = _collect(probe, STATES)
    motors = _collect(probe, '/motor_states')
    pub = probe.node.create_publisher(JointState, COMMANDS, VOLATILE)
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, 'sim_node subscribed')
    targets = {'joint_3': 0.02, 'joint_1': -0.01}

    def send():
        pub.publish(JointState(name=list(targets), position=list(targets.values())))
    timer = probe.node.create_timer(0.01, send)
    try:
        probe.spin_until(lambda: states and all(
            abs(states[-1][2][NAMES.index(n)] - x) < 2e-3 for n, x in targets.items()),
            15.0, 'joints 3 and 1 at their targets')
    finally:
        probe.node.destroy_timer(timer)
    last = states[-1]
    for k, name in enumerate(NAMES):
        if name not in targets:
            assert abs(last[2][k]) < 1e-6, (name, last[2][k])   # held at rest
    probe.spin_until(lambda: len(motors) > 0, 5.0, 'motor states')
    assert motors[-1][1] == NAMES
    assert abs(motors[-1][2][0]) > 10 * abs(states[-1][2][0])   # θ_m = i·θ_o, |i| > 10


def test_unknown_joints_are_counted_in_diagnostics(probe, sim):
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    pub = probe.node.create_publisher(JointState, COMMANDS, VOLATILE)
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, 'sim_node subscribed')

    def unknown_reported():
        for arr in diags:
            for st in arr.status:
                if st.name == 'sim_node: command' and 'no_such_joint' in st.message:
                    values = {kv.key: kv.value for kv in st.values}
                    return int(values['unknown_joints']) >= 1
        return False
    timer = probe.node.create_timer(
        0.05, lambda: pub.publish(JointState(name=['no_such_joint'], position=[1.0])))
    try:
        probe.spin_until(unknown_reported, 10.0, 'unknown joint in /diagnostics')
    finally:
        probe.node.destroy_timer(timer)
    assert sim.alive()


def test_per_joint_parameters_live_and_refused_with_the_joint_named(probe, sim):
    client = probe.params('sim_node')
    ok, = probe.set_params(client, **{'joint_2.gear.mesh_damping': 12.0})
    assert ok.successful, ok.reason
    assert probe.get_params(client, ['joint_2.gear.mesh_damping']) == [12.0]
    bad, = probe.set_params(client, **{'joint_4.gear.limit_torque_t2': 1e-3})
    assert not bad.successful
    assert 'joint joint_4' in bad.reason and 'gear.limit_torque_t2' in bad.reason
    assert sim.alive()


def test_bad_robot_description_exits_2_with_one_line(tmp_path):
    bad = tmp_path / 'no_control.urdf'
    bad.write_text('<robot name="r"><link name="a"/></robot>')
    node = NodeProcess('sim_node', ['-p', f'robot_description:={bad}'], log_dir=tmp_path)
    node.proc.wait(60.0)
    code = node.stop()
    log = node.log()
    assert code == 2, log
    assert 'Traceback' not in log
    assert 'no_control.urdf' in log and 'ros2_control' in log
