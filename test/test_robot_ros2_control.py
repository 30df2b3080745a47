"""The example arm under a ros2_control stack: the real sim_node against the emulation.

sim_node runs the 6-joint ``urdf/swg_arm.urdf.xacro`` (robot mode) as a real process;
the test process runs topic_based_ros2_control's TopicBasedSystem, a
joint_trajectory_controller streaming a trajectory on the position interfaces and
controller_manager's read/update/write loop (test/topic_based_system.py, emulated
from their sources).  Every command the emulation sent is logged with its stamp and
replayed through :func:`~swg_actuator.robot.batch.simulate_robot`:

* lockstep (``clock_mode: sim``, the loop on /clock): the replay equals the live
  states bit for bit;
* real time (wall clock, the plugin's default threshold): the instant a command
  takes effect is known only to within the periods between its stamp and its
  arrival, so live states are compared with the replays that apply each command
  at the earliest step its stamp allows (R0) and one step later (R1); the live run
  lies within the spread of those replays (bound below);

and the tracking error is what the batch simulator predicts for the ideal stream.
"""

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from ros_harness import DOMAIN_ID, NodeProcess, Probe, stamp_ns, Starved, unless_frozen
from sensor_msgs.msg import JointState
from topic_based_system import (ControllerManagerLoop, hardware_info,
                                JointTrajectoryStreamer, TopicBasedSystem, TrajectoryPoint)

from swg_actuator.model.joints import O_EFFORT, O_POSITION, O_VELOCITY
from swg_actuator.robot.batch import simulate_robot
from swg_actuator.robot.description import load_robot_description

ROBOT = 'urdf/swg_arm.urdf.xacro'
RATE = 1000
H_NS = 1_000_000_000 // RATE
#: Each joint to its own target, from rest, in 2 s (rad).
TARGETS = [0.30, -0.20, 0.25, -0.40, 0.50, -0.35]
MOVE_NS = 2_000_000_000


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_robot_probe')
    yield p
    p.close()


def _trajectory():
    """Rest to TARGETS in MOVE_NS: points with velocities, so JTC's cubic spline."""
    n = len(TARGETS)
    return [TrajectoryPoint(0, [0.0] * n, [0.0] * n),
            TrajectoryPoint(MOVE_NS, TARGETS, [0.0] * n)]


def _state_row(m):
    return (stamp_ns(m.header.stamp), tuple(m.name), tuple(m.position), tuple(m.velocity),
            tuple(m.effort))


def _timing_rows(arr):
    """(stamp ns, worst wake-up lateness ms, worst command delivery ms) of a sim report."""
    kv = {st.name: {v.key: v.value for v in st.values} for st in arr.status}
    if 'sim_node: loop' not in kv or 'sim_node: command' not in kv:
        return None
    return (stamp_ns(arr.header.stamp), float(kv['sim_node: loop']['max_lateness_ms']),
            float(kv['sim_node: command']['command_delivery_max_ms']))


def _run(probe, tmp, sim_args, threshold, use_sim_time, settle_ns, timing=None):
    """Run the trajectory; ``timing``: a list for sim_node's reports (_timing_rows)."""
    info = hardware_info(ROBOT)
    if threshold is not None:
        info.hardware_parameters['trigger_joint_command_threshold'] = str(threshold)
    hw = TopicBasedSystem(info)
    states = probe.collect(JointState, hw.states_topic, _state_row)
    if timing is not None:
        timing_rows = probe.collect(DiagnosticArray, '/diagnostics', _timing_rows)
    sim = NodeProcess('sim_node', ['-p', f'robot_description:={ROBOT}', *sim_args],
                      log_dir=tmp)
    cm = None
    try:
        probe.spin_until(lambda: states, 60.0, 'the first state from sim_node')
        jtc = JointTrajectoryStreamer(hw)
        jtc.set_trajectory(_trajectory())
        cm = ControllerManagerLoop(hw, jtc, RATE, use_sim_time=use_sim_time,
                                   domain_id=DOMAIN_ID)
        cm.start()
        probe.spin_until(lambda: cm.sent, 30.0, 'the first command')
        end = cm.sent[0][0] + MOVE_NS + settle_ns
        probe.spin_until(lambda: states[-1][0] >= end, 120.0,
                         f'states up to {end * 1e-9:.3f} s')
        if timing is not None:
            # the report that covers the last state compared (2 Hz: within 0.5 s)
            probe.spin_until(lambda: any(r and r[0] >= end for r in timing_rows), 30.0,
                             'sim_node\'s report after the run')
            timing += [r for r in timing_rows if r]
        assert cm.error is None, cm.error
        assert sim.alive(), sim.log()
    finally:
        if cm is not None:
            cm.stop()
        sim.stop()
        probe.drop_subscriptions()
    return info, states, cm


def _live(states, names):
    """Return stamps and (k, joint) arrays of θ_o, ω_o, T_g from the received states."""
    assert all(s[1] == tuple(names) for s in states), 'state names differ from the URDF'
    stamps = np.array([s[0] for s in states], dtype=np.int64)
    assert np.all(np.diff(stamps) > 0), 'states out of order or repeated'
    return stamps, np.array([s[2] for s in states]), np.array([s[3] for s in states]), \
        np.array([s[4] for s in states])


