"""bench_soak's loss figure: a bag is compared with what the sim published while it recorded."""

from pathlib import Path
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.serialization import serialize_message

from swg_actuator.bag.writer import BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from bench_soak import (_bag_loss, _command_timeouts, _heap_curve, _rss_rises,  # noqa: E402
                        silent_topics, stall_figures, summary)

MS = 1_000_000


def test_a_bag_without_any_state_misses_every_state_published_while_it_recorded(tmp_path):
    # a 600 s soak: four killed analyzers recorded joint_commands and setpoint for 25 s
    # but no joint_states at all; the figure said "0 missing" for them
    bag = tmp_path / 'b'
    with BagWriter(bag) as w:
        w.add_topic('/setpoint', 'sensor_msgs/msg/JointState')
        for k in range(100, 200):
            w.write('/setpoint', bytes([0, 1, 0, 0]) + bytes(40), k * MS)
    published = np.arange(0, 1000, dtype=np.int64) * MS
    row = _bag_loss(bag, published)
    assert row['states'] == 0
    assert row['missing_in_bag'] == 100


def test_states_the_probe_missed_are_no_stall_of_the_sim():
    # a 600 s soak reported a 2.0 s "stall of all sim writes": the probe had missed
    # 2014 states that the long-lived recorder holds, all published on time
    stamps = np.arange(0, 5000, dtype=np.int64) * MS
    source = 10**12 + stamps + (np.arange(5000) % 7) * 1000      # ≤ 6 µs of jitter
    seen = np.r_[0:1000, 3014:5000]                               # the probe's share
    figures = stall_figures(source[seen], [10**12 + 500 * MS], 2.0, 1.0, stamps[seen],
                            published_ns=stamps)
    assert figures['worst_ms'] < 1.01 and figures['periods_over_5ms'] == 0
    assert (figures['probe_gaps'], figures['probe_missed']) == (1, 2014)
    # a real stall: 40 ms without a write, then the owed states caught up at once
    late = source.copy()
    late[2000:2040] = late[2040]
    figures = stall_figures(late, [10**12 + 1990 * MS], 2.0, 1.0, stamps)
    assert 40.0 < figures['worst_after_kill_ms'] < 41.1
    assert figures['probe_gaps'] == 0
    # and one beyond max_catch_up: a stamp jump nobody recorded states inside
    slipped = np.r_[0:3000, 3300:5000]
    figures = stall_figures(source[slipped], [], 2.0, 1.0, stamps[slipped])
    assert 300.0 < figures['worst_ms'] < 301.1 and figures['probe_gaps'] == 0
    assert figures['worst_end_ns'] == source[3300]
    # the soak's span only: the same slip before the soak started is start-up, not soak
    figures = stall_figures(source[slipped], [], 2.0, 1.0, stamps[slipped],
                            span_ns=(int(source[3500]), int(source[-1])))
    assert figures['worst_ms'] < 1.01


def test_a_writer_that_stopped_and_a_node_deaf_to_sigint_are_named(tmp_path):
    # a soak: setpoint_node's writer blocked for good after 6 minutes (the long bag held
    # 340 813 setpoints beside 843 210 states, the restarted bags none) and the node did
    # not exit on SIGINT; the summary said nothing of either
    bag = tmp_path / 'k'
    with BagWriter(bag) as w:
        for t in ('/joint_states', '/joint_commands', '/setpoint', '/gear_torque'):
            w.add_topic(t, 'sensor_msgs/msg/JointState')
        for k in range(10):
            w.write('/joint_states', bytes([0, 1, 0, 0]) + bytes(40), k * MS)
    row = _bag_loss(bag, np.arange(10, dtype=np.int64) * MS)
    assert row['topic_counts']['/joint_states'] == 10
    res = {'duration_s': 600.0, 'kills': 20, 'loop_deaths': {}, 'tracebacks': 0,
           'exit_codes': {'sim_node': 0, 'setpoint_node': 'hung'},
           'bag_long': {'topic_counts': {'/joint_states': 843210, '/joint_commands': 798555,
                                         '/setpoint': 340813, '/gear_torque': 808454}},
           'bags_killed': [row], 'sim_stalls': None, 'memory_slope_mib_per_h': {},
           'cpu_percent': {}}
    lines = silent_topics(res)
    assert lines[0] == ('analyzer_long: loop topics below 90 % of joint_states (843210): '
                        '/setpoint 340813')
    assert 'analyzer_killed: 1 bags with joint_states and no /joint_commands (first k)' in lines
    assert "hung on SIGINT ['setpoint_node']" in summary(res)
    # recording two topics by choice (--topics): the others are not missing, the rest is
    res['topics'] = ['joint_states', '/setpoint']
    lines = silent_topics(res)
    assert lines == ['analyzer_long: loop topics below 90 % of joint_states (843210): '
                     '/setpoint 340813',
                     'analyzer_killed: 1 bags with joint_states and no /setpoint (first k)']
    assert 'recording joint_states /setpoint, 20 kills' in summary(res)
    del res['topics']
    # a step of the system clock reads as a stall in source timestamps: said beside it
    res['clock_steps_ms'] = [(1234.5, 11488.0)]
    assert ('system clock steps > 1 ms against the monotonic clock: 1 (first at 1234.5 s: '
            '+11488.0 ms)') in summary(res)


