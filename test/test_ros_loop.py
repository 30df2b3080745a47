"""The closed servo loop over DDS (sim_node + controller_node) against the batch core.

Lockstep runs must reproduce :func:`swg_actuator.scenario.simulate` to 1e-9 rad and
be bit-identical under load; a real-time run is the batch loop replayed with the
timing it shows (which states were answered, from which period each answer acted);
the sim goes to zero torque when its controller dies and recovers when one returns.
"""

import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from ros_harness import level_of, NodeProcess, Probe, stamp_ns, Starved, unless_frozen
from sensor_msgs.msg import JointState

from swg_actuator.control import law
from swg_actuator.control.parameters import controller_for_gear, gains_vector
from swg_actuator.model import dynamics as dyn
from swg_actuator.model.parameters import GEAR_SCHEMA, to_vector, validate
from swg_actuator.nodes.node_parameters import SIM_NODE_SCHEMA
from swg_actuator.scenario import Scenario, simulate

#: Lockstep agreement with the batch run (rad); the two execute the same compiled
#: law and kernel on the same inputs, so only float formatting could differ.
LOCKSTEP_TOL = 1e-9
#: The loop's period (s, ns): both nodes' default rate, 1 kHz.
H = 1e-3
H_NS = 1_000_000
#: sim_node's default max_catch_up (ns): a longer stall is a slip.
MAX_CATCH_UP_NS = int(SIM_NODE_SCHEMA['max_catch_up'].default * 1e9)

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


def _command(m):
    return stamp_ns(m.header.stamp), m.effort[0]


def _replay_loop(refs, applied_from, n):
    """Re-run the closed loop in the batch core with the live run's timing.

    The plant and the law are those of :func:`~swg_actuator.scenario.simulate`
    (``dyn.advance``, ``law.controller_update`` with the gear's default set, period
    H); what only the live run knows is given: the law runs on the states k in
    ``refs`` (in real time controller_node answers only the newest of a burst) with
    the setpoint ``refs[k]`` = (θ_ref, ω_ref), and the torque over step k→k+1 is
    the answer to state ``applied_from[k]`` (None: zero, no command yet).

    Returns the states (n + 1, [θ_m, θ_o, ω_m, ω_o]) and the answers {k: T_m}.
    """
    gear = validate({})
    p = to_vector(gear)
    gains = gains_vector(controller_for_gear(gear))
    ctrl = law.new_controller_state()
    i = p[dyn.P_RATIO]
    x = np.zeros(dyn.N_STATE)
    stats = np.zeros(dyn.N_STATS)
    rows = np.zeros((n + 1, 4))
    answers = {}
    for k in range(n + 1):
        rows[k] = i * x[dyn.X_TI], x[dyn.X_TO], i * x[dyn.X_WI], x[dyn.X_WO]
        if k == n:
            break
        if k in refs:
            fb, fbv = law.feedback(gains, rows[k, 0], rows[k, 2], rows[k, 1], rows[k, 3])
            answers[k] = law.controller_update(ctrl, gains, *refs[k], fb, fbv, H)
        j = applied_from[k]
        dyn.advance(x, p, 0.0 if j is None else answers[j], 0.0, H, stats)
    return rows, answers


def _applied_from(torque, commands):
    """For each step k→k+1, a state j <= k whose answer carries the torque it applied.

    sim_node applies the newest command it has, so j never decreases.  Of several
    answers with the same torque (the motor's limit at the step) the oldest one after
    the previous step's is taken: it never rules out the true one at the next step,
    and which of equal torques acted changes nothing.
    """
    out = []
    order = sorted(commands)
    last = None
    for k in range(len(torque)):
        cands = [j for j in order if (last is None or j >= last) and j <= k
                 and commands[j] == torque[k]]
        if cands:
            last = cands[0]
            out.append(last)
        elif torque[k] == 0.0 and last is None:
            out.append(None)
        else:
            raise AssertionError(
                f'step {k}: sim_node applied {torque[k]!r} N·m, which no command answering '
                f'a state {last}..{k} carried')
    return out


