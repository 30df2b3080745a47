"""The live loop recorded by analyzer_node: nothing lost, online and offline lag agree.

sim_node, controller_node, setpoint_node and analyzer_node run as real processes
for 60 s at 1 kHz (issue 4).  sim_node counts the joint_states it publishes and,
on SIGINT, waits for its reliable readers to acknowledge the tail before it
prints the count and its first and last stamps; the bag, read back by the
independent ``rosbags`` library, must hold every state from the first it got (the
state topics are volatile: the states before the recorder matched sim_node are
discovery, bounded to 10 s) to the sim's last, and nothing twice.

The last online phase lag and the offline fit of the same window cut from the bag
(the analysis status names it by header stamps) must agree within 0.01° (the
issue's bar: 0.2°).  The window, not the whole bag: on a loaded machine the loop's
own lag drifts over the minute (3.72° in the last window, 3.94° over the whole
bag, measured on a 2-core machine under load), which is no disagreement between
the analyzers.
"""

import json
import os
from pathlib import Path
import re

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from std_msgs.msg import Float64

from swg_actuator.analysis.loop import sine_figures, window_cut
from swg_actuator.cli.analyze_bag import main as analyze_bag
from swg_actuator.stamps import text_to_ns

from ros_harness import NodeProcess, Probe

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = float(os.environ.get('SWG_RECORDING_TEST_S', '60'))
RATE_HZ = 1000


def _recorded(diags, topic):
    for arr in reversed(diags):
        for st in arr.status:
            if st.name.endswith('recorder'):
                vals = {kv.key: kv.value for kv in st.values}
                if f'recorded {topic}' in vals:
                    return int(vals[f'recorded {topic}'])
    return 0


def _last_window(diags):
    """Return the last analysis status's values that name a fitted window."""
    for arr in reversed(diags):
        for st in arr.status:
            vals = {kv.key: kv.value for kv in st.values}
            if st.name.endswith('analysis') and 'window_end_stamp' in vals:
                return vals
    return None