def test_a_stall_at_a_fixed_delay_after_each_death_stands_out_of_the_noise():
    # 12 kills, 10 s apart: the sim stalls 12 ms 0.3 s after each kill and 9 ms 0.5 s
    # after each dead reader left the graph (6.2 s after its kill); four noise stalls of
    # 20 ms fall at other seconds of four cycles
    n = 130_000
    stamps = np.arange(n, dtype=np.int64) * MS
    src = 10**12 + stamps
    kills = [10**12 + (1000 + 10_000 * k) * MS for k in range(12)]
    removals = [k + 6200 * MS for k in kills]
    delay = np.zeros(n, dtype=np.int64)

    def stall(at_ns, ms):
        i = int((at_ns - 10**12) // MS)
        delay[i:i + ms] = (ms - np.arange(ms)) * MS       # the owed states go out at once
    for k, r in zip(kills, removals):
        stall(k + 300 * MS, 12)
        stall(r + 500 * MS, 9)
    for c, second in zip((2, 5, 8, 10), (2, 3, 8, 9)):
        stall(kills[c] + int(second * 1000 + 400) * MS, 20)
    figures = stall_figures(src + delay, kills, 10.0, 1.0, stamps, removals_ns=removals)
    rows = {r['second']: r for r in figures['phase_profile']}
    assert rows[0]['over_5ms'] == 12 and 12.0 < rows[0]['worst_ms'] < 13.1
    assert rows[6]['over_5ms'] == 12 and 9.0 < rows[6]['worst_ms'] < 10.1
    assert sum(r['over_5ms'] for r in rows.values()) == 24 + 4
    assert all(300 <= t <= 313 for t in figures['after_kill_at_ms'])  # the owed burst
    assert 9.0 < figures['worst_after_removal_ms'] < 10.1
    assert 12.0 < figures['median_after_kill_ms'] < 13.1
    # the baseline windows (5–6 s after each kill) hold no stall here
    assert figures['worst_baseline_ms'] < 1.01
    assert 11.0 < figures['attributable_ms'] < 12.1
    # a bare process stalled with the four noise stalls: those are the machine's
    witness = [(kills[c] + int(second * 1000 + 400 + 20) * MS, 20 * MS)
               for c, second in zip((2, 5, 8, 10), (2, 3, 8, 9))]
    figures = stall_figures(src + delay, kills, 10.0, 1.0, stamps, removals_ns=removals,
                            witness=witness)
    assert figures['periods_over_5ms_shared'] == 4
    kept = figures['over_5ms']                     # every one, with its end and the flag
    assert len(kept) == 28 and sum(sh for _, _, sh in kept) == 4
    assert 11.0 < figures['attributable_own_ms'] < 12.1
    # and with each death's stall too: nothing is left to the deaths
    witness += [(k + 312 * MS, 12 * MS) for k in kills]
    witness += [(r + 509 * MS, 9 * MS) for r in removals]
    figures = stall_figures(src + delay, kills, 10.0, 1.0, stamps, removals_ns=removals,
                            witness=witness)
    assert figures['periods_over_5ms_shared'] == 28
    assert figures['worst_after_kill_own_ms'] < 1.01
    assert figures['attributable_own_ms'] < 0.02
    assert 11.0 < figures['attributable_ms'] < 12.1     # the raw figure is kept


def test_command_timeouts_in_normal_operation_and_where_memory_rose_are_reported():
    log = ('[WARN] [1000.500000000] [sim_node]: no command for 0.1 s: motor torque 0\n'
           '[INFO] [1001.000000000] [sim_node]: commands received: control resumed\n'
           '[WARN] [1010.250000000] [sim_node]: no command for 0.1 s: motor torque 0\n')
    # the second is the final shutdown's (the controller stopped first): not counted
    assert _command_timeouts(log, 1000 * 10**9, 1005 * 10**9) == [0.5]
    # RSS every 5 s; kills at 0, 30, 60 s: each rise 5-10 s after a kill is the kill's
    samples = [(t, 100.0 + 0.5 * sum(1 for k in (0, 30, 60) if t >= k + 10)
                + (0.2 if t >= 47 else 0.0)) for t in range(0, 90, 5)]
    rises = _rss_rises(samples, [s_ * 10**9 for s_ in (0, 30, 60)], 0, 30.0)
    assert rises == {'0-5s': 0.0, '5-10s': 0.0, '10-15s': 1.5, '15-20s': 0.0,
                     '20-25s': 0.2, '25-30s': 0.0}


def test_heap_curve_takes_the_long_recorders_own_reports_per_minute(tmp_path):
    bag = tmp_path / 'bag_long'
    t0 = 1_000_000 * MS

    def report(path, in_use):
        st = DiagnosticStatus(name='analyzer_node: recorder', values=[
            KeyValue(key='bag_path', value=str(path)),
            KeyValue(key='heap in_use MiB', value=str(in_use)),
            KeyValue(key='heap free MiB', value='3.5')])
        return serialize_message(DiagnosticArray(status=[st]))
    with BagWriter(bag) as w:
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for k, (path, mib) in enumerate([(bag, 40.0), (tmp_path / 'bag_007', 90.0),
                                         (bag, 41.0), (bag, 44.0)]):
            w.write('/diagnostics', report(path, mib), t0 + k * 40_000 * MS)
    # 0 s and 40 s are minute 0 (the 90.0 at 40 s is the killed recorder's, in the same
    # bag), 80 s minute 1, 120 s minute 2
    assert _heap_curve(bag, t0) == {0: [40.0, 3.5], 1: [41.0, 3.5], 2: [44.0, 3.5]}
    assert _heap_curve(tmp_path / 'none', t0) == {}
