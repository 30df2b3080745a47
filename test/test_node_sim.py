"""sim_node as a real process: rate, parameters, inputs, reset, params file, clocks."""

import os
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import pytest
from rcl_interfaces.msg import ParameterType
from rosgraph_msgs.msg import Clock
from ros_harness import finite, level_of, NodeProcess, Probe, stamp_ns
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from swg_actuator.model.parameters import ARCMIN
from swg_actuator.stamps import ns_to_stamp_parts


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_sim_probe')
    yield p
    p.close()


@pytest.fixture(scope='module')
def sim(probe, tmp_path_factory):
    node = NodeProcess('sim_node', ['-p', 'command_timeout:=0.1'],
                       log_dir=tmp_path_factory.mktemp('sim'))
    try:
        probe.wait_publishers('/joint_states')
        yield node
    finally:
        node.stop()


def _states(probe):
    return probe.collect(JointState, '/joint_states', lambda m: (
        stamp_ns(m.header.stamp), tuple(m.name), tuple(m.position), tuple(m.velocity),
        tuple(m.effort)))


def test_joint_states_at_rate_with_both_joints(probe, sim):
    states = _states(probe)
    probe.spin_until(lambda: len(states) > 0, 10.0, 'first joint_states')
    # Rate from the stamps over a 2 s span, read once the probe has caught up: the
    # probe may lag (it shares two cores), but reliable delivery keeps every state.
    a = states[0][0] + 200_000_000
    b = a + 2_000_000_000
    probe.spin_until(lambda: states[-1][0] >= b, 15.0, '2 s of joint_states')
    got = [s for s in states if a <= s[0] < b]
    # Loose floor (70 % of 1 kHz): the machine is shared with the other tests.
    assert len(got) >= 0.7 * 2000, f'only {len(got)} joint_states in 2 s'
    for _, names, pos, vel, eff in got:
        assert names == ('input_joint', 'output_joint')
        assert len(pos) == len(vel) == len(eff) == 2
        assert finite(pos + vel + eff)
    # Stamps are the state times t_0 + k/rate: strictly increasing on the 1 ms grid.
    stamps = [s[0] for s in got]
    steps = {b - a for a, b in zip(stamps, stamps[1:])}
    assert all(d > 0 and d % 1_000_000 == 0 for d in steps), sorted(steps)[:5]
    assert sim.alive()


def _threads(pid):
    """Return {tid: (name, policy, priority)} of process ``pid``'s threads."""
    out = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/comm') as f:
                name = f.read().strip()
            out[int(tid)] = (name, os.sched_getscheduler(int(tid)),
                             os.sched_getparam(int(tid)).sched_priority)
        except OSError:
            pass                        # the thread ended meanwhile
    return out


def test_the_fast_dds_event_thread_runs_just_below_the_loops_priority(probe, sim):
    # A dead reader's removal, done by that thread under the writers' locks, stalled
    # the SCHED_FIFO loop while the thread sat preempted at normal priority.
    probe.spin_until(lambda: 'below the loop' in sim.log() or 'not permitted' in sim.log(),
                     20.0, "sim_node's scheduling log line")
    if 'not permitted' in sim.log():
        pytest.skip('SCHED_FIFO not permitted here: ' + sim.log())
    threads = _threads(sim.proc.pid)
    events = [t for t in threads.values() if t[0].startswith('dds.ev.')]
    assert events, sorted(t[0] for t in threads.values())
    assert all(t[1:] == (os.SCHED_FIFO, 49) for t in events), events      # one below
    # The loop thread, and no other: the receive threads stay at normal priority.
    fifo = sorted(t[0] for t in threads.values() if t[1] == os.SCHED_FIFO)
    assert fifo == sorted(['python'] + [t[0] for t in events]), threads
    assert ('python', os.SCHED_FIFO, 50) in threads.values()                 # the loop
    assert 'dds.ev.0 at SCHED_FIFO 49, one below the loop' in sim.log()


def test_live_parameter_changes_are_validated(probe, sim):
    client = probe.params('sim_node')
    before = probe.get_params(client, ['gear.backlash', 'output.inertia',
                                       'gear.stiffness', 'lubricant'])
    refused = {
        'gear.backlash': -1.0 * ARCMIN,       # negative backlash
        'output.inertia': 0.0,                # zero inertia (open lower bound)
        'gear.stiffness': float('nan'),
        'lubricant': 'butter',
    }
    for name, value in refused.items():
        (res,) = probe.set_params(client, **{name.replace('.', '__'): value})
        assert not res.successful, name
        assert res.reason, f'{name}: refused without a reason'
    (res,) = probe.set_params(client, gear__stiffness='stiff')   # wrong type
    assert not res.successful and 'type' in res.reason.lower()
    (res,) = probe.set_params(client, gear__ratio=0.5)           # |i| < 1
    assert not res.successful and 'gear.ratio' in res.reason
    assert probe.get_params(client, ['gear.backlash', 'output.inertia', 'gear.stiffness',
                                     'lubricant']) == before
    (res,) = probe.set_params(client, gear__backlash=20 * ARCMIN)
    assert res.successful, res.reason
    assert probe.get_params(client, ['gear.backlash']) == [pytest.approx(20 * ARCMIN)]
    (res,) = probe.set_params(client, gear__backlash=8 * ARCMIN)
    assert res.successful
    states = _states(probe)
    probe.spin_until(lambda: len(states) > 10, 5.0, 'joint_states after refused sets')
    assert sim.alive()


