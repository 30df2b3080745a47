"""The closed servo loop over DDS (sim_node + controller_node) against the batch core.

Lockstep runs must reproduce :func:`swg_actuator.scenario.simulate` to 1e-9 rad and
be bit-identical under load; real-time runs agree within a looser, stated bound;
the sim goes to zero torque when its controller dies and recovers when one returns.
"""

import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from ros_harness import level_of, NodeProcess, Probe, stamp_ns, unless_frozen
from sensor_msgs.msg import JointState

from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.scenario import Scenario, simulate

#: Lockstep agreement with the batch run (rad); the two execute the same compiled
#: law and kernel on the same inputs, so only float formatting could differ.
LOCKSTEP_TOL = 1e-9
#: Real-time agreement (rad) for a 0.05 rad step: late wake-ups (overruns; about a
#: third of the periods on the shared 2-core test machine) make the sim hold a
#: command one extra period now and then, which a batch run never does.  Measured
#: here: 2.2e-3 to 2.5e-3 rad maximum deviation.
REALTIME_TOL = 6e-3

STEP = {'waveform': 'step', 'amplitude': 0.05, 'start_delay': 0.1}
SINE = {'waveform': 'sine', 'amplitude': 0.05, 'frequency': 2.0, 'start_delay': 0.05}


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_loop_probe')
    yield p
    p.close()


def _state(m):
    return (stamp_ns(m.header.stamp),) + tuple(m.position) + tuple(m.velocity) + \
        tuple(m.effort)


def _setpoint_args(sp):
    return [a for k, v in sp.items() for a in ('-p', f'setpoint.{k}:={v}')]


def _trajectory(states, n):
    """Rows k = 0..n (state k at t_k = k ms), first copy of re-sent states."""
    seen = {}
    for s in states:
        seen.setdefault(s[0], s)
    rows = [seen[k * 1_000_000] for k in range(n + 1)]
    return np.array(rows)[:, 1:]   # θ_m, θ_o, ω_m, ω_o, T_m, T_g


def _lockstep_run(probe, tmp, sp, duration, busy=0):
    n = int(round(duration * 1000))
    states = probe.collect(JointState, '/joint_states', _state)
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(busy)]
    sim = NodeProcess('sim_node', ['-p', 'clock_mode:=sim', '-p', 'lockstep:=true',
                                   '-p', 'time_scale:=0.0', '-p', 'command_timeout:=0.2'],
                      log_dir=tmp)
    ctrl = None
    try:
        # The controller starts only once the probe sees state 0, so the probe
        # holds the whole trajectory (sim_node re-sends the unanswered state).
        probe.spin_until(lambda: states, 30.0, 'state 0 from the lockstep sim')
        ctrl = NodeProcess('controller_node', ['-p', 'use_sim_time:=true', '-p',
                                               'setpoint_source:=internal']
                           + _setpoint_args(sp), log_dir=tmp)
        probe.spin_until(lambda: states[-1][0] >= n * 1_000_000, 60.0,
                         f'{duration} s of lockstep simulation')
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        if ctrl is not None:
            ctrl.stop()
        sim.stop()
        probe.drop_subscriptions()
    return _trajectory(states, n)


def _batch(sp, duration):
    tr = simulate(None, Scenario(duration=duration, dt=1e-3, setpoint=sp))
    return np.column_stack([tr.motor_angle, tr.output_angle, tr.motor_velocity,
                            tr.output_velocity, tr.motor_torque])


@pytest.fixture(scope='module')
def lockstep_sine(probe, tmp_path_factory):
    return _lockstep_run(probe, tmp_path_factory.mktemp('sine'), SINE, 1.0)


def test_lockstep_step_matches_batch(probe, tmp_path):
    live = _lockstep_run(probe, tmp_path, STEP, 0.6)
    ref = _batch(STEP, 0.6)
    assert np.max(np.abs(live[:, :2] - ref[:, :2])) <= LOCKSTEP_TOL
    # Applied torque of step k→k+1 is reported with state k+1.
    assert np.max(np.abs(live[1:, 4] - ref[:-1, 4])) <= 1e-9
    assert ref[-1, 1] > 0.03     # the step really happened


def test_lockstep_sine_matches_batch(lockstep_sine):
    ref = _batch(SINE, 1.0)
    err = np.max(np.abs(lockstep_sine[:, :2] - ref[:, :2]))
    assert err <= LOCKSTEP_TOL, err
    assert np.ptp(ref[:, 1]) > 0.08


def test_lockstep_is_bit_identical_under_load(probe, tmp_path, lockstep_sine):
    loaded = _lockstep_run(probe, tmp_path, SINE, 1.0, busy=2)
    assert np.array_equal(loaded, lockstep_sine)


def _start_realtime(probe, tmp, sp, timeout=0.3):
    sim = NodeProcess('sim_node', ['-p', f'command_timeout:={timeout}'], log_dir=tmp)
    probe.wait_publishers('/joint_states')
    ctrl = NodeProcess('controller_node', ['-p', 'setpoint_source:=internal']
                       + _setpoint_args(sp), log_dir=tmp, name='controller')
    return sim, ctrl


