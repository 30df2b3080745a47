"""analyzer_node as a real process over real DDS: zero-loss recording, online lag, clean close."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.node import Node
import yaml

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64
from swg_actuator.bag.reader import BagReader
from swg_actuator.cli.analyze_bag import main as analyze_bag
from swg_actuator.nodes.heap import heap_bytes

ROOT = Path(__file__).resolve().parents[1]
LAG_DEG = 23.0
GEAR_LAG_DEG = 1.5


@pytest.fixture(scope='module')
def ros_env():
    """Isolated DDS domain per test session (derived from the pid), localhost discovery."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + os.getpid() % 100),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONPATH=str(ROOT),
               PYTHONUNBUFFERED='1')
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init()
    yield env
    rclpy.try_shutdown()


def _stop(proc, sig=signal.SIGINT, timeout=20):
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def test_records_without_loss_publishes_lag_and_closes_on_sigint(ros_env, tmp_path):
    bag = tmp_path / 'run'
    node = subprocess.Popen(
        [sys.executable, '-m', 'swg_actuator.nodes.analyzer_node', '--ros-args',
         '-p', f'bag_path:={bag}', '-p', 'window_periods:=4.0', '-p', 'publish_rate:=4.0',
         '-p', 'ratio:=80.0', '-p', 'max_bag_duration:=1.0'],
        env=ros_env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub = None
    probe = Node('analyzer_test_probe')
    lags, diags = [], []
    probe.create_subscription(Float64, 'analysis/phase_lag', lambda m: lags.append(m.data), 10)
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    try:
        # the publisher itself waits until analyzer_node's subscriptions match (graph)
        pub = subprocess.Popen(
            [sys.executable, str(ROOT / 'test' / 'synthetic_publisher.py'),
             '--duration', '4', '--frequency', '2.5', '--lag-deg', str(LAG_DEG),
             '--gear-lag-deg', str(GEAR_LAG_DEG), '--wait', '30', '--go-on-stdin'],
            env=ros_env, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert pub.stdout.readline().strip() == 'matched'
        # The publisher sees the analyzer's readers; wait until the analyzer has also
        # discovered the publisher (its diagnostics say so) before a sample is sent.

        def discovered():
            rec = [s for a in diags[-1:] for s in a.status if s.name.endswith('recorder')]
            vals = {kv.key: kv.value for s in rec for kv in s.values}
            return all(vals.get(f'publishers /{t}', '0') != '0'
                       for t in ('joint_states', 'setpoint'))

        deadline = time.monotonic() + 30
        while not discovered() and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.1)
        assert discovered(), 'analyzer_node never discovered the publisher'
        pub.stdin.write('go\n')
        pub.stdin.flush()
        deadline = time.monotonic() + 60
        while pub.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.1)
        out = pub.communicate(timeout=5)[0].strip().splitlines()[-1]
        published = json.loads(out)
        assert published['joint_states'] == 4000, out
        # the last online figures, after the stream ended
        end = time.monotonic() + 3
        while time.monotonic() < end:
            rclpy.spin_once(probe, timeout_sec=0.1)
    finally:
        if pub is not None and pub.poll() is None:
            pub.kill()
        rc = _stop(node)
        probe.destroy_node()
    log = node.stdout.read()
    assert rc == 0, log
    assert 'Traceback' not in log
    assert lags, log
    assert lags[-1] == pytest.approx(LAG_DEG, abs=0.2)          # deg, online
    rec = next(s for s in diags[-1].status if s.name.endswith('recorder'))
    assert rec.level == b'\x00', (rec.message, [(kv.key, kv.value) for kv in rec.values])
    values = {kv.key: kv.value for kv in rec.values}
    if heap_bytes():          # glibc: the recorder's own malloc figures (nodes/heap.py)
        assert 1.0 < float(values['heap in_use MiB']) < 1000.0, values
        assert float(values['heap free MiB']) >= 0.0
    # metadata.yaml complete after SIGINT, counts equal what was published: zero loss
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts['/joint_states'] == published['joint_states']
    assert counts['/setpoint'] == published['setpoint']
    r = BagReader(bag)
    assert r.topics['/joint_states'].count == published['joint_states']
    assert r.topics['/analysis/phase_lag'].count >= 1
    # split into a file per second of recording (max_bag_duration), nothing lost at a split
    assert len(info['relative_file_paths']) >= 4 and len(r.files) == len(
        info['relative_file_paths'])
    # offline analysis of the same bag agrees with the online figure
    assert analyze_bag([str(bag), '--json', str(tmp_path / 'a.json')]) == 0
    s = json.loads((tmp_path / 'a.json').read_text())['analysis']['sine']
    assert s['phase_lag_deg'] == pytest.approx(LAG_DEG, abs=0.2)
    assert s['phase_lag_deg'] == pytest.approx(lags[-1], abs=0.2)
    assert s['gear_lag_deg'] == pytest.approx(GEAR_LAG_DEG, abs=0.2)