def test_descriptors_carry_unit_and_range(probe, sim):
    client = probe.params('sim_node')
    d_backlash, d_torque, d_lub = probe.call(client.describe_parameters(
        ['gear.backlash', 'motor.torque_limit', 'lubricant'])).descriptors
    assert d_backlash.type == ParameterType.PARAMETER_DOUBLE
    assert 'Unit: rad' in d_backlash.description
    r = d_backlash.floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 0.1)
    assert not d_torque.floating_point_range       # (0, 1e4]: not a closed ROS range
    assert '(0, 10000]' in d_torque.description
    assert 'grease_a' in d_lub.additional_constraints


def test_bad_commands_are_rejected_and_counted(probe, sim):
    pub = probe.node.create_publisher(JointState, '/joint_commands', 10)
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    probe.spin_until(lambda: probe.node.count_subscribers('/joint_commands') >= 1, 10.0,
                     'sim_node subscription')
    for bad in (float('nan'), float('inf'), -1.0e9):
        pub.publish(JointState(name=['input_joint'], effort=[bad]))
    pub.publish(JointState(name=['other_joint'], effort=[1.0]))   # not ours
    # Undecodable bytes (sim_node parses commands itself): a CDR header and a
    # body that ends inside the name sequence.
    pub.publish(b'\x00\x01\x00\x00' + bytes(8) + b'\x01\x00\x00\x00\x00\x00\x00\x00'
                + b'\xff\xff\xff\x7f')

    def rejected():
        for arr in diags:
            for st in arr.status:
                if st.name == 'sim_node: command':
                    kv = {v.key: v.value for v in st.values}
                    if int(kv['rejected_commands']) >= 5:
                        return True
        return False
    probe.spin_until(rejected, 5.0, '5 rejected commands in /diagnostics')
    states = _states(probe)
    probe.spin_until(lambda: len(states) > 5, 5.0, 'joint_states')
    assert all(finite(s[2] + s[3] + s[4]) for s in states)
    assert all(s[4][0] == 0.0 for s in states)   # never integrated: torque stays 0


def test_torque_topics_reach_a_late_subscriber_and_match_the_states(probe, sim):
    """gear_torque, written only while subscribed, starts for a subscriber that comes late.

    Its T_g at each stamp is joint_states' effort of output_joint at the same stamp.
    """
    states = _states(probe)
    gear = probe.collect(WrenchStamped, '/gear_torque', lambda m: (
        stamp_ns(m.header.stamp), m.header.frame_id, m.wrench.torque.z))
    probe.spin_until(lambda: len(gear) >= 200, 15.0, '200 gear_torque messages')
    probe.spin_until(lambda: states and states[-1][0] >= gear[199][0], 10.0,
                     'the joint_states of the same stamps')
    by_stamp = {s[0]: s[4][1] for s in states}
    paired = [(tg, by_stamp[t]) for t, _, tg in gear[:200] if t in by_stamp]
    assert len(paired) >= 190, len(paired)      # the two subscriptions matched apart
    assert all(a == b for a, b in paired)
    assert {f for _, f, _ in gear} == {'output_joint'}
    assert sim.alive()