def test_realtime_step_matches_batch_loosely(probe, tmp_path):
    ref = _batch(STEP, 0.8)[:, 1]
    j = int(np.argmax(ref != 0.0))

    def run(run_dir):
        states = probe.collect(JointState, '/joint_states', _state)
        sim, ctrl = _start_realtime(probe, run_dir, STEP)
        try:
            probe.spin_until(lambda: any(s[2] != 0.0 for s in states), 30.0,
                             'the step response')
            first = next(i for i, s in enumerate(states) if s[2] != 0.0)
            probe.spin_until(lambda: len(states) > first + 600, 20.0, '0.6 s of response')
        finally:
            ctrl.stop()
            sim.stop()
            probe.drop_subscriptions()
        live = np.array(states[first:first + 500])[:, 2]
        err = np.max(np.abs(live - ref[j:j + 500]))
        assert err <= REALTIME_TOL, err
        assert abs(live[-1] - ref[j + 499]) <= 2e-3     # same settled value
        assert np.ptp(live) > 0.03

    unless_frozen(run, tmp_path)


def _diag_levels(diags, name):
    return [(stamp_ns(a.header.stamp), level_of(st)) for a in diags for st in a.status
            if st.name == name]


#: The gear's total backlash after the change (rad; the default is 8 arcmin, 0.0023).
NEW_GAP = 0.02


def test_backlash_change_and_controller_loss(probe, tmp_path):
    states = probe.collect(JointState, '/joint_states', _state)
    defl = probe.collect(Vector3Stamped, '/gear_deflection',
                         lambda m: (stamp_ns(m.header.stamp), m.vector.x))
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    sine = dict(SINE, amplitude=0.1)
    # 0.3 s: long enough that a scheduling hiccup of the 2-core machine (seen: ~0.1 s
    # with three 1 kHz Python processes) is not taken for a dead controller.
    timeout = 0.3
    sim, ctrl = _start_realtime(probe, tmp_path, sine, timeout)
    ctrl2 = None
    try:
        probe.spin_until_found(states, lambda s: abs(s[2]) > 0.02, 30.0, 'tracking')
        n = len(defl)
        probe.spin_until(lambda: len(defl) > n + 500, 10.0, '0.5 s of deflection')
        before = np.ptp([d[1] for d in defl[n:]])
        client = probe.params('sim_node')
        (res,) = probe.set_params(client, gear__backlash=NEW_GAP)
        assert res.successful, res.reason
        # Selected by stamp, not by arrival: the probe may be a second behind the
        # stream on a loaded machine, so what arrives next can predate the change.
        set_ns = time.time_ns()
        # Every reversal of the 2 Hz sine carries the input across the whole new gap, so
        # the deflection's range grows by the gap's growth (0.0177 rad): by 0.0210 rad
        # unloaded, 0.0169 with two busy processes beside the loop (whose late commands
        # also widen the range before the change, 0.0057 -> 0.0099 rad), measured on
        # 2026-12-22.  Waited for, as an event: a reversal the loaded machine delays
        # only comes later.  Unapplied, the range would stay near ``before``.
        grown = 0.5 * (NEW_GAP - GEAR_SCHEMA['gear.backlash'].default)

        span = [np.inf, -np.inf]     # the range after the change, over new entries only

        def widened(d):
            if d[0] > set_ns + 100_000_000:
                span[:] = min(span[0], d[1]), max(span[1], d[1])
            return span[1] - span[0] > before + grown
        probe.spin_until_found(defl, widened, 15.0, f'the deflection range to grow by '
                               f'{grown:.4f} rad from {before:.4f}')

        kill_ns = time.time_ns()
        ctrl.stop(sig=9)
        # Generous waits: the probe may run seconds behind a loaded machine's stream; the
        # bounds are on the stamps (below), not on when the probe hears of them.
        # Each wait looks at new entries only (Probe.spin_until_found): rescanning every
        # state after each callback left the probe tens of seconds behind the stream.
        zero_ns = probe.spin_until_found(states, lambda s: s[0] > kill_ns and s[5] == 0.0,
                                         30.0, 'zero motor torque after the controller died')[0]
        warned = probe.spin_until_found(
            diags, lambda m: any(t > kill_ns and lv == 1 for t, lv in
                                 _diag_levels([m], 'sim_node: command')), 30.0, 'WARN')
        warn_ns = stamp_ns(warned.header.stamp)
        assert (zero_ns - kill_ns) * 1e-9 <= 2 * timeout
        assert (warn_ns - kill_ns) * 1e-9 <= 2 * timeout
        assert sim.alive()

        back_ns = time.time_ns()
        ctrl2 = NodeProcess('controller_node', ['-p', 'setpoint_source:=internal']
                            + _setpoint_args(sine), log_dir=tmp_path, name='controller2')
        probe.spin_until_found(states, lambda s: s[0] > back_ns and s[5] != 0.0, 30.0,
                               'motor torque from the new controller')
        probe.spin_until_found(diags, lambda m: any(t > back_ns and lv == 0 for t, lv in
                                                    _diag_levels([m], 'sim_node: command')),
                               10.0, 'diagnostics OK again')
    finally:
        if ctrl2 is not None:
            ctrl2.stop()
        ctrl.stop()
        sim.stop()
        probe.drop_subscriptions()
