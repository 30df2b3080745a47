"""setpoint_node as a real process: waveforms from the core, on the (simulated) node clock."""

import pytest
from rosgraph_msgs.msg import Clock
from ros_harness import NodeProcess, Probe, stamp_ns
from sensor_msgs.msg import JointState

from swg_actuator.control.parameters import SETPOINT_SCHEMA, setpoint_vector
from swg_actuator.control.signals import signal_value

SINE = {'waveform': 'sine', 'amplitude': 0.1, 'frequency': 2.0, 'start_delay': 0.0}


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_setpoint_probe')
    yield p
    p.close()


def test_setpoint_follows_sim_clock_and_live_parameters(probe, tmp_path):
    got = probe.collect(JointState, '/setpoint', lambda m: (
        stamp_ns(m.header.stamp), tuple(m.name), m.position[0], m.velocity[0]))
    clock = probe.node.create_publisher(Clock, '/clock', 10)
    args = ['-p', 'use_sim_time:=true'] + [a for k, v in SINE.items()
                                           for a in ('-p', f'{k}:={v}')]
    node = NodeProcess('setpoint_node', args, log_dir=tmp_path)
    t_ns = [1_234_000_000]

    def tick():
        t_ns[0] += 1_000_000
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns[0], 1_000_000_000)
        clock.publish(msg)
    timer = probe.node.create_timer(0.002, tick)
    try:
        probe.spin_until(lambda: len(got) >= 20, 30.0, '20 setpoints on sim time')
        vec = setpoint_vector(SETPOINT_SCHEMA.validate(SINE))
        for stamp, names, pos, vel in got[5:]:
            assert names == ('output_joint',)
            # With use_sim_time the waveform time is the ROS time itself.
            ref, ref_vel = signal_value(vec, stamp * 1e-9)
            assert (pos, vel) == (ref, ref_vel)
        client = probe.params('setpoint_node')
        (res,) = probe.set_params(client, waveform='triangle')
        assert not res.successful and 'waveform' in res.reason
        (res,) = probe.set_params(client, amplitude=0.2)
        assert res.successful
        n = len(got)
        probe.spin_until(lambda: len(got) >= n + 20, 10.0, 'setpoints after the change')
        vec2 = setpoint_vector(SETPOINT_SCHEMA.validate(dict(SINE, amplitude=0.2)))
        stamp, _, pos, vel = got[-1]
        assert (pos, vel) == signal_value(vec2, stamp * 1e-9)
    finally:
        probe.node.destroy_timer(timer)
        node.stop()