def test_open_loop_torque_then_reset(probe, sim):
    pub = probe.node.create_publisher(JointState, '/joint_commands', 10)
    states = _states(probe)
    torques = probe.collect(WrenchStamped, '/motor_torque', lambda m: m.wrench.torque.z)
    defl = probe.collect(Vector3Stamped, '/gear_deflection', lambda m: (
        m.vector.x, m.vector.y, m.vector.z))
    timer = probe.node.create_timer(0.005, lambda: pub.publish(
        JointState(name=['input_joint'], effort=[0.5])))
    probe.spin_until(lambda: states and states[-1][2][1] > 1e-3, 10.0,
                     'output moving under 0.5 N·m')
    # Driven forward the teeth reach the positive flank: Δ beyond half the backlash
    # (the lightly damped mesh mode may rattle across the gap meanwhile).  The torque
    # and deflection topics start up to 0.1 s after they matched (SubscriberCheck).
    probe.spin_until(lambda: 0.5 in torques and any(d[2] == 1.0 for d in defl), 10.0,
                     'motor torque 0.5 N·m and the positive flank')
    on_flank = [d for d in defl if d[2] == 1.0]
    assert on_flank and max(d[0] for d in on_flank) > 4 * ARCMIN
    assert all(d[1] > 0.0 for d in on_flank)
    probe.node.destroy_timer(timer)
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    probe.spin_until(lambda: any(st.name == 'sim_node: command' and level_of(st) == 1
                                 for arr in diags for st in arr.status), 30.0,
                     'command timeout after the commands stopped')
    assert states[-1][2][1] > 1e-3
    client = probe.node.create_client(Trigger, '/sim_node/reset')
    probe.spin_until(client.service_is_ready, 10.0, 'reset service')
    n = len(states)
    res = probe.call(client.call_async(Trigger.Request()))
    assert res.success, res.message
    # Back at the initial state, and with no command (timed out) it stays there exactly.
    # New entries only (spin_until_found): rescanning the 1 kHz list after each callback
    # fell behind at load 4-5, where a clean-clone run timed out after 5 s.
    probe.spin_until_found(states, lambda s: s[2] == (0.0, 0.0) and s[3] == (0.0, 0.0),
                           30.0, 'the initial state after reset', start=n)
    assert sim.alive()


def test_command_timeout_warns(probe, sim):
    diags = probe.collect(DiagnosticArray, '/diagnostics')

    def warned():
        return any(st.name == 'sim_node: command' and level_of(st) == 1
                   and 'torque 0' in st.message for arr in diags for st in arr.status)
    # 30 s: the WARN comes 0.1 s after the start; at load 4-5 a clean-clone run waited 5 s.
    probe.spin_until(warned, 30.0, 'command WARN without commands')


def test_params_file_with_nested_yaml(probe, sim, tmp_path):
    # Stop the module's sim_node: the file addresses the node name `sim_node`.
    sim.stop()
    probe.spin_until(lambda: probe.node.count_publishers('/joint_states') == 0, 10.0,
                     'the first sim_node to leave the graph')
    path = tmp_path / 'preset.yaml'
    # The generated layout: nested dicts for dotted names; integers where
    # a double is meant must be accepted too.
    path.write_text('sim_node:\n  ros__parameters:\n    gear:\n      ratio: 100\n'
                    '      backlash: 0.001\n    output:\n      inertia: 0.5\n'
                    '    temperature: -40.0\n    lubricant: grease_b\n')
    node = NodeProcess('sim_node', ['--params-file', str(path)], log_dir=tmp_path)
    try:
        client = probe.params('sim_node')
        got = probe.get_params(client, ['gear.ratio', 'gear.backlash', 'output.inertia',
                                        'temperature', 'lubricant'])
        assert got == [100.0, 0.001, 0.5, -40.0, 'grease_b']
    finally:
        node.stop()


