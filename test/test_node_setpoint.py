"""setpoint_node as a real process: waveforms from the core, on the (simulated) node clock."""

import re
import signal
import time

import pytest
from rosgraph_msgs.msg import Clock
from ros_harness import NodeProcess, Probe, stamp_ns
from sensor_msgs.msg import JointState

from swg_actuator.control.parameters import SETPOINT_SCHEMA, setpoint_vector
from swg_actuator.control.signals import signal_value
from swg_actuator.stamps import ns_to_stamp_parts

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
        msg.clock.sec, msg.clock.nanosec = ns_to_stamp_parts(t_ns[0])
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
        vec2 = setpoint_vector(SETPOINT_SCHEMA.validate(dict(SINE, amplitude=0.2)))

        def new_amplitude(entry):
            stamp, _, pos, vel = entry
            return (pos, vel) == signal_value(vec2, stamp * 1e-9)
        # Setpoints published before the change may still be on their way.
        probe.spin_until(lambda: new_amplitude(got[-1]), 10.0, 'the new amplitude')
        n = len(got)
        probe.spin_until(lambda: len(got) >= n + 20, 10.0, 'setpoints after the change')
        assert all(new_amplitude(e) for e in got[n:])
    finally:
        probe.node.destroy_timer(timer)
        node.stop()


def test_under_a_1khz_sim_clock_every_period_gets_its_setpoint(probe, tmp_path):
    """/clock in 1 ms steps at about 1 kHz: one setpoint per simulated ms, none lost.

    A node-clock timer through the executor published about 174 per simulated second
    under sim_node's 1 kHz /clock; the setpoint thread follows /clock itself.
    """
    got = probe.collect(JointState, '/fast/setpoint', lambda m: stamp_ns(m.header.stamp))
    clock = probe.node.create_publisher(Clock, '/clock', 1000)
    node = NodeProcess('setpoint_node', ['-r', '__ns:=/fast', '-p', 'use_sim_time:=true'],
                       log_dir=tmp_path)
    try:
        probe.spin_until(lambda: probe.node.count_subscribers('/clock') >= 1
                         and probe.node.count_publishers('/fast/setpoint') >= 1, 30.0,
                         'setpoint_node on /clock')
        probe.spin_for(0.5)    # discovery both ways before the ticks
        start = 5_000_000_000
        t0 = time.monotonic()
        for k in range(2001):
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = ns_to_stamp_parts(start + k * 1_000_000)
            clock.publish(msg)
            probe.executor.spin_once(timeout_sec=max(0.0, t0 + (k + 1) * 1e-3 - time.monotonic()))
        end = start + 2000 * 1_000_000
        probe.spin_until(lambda: got and got[-1] >= end, 20.0, 'the setpoint of the last tick')
    finally:
        node.stop()
    span = [s for s in got if start <= s <= end]
    assert span == list(range(span[0], end + 1, 1_000_000))   # every ms, in order, no gap
    assert span[0] <= start + 50_000_000


def test_sigint_waits_until_a_stalled_recorder_has_the_last_setpoints(probe, tmp_path):
    """At SIGINT setpoint_node stays until its reliable readers acknowledged the tail.

    A writer that leaves takes with it what a reader has not received yet: a demo's
    bag lacked setpoint's last 2.7 s while sim_node's states, which waited, were
    whole.  Here the recorder (analyzer_node) is stopped (SIGSTOP) across the SIGINT:
    setpoint_node must still run when it resumes, and the bag must end with the last
    setpoint published.  Before the fix setpoint_node exited at once.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    bag = tmp_path / 'bag'
    rec = NodeProcess('analyzer_node', ['-r', '__ns:=/tail', '-p', f'bag_path:={bag}',
                                        '-p', 'topics:=[setpoint]'], log_dir=tmp_path)
    sp = NodeProcess('setpoint_node', ['-r', '__ns:=/tail'], log_dir=tmp_path)
    recorded = probe.collect(DiagnosticArray, '/diagnostics', lambda m: [
        int(v.value) for st in m.status if st.name == 'analyzer_node: recorder'
        for v in st.values if v.key == 'recorded /tail/setpoint'])
    try:
        probe.spin_until(lambda: any(r and r[0] > 100 for r in recorded), 60.0,
                         'setpoints in the bag')
        rec.proc.send_signal(signal.SIGSTOP)
        time.sleep(0.3)
        sp.proc.send_signal(signal.SIGINT)
        time.sleep(1.0)
        waited = sp.alive()
        rec.proc.send_signal(signal.SIGCONT)
        assert sp.stop(timeout=10.0) == 0, sp.log()
    finally:
        rec.proc.send_signal(signal.SIGCONT)
        sp.stop()
        rec.stop(timeout=20.0)
    assert waited, f'setpoint_node left before its reader acknowledged:\n{sp.log()}'
    m = re.search(r'published (\d+) setpoints, the last stamped (\d+)\.(\d{9})$', sp.log(),
                  re.MULTILINE)
    assert m, sp.log()
    last_ns = int(m.group(2)) * 10**9 + int(m.group(3))
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/tail/setpoint']
        stamps = [typestore.deserialize_cdr(raw, c.msgtype).header.stamp
                  for c, _, raw in reader.messages(connections=conns)]
    assert max(s.sec * 10**9 + s.nanosec for s in stamps) == last_ns, rec.log()
