"""Bag reader: rosbag2-written fixtures, schema text as rosbag2 writes it, clear errors."""

from pathlib import Path
import shutil

import pytest

from swg_actuator.bag import schema
from swg_actuator.bag.reader import BagError, BagReader

FIXTURES = Path('/work/shared/fixtures/rosbag2')
needs_fixtures = pytest.mark.skipif(not FIXTURES.is_dir(), reason='fixture bags not present')


@needs_fixtures
def test_talker_fixture_topics_counts_and_every_message():
    r = BagReader(FIXTURES / 'talker')
    assert {n: (t.type, t.count) for n, t in r.topics.items()} == {
        '/topic': ('std_msgs/msg/String', 10), '/rosout': ('rcl_interfaces/msg/Log', 10),
        '/parameter_events': ('rcl_interfaces/msg/ParameterEvent', 0)}
    msgs = list(r.messages())
    assert len(msgs) == 20 == r.message_count
    data = [m.message.data for m in msgs if m.topic == '/topic']
    assert data == [f'Hello, world! {i}' for i in range(10)]
    logs = [m.message for m in msgs if m.topic == '/rosout']
    assert all(lg.name and lg.msg for lg in logs)
    assert r.duration_s == pytest.approx(4.531096768, abs=1e-9)


@needs_fixtures
def test_cdr_test_fixture_decodes_arrays_and_basic_types():
    r = BagReader(FIXTURES / 'cdr_test')
    assert {n: t.count for n, t in r.topics.items()} == {'/test_topic': 3, '/array_topic': 4}
    msgs = list(r.messages(['/array_topic']))
    assert len(msgs) == 4
    a = msgs[0].message
    assert list(a.int32_values_default) == [0, 2147483647, -2147483648]
    assert list(a.string_values_default) == ['', 'max value', 'min value']
    basic = [m.message for m in r.messages(['/test_topic'])]
    assert len(basic) == 3 and all(hasattr(b, 'float64_value') for b in basic)


@needs_fixtures
def test_schema_builder_reproduces_rosbag2_schema_text(tmp_path, monkeypatch):
    """Split rosbag2's stored Arrays schema into .msg files; rebuilding must give it back."""
    from mcap.reader import make_reader
    with open(FIXTURES / 'cdr_test' / 'cdr_test_0.mcap', 'rb') as fh:
        s = make_reader(fh).get_summary()
    stored = next(x for x in s.schemas.values() if x.name == 'test_msgs/msg/Arrays')
    text = stored.data.decode()
    sep = '\n' + '=' * 80 + '\n'
    parts = text.split(sep)
    msg_dir = tmp_path / 'share' / 'test_msgs' / 'msg'
    msg_dir.mkdir(parents=True)
    (msg_dir / 'Arrays.msg').write_text(parts[0])
    for part in parts[1:]:
        header, body = part.split('\n', 1)
        (msg_dir / (header.split('/')[-1] + '.msg')).write_text(body)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    for f in (schema._text, schema.message_definition):
        f.cache_clear()
    try:
        assert schema.message_definition('test_msgs/msg/Arrays') == text
    finally:
        for f in (schema._text, schema.message_definition):
            f.cache_clear()


def test_missing_path(tmp_path):
    with pytest.raises(BagError, match=r'^bag not found: .*nope$'):
        BagReader(tmp_path / 'nope')


def test_empty_file_and_empty_dir(tmp_path):
    (tmp_path / 'e').mkdir()
    with pytest.raises(BagError, match='no metadata.yaml and no .mcap file'):
        BagReader(tmp_path / 'e')
    f = tmp_path / 'e' / 'x.mcap'
    f.write_bytes(b'')
    with pytest.raises(BagError, match=r'is empty \(0 bytes\)'):
        BagReader(tmp_path / 'e')


def test_non_mcap_file(tmp_path):
    f = tmp_path / 'x.mcap'
    f.write_bytes(b'SQLite format 3\x00' + bytes(100))
    with pytest.raises(BagError, match='is not an MCAP file'):
        BagReader(f)
    bad_meta = tmp_path / 'm'
    bad_meta.mkdir()
    (bad_meta / 'metadata.yaml').write_text('just: [text')
    with pytest.raises(BagError, match='is not rosbag2 metadata'):
        BagReader(bad_meta)


@needs_fixtures
def test_truncated_file_names_the_recover_command(tmp_path):
    src = FIXTURES / 'talker' / 'talker.mcap'
    data = src.read_bytes()
    (tmp_path / 't').mkdir()
    shutil.copy(FIXTURES / 'talker' / 'metadata.yaml', tmp_path / 't' / 'metadata.yaml')
    (tmp_path / 't' / 'talker.mcap').write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match='truncated .*swg_actuator.bag.recover'):
        BagReader(tmp_path / 't')
    (tmp_path / 't' / 'talker.mcap').write_bytes(data[:5])
    with pytest.raises(BagError, match='truncated'):
        BagReader(tmp_path / 't')


@needs_fixtures
def test_required_topics_error_lists_what_is_there():
    r = BagReader(FIXTURES / 'talker')
    assert r.require('topic') == ['/topic']
    with pytest.raises(BagError, match=r'has no topic joint_states \(topics: /parameter_events'):
        r.require('topic', 'joint_states')


def _one_topic_bag(path, payloads):
    from swg_actuator.bag.writer import BagWriter
    with BagWriter(path) as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for i, data in enumerate(payloads):
            w.write('/joint_states', data, 1_000 + i)
    return path


def test_undecodable_messages_are_counted_per_topic_not_fatal(tmp_path):
    # a JointState with no stamp, no names, no arrays: 4-byte header + 4+4+4 (stamp, frame
    # id length 1 + NUL, padding) + four empty sequences
    ok = (b'\x00\x01\x00\x00' + bytes(8) + b'\x01\x00\x00\x00\x00' + bytes(3)
          + bytes(16))
    big_endian = b'\x00\x00\x00\x00' + bytes(range(1, 21))      # 24 bytes, body inconsistent
    r = BagReader(_one_topic_bag(tmp_path / 'b', [ok, big_endian, ok[:9], ok]))
    msgs = list(r.messages())
    assert len(msgs) == 2 and all(list(m.message.name) == [] for m in msgs)
    assert r.undecodable == {'/joint_states': 2}
    assert r.undecodable_errors['/joint_states'].startswith('error: unpack_from')
    assert [m.log_time_ns for m in r.messages()] == [1000, 1003]   # counts reset per pass
    assert r.undecodable == {'/joint_states': 2}


def test_metadata_path_escaping_the_bag_is_refused(tmp_path):
    (tmp_path / 'b').mkdir()
    (tmp_path / 'b' / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  relative_file_paths: [../secret.mcap]\n')
    (tmp_path / 'secret.mcap').write_bytes(b'\x89MCAP0\r\n' + bytes(100))
    with pytest.raises(BagError, match=r"entry '../secret.mcap' refused: it points outside"):
        BagReader(tmp_path / 'b')


def test_magic_only_file_is_truncated(tmp_path):
    f = tmp_path / 'x.mcap'
    f.write_bytes(b'\x89MCAP0\r\n')
    with pytest.raises(BagError, match=r'is truncated \(8 bytes, a complete MCAP has at least'):
        BagReader(f)
