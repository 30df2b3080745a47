"""bench_soak's loss figure: a bag is compared with what the sim published while it recorded."""

from pathlib import Path
import sys

import numpy as np

from swg_actuator.bag.writer import BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from bench_soak import _bag_loss, silent_topics, stall_figures, summary  # noqa: E402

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
    # a step of the system clock reads as a stall in source timestamps: said beside it
    res['clock_steps_ms'] = [(1234.5, 11488.0)]
    assert ('system clock steps > 1 ms against the monotonic clock: 1 (first at 1234.5 s: '
            '+11488.0 ms)') in summary(res)