def test_live_loop_recorded_without_loss(tmp_path):
    bag = tmp_path / 'loop'
    probe = Probe('recording_test_probe')
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    lags = probe.collect(Float64, 'analysis/phase_lag', lambda m: m.data)
    procs = []
    try:
        ana = NodeProcess('analyzer_node', [
            '-p', f'bag_path:={bag}', '-p', 'publish_rate:=2.0',
            '-p', 'topics:=[joint_states, joint_commands, setpoint]'], log_dir=tmp_path)
        procs.append(ana)
        # The recorder is up before the loop starts, as with `ros2 bag record`; the state
        # topics are volatile, so it is owed every state from when it matched sim_node.
        probe.spin_until(lambda: any(st.name.endswith('recorder') for a in diags
                                     for st in a.status), 60.0, 'analyzer_node diagnostics')
        sim = NodeProcess('sim_node', [
            '--params-file', str(ROOT / 'config' / 'article_nominal.yaml'),
            '-p', f'rate:={float(RATE_HZ)}'], log_dir=tmp_path)
        procs.append(sim)
        procs.append(NodeProcess('controller_node', [], log_dir=tmp_path))
        procs.append(NodeProcess('setpoint_node', [
            '-p', 'waveform:=sine', '-p', 'amplitude:=0.05', '-p', 'frequency:=1.0',
            '-p', 'rate:=200.0'], log_dir=tmp_path))
        probe.spin_until(lambda: _recorded(diags, '/joint_states') > 0, 60.0,
                         'the first recorded joint_states')
        target = int(DURATION_S * RATE_HZ)
        probe.spin_until(lambda: _recorded(diags, '/joint_states') >= target,
                         3.0 * DURATION_S, f'{target} recorded joint_states')
        online = _last_window(diags)
        assert online is not None and lags, 'no online analysis of a sine window'
        for p in procs[:0:-1]:          # setpoint, controller, then sim (prints its count)
            assert p.stop() == 0, p.log()
        match = re.search(r'sim_node: published (\d+) joint_states, stamps (\S+)\.\.(\S+)',
                          sim.log())
        assert match, sim.log()
        published = int(match.group(1))
        first_ns, last_ns = (text_to_ns(match.group(i)) for i in (2, 3))
        assert ana.stop() == 0, ana.log()
    finally:
        for p in procs:
            p.stop()
        probe.close()
    assert published >= DURATION_S * RATE_HZ
    period_ns = 10**9 // RATE_HZ
    # every state k in 0..K was published (catch-up bursts included), stamp t0 + k/rate
    assert published == (last_ns - first_ns) // period_ns + 1, (published, first_ns, last_ns)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    count, stamps, sp_rows, js_rows = 0, [], [], []
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in ('/joint_states', '/setpoint')]
        for conn, _, raw in reader.messages(connections=conns):
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            names = list(msg.name)
            if conn.topic == '/setpoint':
                sp_rows.append((ns, msg.position[names.index('output_joint')]))
                continue
            stamps.append(ns)
            js_rows.append((ns, msg.position[names.index('input_joint')],
                            msg.position[names.index('output_joint')]))
            count += 1
    st = np.sort(np.array(stamps, dtype=np.int64))
    # Nothing lost from the first state the recorder got to the last the sim published
    # (the tail acknowledged before sim_node exits); what came before is discovery:
    # bounded, and reported when the test fails.
    owed = (last_ns - st[0]) // period_ns + 1
    # sim_node gives its stamps as one grid ending at its last (first_ns is derived from
    # its count): after a slip it re-anchored, and a bag holding every state it
    # published (no duplicates, checked below) owes nothing however its stamps run.
    everything = count == published
    if (count != owed and not everything) or st[-1] != last_ns \
            or st[0] - first_ns > 10 * 10**9:
        gaps = [(int(a), int(b - a)) for a, b in zip(st, st[1:]) if b - a > 1_500_000]
        pytest.fail(f'bag {count} states, owed {owed} (published {published}, stamps '
                    f'{first_ns}..{last_ns}); bag stamps {st[0]}..{st[-1]}, first '
                    f'{(st[0] - first_ns) * 1e-9:.3f} s after the sim\'s first; gaps > 1.5 ms '
                    f'(stamp, ns): {gaps[:10]}\nsim log tail: {sim.log()[-600:]}'
                    f'\nanalyzer log tail: {ana.log()[-600:]}')
    assert len(set(stamps)) == count            # no duplicates from re-subscribing
    # The online window cut from the bag by its stamps and fitted offline.
    lo, hi = text_to_ns(online['window_start_stamp']), text_to_ns(online['window_end_stamp'])
    f = float(online['frequency_hz'])
    sp_ns = np.array([r[0] for r in sp_rows], dtype=np.int64)
    js_ns = np.array([r[0] for r in js_rows], dtype=np.int64)
    sp_in, js_in = window_cut(sp_ns, js_ns, lo, hi, f)
    sp, js = np.array(sp_rows)[sp_in], np.array(js_rows)[js_in]
    t_sp, t_js = (sp_ns[sp_in] - lo) * 1e-9, (js_ns[js_in] - lo) * 1e-9
    window = sine_figures(t_sp, sp[:, 1], t_js, js[:, 2], f, theta_m=js[:, 1])
    assert window is not None, (online, sp.shape, js.shape)
    online_lag = float(online['phase_lag_deg'])
    # same samples, same fit: they agree to the status's 6 digits (the bar is 0.2°)
    assert abs(window.phase_lag_deg - online_lag) <= 0.01, (window, online)
    assert window.periods == float(online['periods']), (window, online)
    assert (window.reference_samples, window.output_samples) == (
        int(online['reference_samples']), int(online['output_samples'])), (window, online)
    assert 1.0 < online_lag < 10.0               # deg: the nominal gear at 1 Hz lags ~3.3°
    # and the whole bag through the offline tool
    assert analyze_bag([str(bag), '--json', str(tmp_path / 'lag.json')]) == 0
    offline = json.loads((tmp_path / 'lag.json').read_text())['analysis']['sine']
    assert 1.0 < offline['phase_lag_deg'] < 10.0, offline
