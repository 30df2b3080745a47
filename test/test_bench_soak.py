"""bench_soak's loss figure: a bag is compared with what the sim published while it recorded."""

from pathlib import Path
import sys

import numpy as np

from swg_actuator.bag.writer import BagWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
from bench_soak import _bag_loss, stall_figures  # noqa: E402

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