def test_bad_params_file_stops_with_reason(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('sim_node:\n  ros__parameters:\n    output:\n      inertia: -1.0\n')
    node = NodeProcess('sim_node', ['--params-file', str(path)], log_dir=tmp_path)
    node.proc.wait(30.0)
    assert node.proc.returncode == 2
    assert 'output.inertia' in node.log()
    node.stop()


def test_lockstep_needs_sim_clock(tmp_path):
    node = NodeProcess('sim_node', ['-p', 'lockstep:=true'], log_dir=tmp_path)
    node.proc.wait(30.0)
    assert node.proc.returncode == 2 and 'clock_mode sim' in node.log()
    node.stop()


def test_sim_clock_runs_at_time_scale(probe, tmp_path):
    probe.drop_subscriptions()      # earlier tests' 1 kHz subscriptions would load the probe
    clocks = probe.collect(Clock, '/clock', lambda m: stamp_ns(m.clock))
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    node = NodeProcess('sim_node', ['-p', 'clock_mode:=sim', '-p', 'time_scale:=2.0',
                                    '-p', 'diagnostics_rate:=4.0'], log_dir=tmp_path)

    def factors():
        return [float(v.value) for a in diags for st in a.status
                if st.name == 'sim_node: loop' for v in st.values
                if v.key == 'real_time_factor']
    try:
        probe.spin_until(lambda: len(factors()) >= 6, 30.0, 'sim_node loop diagnostics')
        # sim_node's own measure (simulated s per steady s over each window), after
        # the start-up window: twice real time.
        assert all(1.8 <= f <= 2.2 for f in factors()[2:]), factors()
        assert clocks and clocks == sorted(clocks)      # /clock never goes back
    finally:
        node.stop()
        probe.drop_subscriptions()


def test_use_sim_time_follows_external_clock(probe, tmp_path):
    probe.drop_subscriptions()
    states = probe.collect(JointState, '/joint_states', lambda m: stamp_ns(m.header.stamp))
    pub = probe.node.create_publisher(Clock, '/clock', 10)
    node = NodeProcess('sim_node', ['-p', 'use_sim_time:=true'], log_dir=tmp_path)
    t_ns = [50_000_000_000]

    def tick():
        t_ns[0] += 1_000_000
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = ns_to_stamp_parts(t_ns[0])
        pub.publish(msg)
    timer = probe.node.create_timer(0.004, tick)     # simulated time at 1/4 speed
    try:
        probe.spin_until(lambda: len(states) > 50, 30.0, 'joint_states on /clock')
        # State times come from the external clock, not the wall clock.
        assert all(50e9 <= s <= t_ns[0] + 1e6 for s in states[5:])
        assert states[-1] - states[5] > 0
    finally:
        probe.node.destroy_timer(timer)
        node.stop()
        probe.drop_subscriptions()


def test_stalls_resynchronise_the_stamps_to_the_clock(probe, tmp_path):
    """After a stall longer than max_catch_up the states are stamped when published.

    The process is stopped (SIGSTOP) five times for 0.3 s.  Each stall is a slip:
    sim_node moves its time base instead of integrating 300 steps at once.  The
    stamps must follow: the DDS source timestamp (publication instant) minus the
    header stamp stays well under a period.  Shifting t_0 by whole periods left
    each slip's fraction of a period in the stamps (0–1 ms, summing over slips).
    """
    node = NodeProcess('sim_node', ['-r', '__ns:=/stall'], log_dir=tmp_path)
    states = probe.collect(JointState, '/stall/joint_states', lambda m, info: (
        stamp_ns(m.header.stamp), info['source_timestamp']), with_info=True)
    try:
        probe.spin_until(lambda: len(states) > 500, 20.0, 'joint_states of /stall')
        for _ in range(5):
            node.proc.send_signal(signal.SIGSTOP)
            time.sleep(0.3)
            node.proc.send_signal(signal.SIGCONT)
            # The next stall only once this one is over: 0.1 s of states stamped after it.
            # A fixed 0.4 s can run two stalls into one when the resumed node is not
            # scheduled in time (a loaded clean-clone suite once saw 4 slips for 5).
            resumed_ns = time.time_ns()
            probe.spin_until_found(states, lambda s: s[0] > resumed_ns + 100_000_000, 20.0,
                                   'states after the stall')
        n = len(states)
        probe.spin_until(lambda: len(states) > n + 1000, 10.0, '1 s after the stalls')
    finally:
        node.stop()
    stamps = [s for s, _ in states]
    gaps = sum(1 for a, b in zip(stamps, stamps[1:]) if b - a > 100_000_000)
    assert gaps >= 5, f'{gaps} slips seen, expected one per stall'
    late = sorted((src - st) * 1e-6 for st, src in states[-1000:])
    assert late[len(late) // 2] < 0.6, f'median lateness {late[len(late) // 2]:.3f} ms'


def test_a_slip_warns_for_a_while_then_the_loop_is_ok_again(probe, tmp_path):
    """One stall (a slip) makes ``sim_node: loop`` WARN; it does not stay WARN for ever."""
    # A 0.3 s catch-up bound and a 0.6 s stall: only the stall slips, not a loaded machine.
    node = NodeProcess('sim_node', ['-r', '__ns:=/slip', '-p', 'diagnostics_rate:=10.0',
                                    '-p', 'max_catch_up:=0.3'], log_dir=tmp_path)
    loops = probe.collect(DiagnosticArray, '/diagnostics', lambda m: [
        (level_of(st), st.message, time.monotonic()) for st in m.status
        if st.name == 'sim_node: loop'])
    try:
        probe.wait_publishers('/slip/joint_states')
        probe.spin_until(lambda: any(x for x in loops), 20.0, 'loop diagnostics')
        node.proc.send_signal(signal.SIGSTOP)
        time.sleep(0.6)
        node.proc.send_signal(signal.SIGCONT)
        flat = lambda: [x for arr in loops for x in arr]   # noqa: E731
        probe.spin_until(lambda: any(lv == 1 and 'slip' in msg for lv, msg, _ in flat()),
                         10.0, 'WARN after the slip')
        warned = next(t for lv, msg, t in flat() if lv == 1)
        probe.spin_until(lambda: any(lv == 0 and t > warned for lv, _, t in flat()), 20.0,
                         'OK again after the slip')
        assert any('slips (last' in msg for lv, msg, t in flat() if lv == 0 and t > warned)
    finally:
        node.stop()