def test_unwritable_bag_path_reports_error_and_keeps_analysing(ros_env, tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    node = subprocess.Popen(
        [sys.executable, '-m', 'swg_actuator.nodes.analyzer_node', '--ros-args',
         '-p', f'bag_path:={blocker}/bag', '-p', 'publish_rate:=5.0'],
        env=ros_env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Node('analyzer_test_probe2')
    diags = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    try:
        deadline = time.monotonic() + 30
        while not diags and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.1)
    finally:
        rc = _stop(node, signal.SIGTERM)
        probe.destroy_node()
    assert diags, node.stdout.read()
    rec = next(s for s in diags[-1].status if s.name.endswith('recorder'))
    ana = next(s for s in diags[-1].status if s.name.endswith('analysis'))
    assert rec.level == b'\x02'
    assert rec.message.startswith('not recording: cannot create bag')
    assert ana.message == 'waiting for setpoint and joint_states'   # analysis still runs
    assert rc == 0


def _recorder_values(diags):
    for arr in reversed(diags):
        for st in arr.status:
            if st.name.endswith('recorder'):
                return st, {kv.key: kv.value for kv in st.values}
    return None, {}


def test_malformed_message_is_counted_skipped_and_recording_goes_on(tmp_path):
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    from sensor_msgs.msg import JointState
    from ros_harness import NodeProcess, Probe
    bag = tmp_path / 'bad'
    probe = Probe('malformed_probe')
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    ana = NodeProcess('analyzer_node', ['-p', f'bag_path:={bag}', '-p', 'publish_rate:=5.0',
                                        '-p', 'topics:=[joint_states]'], log_dir=tmp_path)
    try:
        pub = probe.node.create_publisher(JointState, 'joint_states', 10)
        probe.spin_until(lambda: _recorder_values(diags)[1].get('publishers /joint_states',
                                                                '0') != '0',
                         60.0, 'analyzer_node discovering the probe')
        good = JointState(name=['input_joint', 'output_joint'], position=[0.0, 0.0],
                          velocity=[0.0, 0.0], effort=[0.0, 0.0])
        # big-endian encapsulation header, inconsistent body (issue 9, item 1)
        bad = b'\x00\x00\x00\x00' + b'\xff' * 20
        for k in range(30):
            good.header.stamp.nanosec = k * 1_000_000
            pub.publish(bad if k in (10, 20) else serialize_message(good))
        probe.spin_until(lambda: _recorder_values(diags)[1].get('recorded /joint_states')
                         == '28', 60.0, '28 recorded joint_states')
        st, vals = _recorder_values(diags)
        assert vals['malformed_skipped /joint_states'] == '2'
        assert st.level == b'\x01' and 'malformed' in st.message
        assert ana.alive()
    finally:
        assert ana.stop() == 0, ana.log()
        probe.close()
    assert 'Traceback' not in ana.log()
    typestore = get_typestore(Stores.ROS2_JAZZY)   # the strict reader reads all of it
    with Reader(bag) as reader:
        n = sum(1 for c, _, raw in reader.messages()
                if typestore.deserialize_cdr(raw, c.msgtype) is not None)
    assert n == 28
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['custom_data']['recorder./joint_states.malformed_skipped'] == '2'


def test_parameter_services_answer_while_an_analysis_runs(tmp_path):
    from ros_harness import NodeProcess, Probe
    probe = Probe('param_latency_probe')
    diags = probe.collect(DiagnosticArray, '/diagnostics')
    # a long window over 1 kHz data makes each analysis slow: tens of ms on a quiet
    # machine, hundreds under load; at 50 Hz they run back to back on their thread
    ana = NodeProcess('analyzer_node', ['-p', 'record:=false', '-p', 'ratio:=80.0',
                                        '-p', 'window_periods:=100.0',
                                        '-p', 'excitation_frequency:=0.5',
                                        '-p', 'publish_rate:=50.0'], log_dir=tmp_path)
    pub = None
    try:
        client = probe.params('analyzer_node')
        pub = subprocess.Popen(
            [sys.executable, str(ROOT / 'test' / 'synthetic_publisher.py'), '--duration', '30',
             '--frequency', '0.5', '--wait', '30'],
            env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT, stdout=subprocess.PIPE,
            text=True)

        def analysis_ms():
            for arr in reversed(diags):
                for st in arr.status:
                    if st.name.endswith('analysis') and st.message.startswith('phase lag'):
                        return float({kv.key: kv.value for kv in st.values}['analysis_ms'])
            return 0.0
        # How slow an analysis is depends on the machine (a quiet one does 30 s of
        # 1 kHz data in tens of ms): wait for the analyses to run, not for a duration.
        probe.spin_until(lambda: analysis_ms() > 10.0, 90.0, 'an analysis of > 10 ms')
        worst = 0.0
        for _ in range(10):
            t0 = time.monotonic()
            assert probe.get_params(client, ['window_periods']) == [100.0]
            worst = max(worst, time.monotonic() - t0)
        assert worst < 1.0, f'parameter get took {worst:.3f} s during {analysis_ms()} ms runs'
        # a refused set changes nothing (the on-set check has no side effect)
        res = probe.set_params(client, ratio=0.0)
        assert not res[0].successful and 'ratio = 0.0 refused' in res[0].reason
        assert probe.get_params(client, ['ratio']) == [80.0]
    finally:
        if pub is not None:
            pub.kill()
        assert ana.stop() == 0, ana.log()
        probe.close()


def _blas_after_import(env):
    code = ('import os, swg_actuator.nodes.analyzer_node\n'
            'print(os.environ.get("OPENBLAS_NUM_THREADS"), len(os.listdir("/proc/self/task")))')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    value, threads = out.stdout.split()
    return value, int(threads)


def test_analyzer_runs_openblas_on_one_thread_unless_the_user_chose():
    # OpenBLAS's idle worker spun 18 % of a core after each analysis, as much as the
    # recorder thread: the node starts with one BLAS thread
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    one = _blas_after_import(env)
    two = _blas_after_import(dict(env, OPENBLAS_NUM_THREADS='2'))
    assert one[0] == '1' and two[0] == '2'
    assert one[1] < two[1]


def test_analysis_status_names_its_window_by_exact_header_stamps():
    """The status's window stamps are the samples' own stamps, to the nanosecond.

    An epoch stamp as a float keeps ~0.2 µs; the window must be cuttable from a bag
    exactly, so it goes out as ``<sec>.<nanosec>`` text counted from the first sample.
    """
    import numpy as np

    from swg_actuator.analysis.online import OnlineAnalyzer
    from swg_actuator.analysis.worker import AnalysisWorker
    from swg_actuator.nodes.analyzer_support import analysis_status
    from swg_actuator.stamps import text_to_ns

    t0_ns, f = 1_765_800_000_123_456_789, 2.0
    worker = AnalysisWorker(OnlineAnalyzer(window_periods=4, excitation_frequency=f))
    for k in range(3001):                       # 3 s at 1 kHz, the last sample at t0 + 3 s
        t = k * 1e-3
        worker.add_setpoint(t0_ns + k * 1_000_000, np.sin(2 * np.pi * f * t))
        worker.add_state(t0_ns + k * 1_000_000, 0.0, np.sin(2 * np.pi * f * t - 0.1))
    outcome = worker.run_once()
    assert outcome.stamp0_ns == t0_ns
    vals = {kv.key: kv.value for kv in analysis_status(outcome, 80.0).values}
    # 4 periods of 0.5 s (the ring gives 2.1 s, trimmed to whole periods) ending at the
    # last sample
    assert text_to_ns(vals['window_end_stamp']) == t0_ns + 3_000_000_000
    assert text_to_ns(vals['window_start_stamp']) == t0_ns + 1_000_000_000
    assert vals['periods'] == '4'
    assert abs(float(vals['phase_lag_deg']) - np.degrees(0.1)) < 1e-3