def _replay(spec, n_steps, commands_at):
    """Run the batch robot through ``n_steps`` with ``commands_at[k]`` set before step k→k+1.

    Returns (n_steps + 1, joints, 3) [θ_o, ω_o, T_g]; row 0 is the initial (rest) state.
    """
    schedule = [(k, [(spec.index(name), 'position', v) for name, v in cmds.items()])
                for k, cmds in commands_at.items() if k < n_steps]
    run = simulate_robot(spec, n_steps * H_NS * 1e-9, H_NS * 1e-9, schedule)
    return run.outputs[:, :, [O_POSITION, O_VELOCITY, O_EFFORT]]


def _positions(msg):
    return dict(zip(msg.name, msg.position))


def test_lockstep_trajectory_replays_bit_for_bit(probe, tmp_path):
    # -1: in lockstep a skipped write would leave sim_node waiting for its timeout.
    info, states, cm = _run(
        probe, tmp_path, ['-p', 'clock_mode:=sim', '-p', 'lockstep:=true',
                          '-p', 'time_scale:=0.0', '-p', 'command_timeout:=0.5'],
        threshold=-1, use_sim_time=True, settle_ns=300_000_000)
    spec = load_robot_description(ROBOT)
    stamps, pos, vel, eff = _live(states, spec.names)
    assert np.all(np.diff(stamps) == H_NS), 'lockstep states not one period apart'
    # The replay starts at the first state the probe received: the arm at rest.
    assert not np.any(pos[0]) and not np.any(vel[0]) and not np.any(eff[0])
    t0 = stamps[0]
    # The first command received after state k drives step k→k+1 (sim_node counts
    # later ones as stale): a command stamped t_k on the /clock-driven node clock
    # answers state k.
    commands_at = {}
    for stamp, msg in cm.sent:
        k, rem = divmod(stamp - t0, H_NS)
        assert rem == 0, f'command stamp {stamp} not on a state instant'
        if k >= 0:
            commands_at.setdefault(int(k), _positions(msg))
    ref = _replay(spec, len(stamps) - 1, commands_at)
    assert np.array_equal(ref[:, :, 0], pos)
    assert np.array_equal(ref[:, :, 1], vel)
    assert np.array_equal(ref[:, :, 2], eff)
    # The comparison sees a one-period error in when commands apply.
    shifted = _replay(spec, len(stamps) - 1, {k + 1: c for k, c in commands_at.items()})
    assert not np.array_equal(shifted[:, :, 0], pos)
    # and the arm did follow: every joint within 1 mrad of its target after 2.3 s
    assert np.max(np.abs(pos[-1] - TARGETS)) < 1e-3, pos[-1]


def _ideal_commands(stamps, start_ns):
    """Return JTC's stream sampled at every state instant t_k (the batch counterpart).

    The trajectory starts where the live controller's did (``start_ns``); the
    command for step k→k+1 is the sample at t_k, and no write is skipped.
    """
    info = hardware_info(ROBOT)
    info.hardware_parameters['trigger_joint_command_threshold'] = '-1'
    hw = TopicBasedSystem(info)
    jtc = JointTrajectoryStreamer(hw)
    jtc.set_trajectory(_trajectory(), stamp_ns=start_ns)
    out = {}
    for k, t in enumerate(stamps):
        jtc.update(int(t), H_NS)
        if jtc.desired is not None:
            out[k] = _positions(hw.write())
    return out


#: Latest application of a command the real-time comparison allows, in periods.
_MAX_DELAY = 3


def _realtime_run(probe, tmp_path, check):
    """Run in real time and ``check(info, states, cm, timing)``.

    Inside :func:`~ros_harness.unless_frozen`: a run the whole machine froze in (its
    states land tens of periods late) is run again, its comparison included, and so
    is one whose comparison failed while sim_node reported a command delivered more
    than _MAX_DELAY − 1 periods after it was sent (the middleware's send and receive
    stamps): with the publish lead that command acted later than R_MAX_DELAY, which
    no replay of the family places.  A process starved of the CPU receives late.
    """
    def run(run_dir):
        timing = []
        info, states, cm = _run(probe, run_dir, [], threshold=None, use_sim_time=False,
                                settle_ns=500_000_000, timing=timing)
        # A slip of sim_node (re-anchored stamps) shows as a stamp off the grid.
        stamps = np.array([s[0] for s in states], dtype=np.int64)
        assert not np.any((stamps - stamps[0]) % H_NS), \
            'sim_node re-anchored its stamps (a slip) during the run'
        delivery_ms = max(r[2] for r in timing)
        try:
            return check(info, states, cm, timing)
        except AssertionError as exc:
            if delivery_ms * 1e6 > (_MAX_DELAY - 1) * H_NS:
                raise Starved(f'{exc} (a command took {delivery_ms:.1f} ms to reach '
                              'sim_node)') from exc
            raise
    # Three runs: in a clean-clone run on an otherwise idle machine both of two runs
    # had a command delivered late (94.7 and 15.5 ms; measured on 2026-12-23).
    return unless_frozen(run, tmp_path, attempts=3)