def test_realtime_step_replays_with_its_own_timing(probe, tmp_path):
    """A real-time step response is the batch loop run with the live run's timing.

    Which states controller_node answered (every one unloaded, only the newest of a
    burst when it wakes late), which answer first used the new setpoint and from which
    period sim_node applied each answer depend on the machine.  All three are read off
    the run (the answers' stamps, the first nonzero answer, the torque each state
    reports), and the batch plant and law, replayed with them, must give the live
    states and answers to float precision.  The replay with the ideal timing (every
    state answered, each answer over the next period) is ``simulate`` itself
    (checked), so the live run is the batch run but for the delays it shows.

    The step comes on the setpoint topic once the probe hears the loop: until then the
    controller holds the rest position, its answers are exactly zero and the arm stays
    at rest, so the replay can start at any state the probe received.
    """
    amplitude = STEP['amplitude']
    batch = simulate(None, Scenario(duration=0.8, dt=H, setpoint=STEP))
    j = int(np.argmax(batch.setpoint != 0.0))
    ref = np.column_stack([batch.motor_angle, batch.output_angle])[j:]

    def run(run_dir):
        states = probe.collect(JointState, '/joint_states', _state)
        answers = probe.collect(JointState, '/joint_commands', _command)
        setpoint = probe.node.create_publisher(JointState, '/setpoint', 10)
        sim = NodeProcess('sim_node', ['-p', 'command_timeout:=0.3'], log_dir=run_dir)
        ctrl = NodeProcess('controller_node', [], log_dir=run_dir, name='controller')
        try:
            probe.spin_until(lambda: states and answers and answers[-1][0] > states[0][0]
                             and setpoint.get_subscription_count() >= 1, 60.0,
                             'states and answers at the probe, the controller on /setpoint')
            setpoint.publish(JointState(name=['output_joint'], position=[amplitude],
                                        velocity=[0.0]))
            probe.spin_until_found(states, lambda s: s[2] != 0.0, 30.0, 'the step response')
            end = len(states) + 600
            probe.spin_until(lambda: len(states) > end, 20.0, '0.6 s of response')
        finally:
            # controller_node first: at SIGINT it waits until the probe has every command.
            ctrl.stop()
            sim.stop()
            probe.drop_subscriptions()
            probe.node.destroy_publisher(setpoint)
        states = states[:end]      # compared up to here: later, the controller is stopped
        # One state per integration step: a slip (sim_node re-anchored its clock after
        # a stall beyond max_catch_up) moves the stamps off the grid but still takes one
        # step; a whole number of periods more is a state the probe did not receive.
        gaps = np.diff([s[0] for s in states])
        missed = (gaps > H_NS) & (gaps % H_NS == 0) & (gaps <= MAX_CATCH_UP_NS)
        if np.any(missed):
            raise Starved(f'the probe missed {int(np.sum(gaps[missed] // H_NS - 1))} of '
                          f'{len(states)} states')
        slips = int(np.sum(gaps != H_NS))
        index = {s[0]: k for k, s in enumerate(states)}
        n = len(states) - 1
        live = np.array([s[1:5] for s in states])
        assert not np.any(live[0]) and states[0][5] == 0.0, 'the first state is not at rest'
        cmd = {}
        for stamp, value in answers:
            k = index.get(stamp, n)
            if k < n:
                cmd.setdefault(k, value)
        k1 = min(k for k in cmd if cmd[k] != 0.0)       # the first answer to the step
        assert any(k < k1 for k in cmd), 'no answer at rest before the step'
        refs = {k: ((0.0, 0.0) if k < k1 else (amplitude, 0.0)) for k in cmd}
        # Applied over k→k+1, reported with state k+1.
        src = _applied_from([s[5] for s in states[1:]], cmd)
        rows, replayed = _replay_loop(refs, src, n)
        err = np.max(np.abs(rows - live), axis=0)
        assert np.all(err <= LOCKSTEP_TOL), f'live states off the replay by {err}'
        cerr = max(abs(replayed[k] - cmd[k]) for k in cmd)
        assert cerr <= LOCKSTEP_TOL, f'live answers off the replay by {cerr}'
        # The ideal timing from the state the step was first answered at.
        k0 = min(cmd)
        ideal, _ = _replay_loop({k: ((0.0, 0.0) if k < k1 else (amplitude, 0.0))
                                 for k in range(k0, n)},
                                [None] * k0 + list(range(k0, n)), n)
        m = min(n - k1, len(ref) - 1)
        assert np.max(np.abs(ideal[k1:k1 + m + 1, :2] - ref[:m + 1])) <= LOCKSTEP_TOL
        delays = np.array([k - j for k, j in enumerate(src) if j is not None and k >= k1])
        off = np.max(np.abs(live[k1:, 1] - ideal[k1:, 1]))
        answered = sum(k >= k1 for k in cmd)
        print(f'realtime step: {answered} of {n - k1} states answered; answers acting '
              f'0/1/2/more periods after their state: '
              f'{[int(np.sum(delays == c)) for c in (0, 1, 2)] + [int(np.sum(delays > 2))]}'
              f'; {slips} slips; the live output off the ideal timing by up to '
              f'{off:.3e} rad')
        assert np.ptp(live[:, 1]) > 0.03                  # the step really happened
        assert abs(live[-1, 1] - amplitude) <= 2e-3       # and settled

    unless_frozen(run, tmp_path)


def _diag_levels(diags, name):
    return [(stamp_ns(a.header.stamp), level_of(st)) for a in diags for st in a.status
            if st.name == name]


#: The gear's total backlash after the change (rad; the default is 8 arcmin, 0.0023).
NEW_GAP = 0.02


def test_backlash_change_and_controller_loss(probe, tmp_path):
    # The probe takes one 1 kHz stream at a time (and /diagnostics, 2 Hz a node): taking
    # the states and the deflection together, it fell behind a machine loaded with six
    # busy processes (not 500 deflections in 10 s), measured on 2026-12-23.
    states = probe.collect(JointState, '/joint_states', _state)
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    sine = dict(SINE, amplitude=0.1)
    # 0.3 s: long enough that a scheduling hiccup of the 2-core machine (seen: ~0.1 s
    # with three 1 kHz Python processes) is not taken for a dead controller.
    timeout = 0.3
    sim, ctrl = _start_realtime(probe, tmp_path, sine, timeout)
    ctrl2 = None
    try:
        probe.spin_until_found(states, lambda s: abs(s[2]) > 0.02, 30.0, 'tracking')
        probe.drop(states)
        defl = probe.collect(Vector3Stamped, '/gear_deflection',
                             lambda m: (stamp_ns(m.header.stamp), m.vector.x))
        probe.spin_until(lambda: len(defl) > 500, 30.0, '0.5 s of deflection')
        before = np.ptp([d[1] for d in defl])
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
        probe.drop(defl)
        states = probe.collect(JointState, '/joint_states', _state)
        probe.spin_until(lambda: states, 30.0, 'states again')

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
        probe.spin_until_found(states, lambda s: s[0] > back_ns and s[5] != 0.0, 60.0,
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
