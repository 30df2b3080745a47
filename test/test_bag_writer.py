"""Bag writer: read back by rosbags (independent) and our reader; metadata; SIGKILL safety."""

import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores
import yaml

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from swg_actuator.bag.reader import BagError, BagReader
from swg_actuator.bag.writer import BagWriteError, BagWriter

ROOT = Path(__file__).resolve().parents[1]


def joint_state(i):
    m = JointState(name=['input_joint', 'output_joint'], position=[0.001 * i, -0.5 * i],
                   velocity=[1.0, 2.0], effort=[0.25 * i, 3.0])
    m.header.stamp.sec, m.header.stamp.nanosec = 100 + i // 1000, (i % 1000) * 1_000_000
    return m


def write_sample_bag(path, n=1500, compression='zstd'):
    with BagWriter(path, compression=compression) as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_topic('/gear_torque', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('/analysis/phase_lag', 'std_msgs/msg/Float64')
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        for i in range(n):
            t = 1_700_000_000_000_000_000 + i * 1_000_000
            w.write('/joint_states', serialize_message(joint_state(i)), t)
            if i % 10 == 0:
                ws = WrenchStamped()
                ws.wrench.torque.z = -1.5 * i
                w.write('/gear_torque', serialize_message(ws), t + 1)
            if i % 500 == 0:
                w.write('/analysis/phase_lag', serialize_message(Float64(data=i / 7.0)), t + 2)
                d = DiagnosticArray(status=[DiagnosticStatus(
                    name='x', message=f'm{i}', level=DiagnosticStatus.WARN,
                    values=[KeyValue(key='k', value=str(i))])])
                w.write('/diagnostics', serialize_message(d), t + 3)
    return {'/joint_states': n, '/gear_torque': (n + 9) // 10,
            '/analysis/phase_lag': (n + 499) // 500, '/diagnostics': (n + 499) // 500}


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_rosbags_reads_identical_values_and_counts(tmp_path, compression):
    bag = tmp_path / 'b'
    counts = write_sample_bag(bag, compression=compression)
    ts = get_typestore(Stores.ROS2_JAZZY)
    seen = {k: 0 for k in counts}
    with RosbagsReader(bag) as r:
        assert {c.topic: c.msgcount for c in r.connections} == counts
        for conn, _, raw in r.messages():
            m = ts.deserialize_cdr(raw, conn.msgtype)
            i = seen[conn.topic]
            if conn.topic == '/joint_states':
                assert list(m.name) == ['input_joint', 'output_joint']
                assert list(m.position) == [0.001 * i, -0.5 * i]
                assert list(m.effort) == [0.25 * i, 3.0]
                assert (m.header.stamp.sec, m.header.stamp.nanosec) == \
                    (100 + i // 1000, (i % 1000) * 1_000_000)
            elif conn.topic == '/gear_torque':
                assert m.wrench.torque.z == -1.5 * 10 * i
            elif conn.topic == '/analysis/phase_lag':
                assert m.data == 500 * i / 7.0
            else:
                assert m.status[0].message == f'm{500 * i}'
                assert m.status[0].level == DiagnosticStatus.WARN[0]
            seen[conn.topic] += 1
    assert seen == counts
    # our reader agrees
    ours = BagReader(bag)
    assert {n: t.count for n, t in ours.topics.items()} == counts
    pos = [m.message.position[1] for m in ours.messages(['/joint_states'])]
    assert pos == [-0.5 * i for i in range(counts['/joint_states'])]


def test_metadata_yaml_is_rosbag2_v9_with_counts(tmp_path):
    bag = tmp_path / 'meta'
    counts = write_sample_bag(bag, n=1000)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['meta_0.mcap']
    assert info['message_count'] == sum(counts.values())
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == counts
    js = next(t['topic_metadata'] for t in info['topics_with_message_count']
              if t['topic_metadata']['name'] == '/joint_states')
    assert js['type_description_hash'].startswith('RIHS01_')
    assert js['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert info['starting_time']['nanoseconds_since_epoch'] == 1_700_000_000_000_000_000
    assert info['duration']['nanoseconds'] == 999 * 1_000_000   # last: joint_states i=999
    assert info['files'][0]['message_count'] == info['message_count']


def test_refuses_existing_bag_and_unknown_type(tmp_path):
    write_sample_bag(tmp_path / 'x', n=10)
    with pytest.raises(BagWriteError, match='exists and is not an empty directory'):
        BagWriter(tmp_path / 'x')
    with BagWriter(tmp_path / 'y') as w:
        with pytest.raises(BagWriteError, match='no .msg file'):
            w.add_topic('/z', 'nonexistent_msgs/msg/Nothing')
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.raises(BagWriteError, match='cannot create bag'):
        BagWriter(blocker / 'sub')


WRITER_SCRIPT = r'''
import sys, time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from swg_actuator.bag.writer import BagWriter
w = BagWriter(sys.argv[1], flush_interval=0.5)
w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
m = JointState(name=['input_joint', 'output_joint'], position=[0.0, 0.0])
t0 = time.monotonic()
i = 0
while True:
    m.position = [float(i), 0.0]
    w.write('/joint_states', serialize_message(m), time.time_ns())
    i += 1
    if i % 100 == 0:
        print(i, flush=True)
    time.sleep(max(0.0, t0 + i * 1e-3 - time.monotonic()))
'''


def test_sigkill_loses_at_most_about_one_second(tmp_path):
    bag = tmp_path / 'killed'
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, '-c', WRITER_SCRIPT, str(bag)],
                            stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    written = 0
    try:
        for line in proc.stdout:
            written = int(line)
            if written >= 2500:     # ≈ 2.5 s at 1 kHz
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert written >= 2500
    with pytest.raises(BagError, match='truncated'):
        BagReader(bag)
    rc = subprocess.run([sys.executable, '-m', 'swg_actuator.bag.recover', str(bag)],
                        capture_output=True, text=True, env=env, cwd=ROOT, timeout=60)
    assert rc.returncode == 0, rc.stderr
    r = BagReader(bag)
    n = r.topics['/joint_states'].count
    assert written - 1000 <= n <= written + 100        # lost ≤ 1 s of 1 kHz data
    values = [m.message.position[0] for m in r.messages()]
    assert values == [float(i) for i in range(n)]       # an intact prefix, nothing garbled
    with RosbagsReader(bag) as rr:                      # the independent reader agrees
        assert rr.message_count == n
    assert (bag / 'killed_0.mcap.truncated').exists()


def _split_bag(bag, n=12_000, **kw):
    w = BagWriter(bag, **kw)
    w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    for i in range(n):
        w.write('/joint_states', serialize_message(joint_state(i)),
                1_700_000_000_000_000_000 + i * 1_000_000)
    return w


def test_split_by_duration_loses_nothing_and_every_reader_reads_all_files(tmp_path):
    # rosbag2's --max-bag-duration: a new storage file every 1 s of log time (12 s here)
    bag = tmp_path / 'split'
    w = _split_bag(bag, max_duration=1.0)
    w.set_custom_data({'recorder.lost_total': '0'})
    w.close()
    assert w.file_count == 12
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [f'split_{k}.mcap' for k in range(12)]
    assert [f['message_count'] for f in meta['files']] == [1000] * 12
    assert meta['message_count'] == 12_000 and meta['custom_data']['recorder.lost_total'] == '0'
    values = [m.message.position[0] for m in BagReader(bag).messages()]
    assert values == [0.001 * i for i in range(12_000)]      # in order, none lost or doubled
    with RosbagsReader(bag) as rr:
        assert rr.message_count == 12_000
        assert sum(1 for _ in rr.messages()) == 12_000


def test_split_by_size_and_splitting_bounds_the_open_files_index(tmp_path):
    w = _split_bag(tmp_path / 'by_size', n=6000, max_size=20_000, flush_interval=0.0)
    # every message closes a chunk here (flush_interval 0): the index that the open MCAP
    # file keeps until its summary is what grows without splitting
    index = len(w._mcap._Writer__chunk_indices)
    w.close()
    assert w.file_count > 3 and index < 6000 / 3
    assert BagReader(tmp_path / 'by_size').topics['/joint_states'].count == 6000
    with pytest.raises(ValueError, match='max_duration = -1'):
        BagWriter(tmp_path / 'bad', max_duration=-1)


def test_recover_keeps_split_files_in_order_and_the_recorders_counts(tmp_path):
    # a killed recorder: 11 complete files and an open one without a footer; recover
    # must list _10 after _9 and keep custom_data (the recorder's honest loss counts)
    bag = tmp_path / 'killed'
    w = _split_bag(bag, n=12_500, max_duration=1.0)
    w.set_custom_data({'recorder./joint_states.missing_in_gaps': '7'})
    w.flush()
    w._write_metadata()
    from swg_actuator.bag.recover import recover
    recover(bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [f'killed_{k}.mcap' for k in range(13)]
    assert meta['custom_data'] == {'recorder./joint_states.missing_in_gaps': '7'}
    assert BagReader(bag).topics['/joint_states'].count == 12_500


def test_the_periodic_metadata_rewrite_holds_the_writer_lock(tmp_path, monkeypatch):
    # the recording thread's split rewrites metadata.yaml through the same temporary
    # file: the executor thread's periodic rewrite, unlocked, raced it and one rename
    # found the file gone ("No such file or directory": the recorder stopped for good)
    import swg_actuator.bag.writer as writer_module
    w = writer_module.BagWriter(tmp_path / 'bag')
    held = []
    real = writer_module.write_metadata

    def checked(bag_dir, meta):
        held.append(w.lock._is_owned())
        real(bag_dir, meta)
    monkeypatch.setattr(writer_module, 'write_metadata', checked)
    w.metadata_interval, w._last_meta = 1e-9, 0.0
    w.maybe_flush()
    w.close()
    assert held and all(held)