def test_realtime_trajectory_with_default_threshold(probe, tmp_path):
    _realtime_run(probe, tmp_path, _check_realtime)


def _check_realtime(info, states, cm, timing):
    """Compare the live states of one real-time run with the replays of its commands."""
    assert TopicBasedSystem(info).threshold == 1e-5       # the plugin's default
    spec = load_robot_description(ROBOT)
    stamps, pos, vel, eff = _live(states, spec.names)
    assert not np.any(pos[0]) and not np.any(vel[0])
    # States by step index from their stamps: the probe shares the test process (and
    # its interpreter lock) with the 1 kHz loop and may lose a state from the
    # 10-deep volatile queue now and then; a missing state is skipped in the
    # comparison, not a misaligned one (no slip: _realtime_run checked the grid).
    steps = (stamps - stamps[0]) // H_NS
    n = int(steps[-1])
    grid = stamps[0] + H_NS * np.arange(n + 1)
    # Replays with every command applied d periods after the earliest step its stamp
    # allows (d = 0: R0, d = 1: R1, ...).  sim_node applies a command from the period
    # it arrived in (a late wake-up of its loop included), so at R0's step or later:
    # one period later when it arrives within the publish lead of a deadline, more
    # when the machine delays it.  The live states lie within the family; the
    # tolerance is twice the R0/R1 spread.
    delayed = []
    for d in range(_MAX_DELAY + 1):
        commands = {}
        for stamp, msg in cm.sent:
            k = int(np.searchsorted(grid, stamp)) - 1
            if 0 <= k < n:
                commands[k + d] = _positions(msg)
        delayed.append(_replay(spec, n, commands)[steps, :, 0])
    r0, r1 = delayed[0], delayed[1]
    spread = np.max(np.abs(r1 - r0))
    # How far the whole family reaches: the bound on anything derived from the states.
    reach = max(np.max(np.abs(r - r0)) for r in delayed)
    err = np.min([np.abs(pos - r) for r in delayed], axis=0).max()
    if err > 2 * spread + 1e-9:
        per_delay = np.abs(pos[None] - np.array(delayed)).max(axis=2)
        worst = int(np.argmax(per_delay.min(axis=0)))
        raise AssertionError(
            f'live states outside the replays: error {err:.3e} rad > 2 x R0/R1 spread '
            f'{spread:.3e} rad; worst at step {int(steps[worst])}, where R0..R{_MAX_DELAY} '
            f'are off by {np.round(per_delay[:, worst], 6)} rad; sim_node\'s reports '
            f'(stamp s, worst lateness ms, worst command delivery ms): '
            f'{[(round(float(t - stamps[0]) * 1e-9, 1), a, b) for t, a, b in timing]}')
    assert spread > 0.0
    # Tracking error: the JTC command of step k−1→k against the state it produced,
    # with the desired path sampled every period (no threshold, no late update).
    ideal_cmd = _ideal_commands(grid[:-1], cm.controller.start_ns)
    ideal = _replay(spec, n, ideal_cmd)[steps, :, 0]
    desired = np.array([[ideal_cmd.get(k - 1, {}).get(nm, 0.0) for nm in spec.names]
                        for k in steps])
    track_live = np.max(np.abs(desired - pos))
    # The batch prediction of this run: the drive model driven by the commands sent.
    track_replay = np.max(np.abs(desired - r0))
    assert abs(track_live - track_replay) <= 2 * reach + 1e-5, (track_live, track_replay)
    # The ideal stream (a controller that never runs late) gives the figure of a quiet
    # machine (18.5 mrad; live 18.3-18.7 mrad measured at load 4).  It is printed, not
    # asserted: the emulated controller_manager is a Python loop sharing two cores
    # with the suite, and under load its late updates cost up to 30 mrad, which the
    # replay of the commands it actually sent predicts (asserted above).
    track_ideal = np.max(np.abs(desired - ideal))
    print(f'realtime: tracking error live {track_live:.4e} rad, replay {track_replay:.4e} '
          f'rad, ideal stream {track_ideal:.4e} rad; replay error {err:.3e} rad, R0/R1 '
          f'spread {spread:.3e} rad, family reach {reach:.3e} rad, skipped writes '
          f'{cm.hw.skipped}, sent {len(cm.sent)}, cycles {len(cm.cycles)}, states '
          f'{len(steps)} of {n + 1}; sim_node woke up to '
          f'{max(r[1] for r in timing):.2f} ms late, commands took up to '
          f'{max(r[2] for r in timing):.2f} ms in delivery')
    assert np.max(np.abs(pos[-1] - TARGETS)) < 1e-3, pos[-1]
    # With the default threshold the loop stops writing once the arm has arrived.
    assert cm.hw.skipped > 0
