"""Patched pre-serialized messages are canonical CDR; raw JointState parsing takes any bytes.

``serialize_message`` is no byte-for-byte reference: it sizes its buffer by
Fast-CDR's estimate (8 bytes too long after an empty float64 sequence) and leaves
alignment padding uninitialised.  The references here are what ``publish(msg)``
puts on the wire and the strict, independent serializer of ``rosbags``.
"""

import math

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from swg_actuator.analysis.latency import stamp_to_ns
from swg_actuator.nodes.controller_node import command_message
from swg_actuator.nodes.raw_message import (cdr_layout, joint_state_message, JointStateLayout,
                                            parse_joint_state, RawMessage, strict_joint_state)
from swg_actuator.nodes.setpoint_node import setpoint_message


def _joint_state(names):
    return RawMessage(JointState(name=list(names)), stamp=lambda m: m.header.stamp,
                      sequences=[(lambda m, v: setattr(m, 'position', v), len(names)),
                                 (lambda m, v: setattr(m, 'velocity', v), len(names)),
                                 (lambda m, v: setattr(m, 'effort', v), len(names))])


@pytest.mark.parametrize('names', [('input_joint', 'output_joint'), ('a',),
                                   ('motor', 'output_joint_with_a_longer_name', 'x')])
def test_joint_state_bytes_decode_to_the_message(names):
    raw = _joint_state(names)
    rng = np.random.default_rng(len(names))
    n = len(names)
    for _ in range(50):
        sec, nsec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
        vals = list(rng.normal(size=3 * n) * 10.0 ** rng.integers(-12, 12))
        msg = JointState(name=list(names), position=vals[:n], velocity=vals[n:2 * n],
                         effort=vals[2 * n:])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        data = raw.pack(sec, nsec, *vals)
        assert deserialize_message(data, JointState) == msg
    # Special values survive too (the node never publishes them, but bytes are bytes).
    out = deserialize_message(raw.pack(0, 0, *([math.inf, -0.0] + [0.0] * (3 * n - 2))),
                              JointState)
    flat = list(out.position) + list(out.velocity)
    assert flat[0] == math.inf and math.copysign(1, flat[1]) < 0


def test_stamped_torque_deflection_and_clock():
    w = WrenchStamped()
    w.header.frame_id = 'output_joint'
    raw = RawMessage(w, stamp=lambda m: m.header.stamp,
                     setters=[lambda m, v: setattr(m.wrench.torque, 'z', v)])
    w.header.stamp.sec, w.header.stamp.nanosec, w.wrench.torque.z = 7, 8, -12.5
    assert deserialize_message(raw.pack(7, 8, -12.5), WrenchStamped) == w

    d = Vector3Stamped()
    d.header.frame_id = 'output_joint'
    raw = RawMessage(d, stamp=lambda m: m.header.stamp, setters=[
        lambda m, v: setattr(m.vector, 'x', v), lambda m, v: setattr(m.vector, 'y', v),
        lambda m, v: setattr(m.vector, 'z', v)])
    d.header.stamp.sec, d.header.stamp.nanosec = 1, 2
    d.vector.x, d.vector.y, d.vector.z = 1e-3, -2e-4, 1.0
    assert deserialize_message(raw.pack(1, 2, 1e-3, -2e-4, 1.0), Vector3Stamped) == d

    raw = RawMessage(Clock(), stamp=lambda m: m.clock)
    c = Clock()
    c.clock.sec, c.clock.nanosec = 12, 345
    assert deserialize_message(raw.pack(12, 345), Clock) == c


def test_wrong_value_count_is_refused():
    raw = _joint_state(('a', 'b'))
    with pytest.raises(ValueError, match='6 values expected, got 5'):
        raw.pack(0, 0, *[0.0] * 5)


@pytest.mark.parametrize('frame', ['', 'a', 'abc', 'base_link_long_frame'])
def test_parse_joint_state_reads_what_rosidl_wrote(frame):
    rng = np.random.default_rng(len(frame))
    for n_names in range(4):
        for n_values in {0, n_names, 3}:
            names = ['j' * int(k) for k in rng.integers(1, 9, size=n_names)]
            msg = JointState(name=names, position=list(rng.normal(size=n_values)),
                             velocity=list(rng.normal(size=max(n_values - 1, 0))),
                             effort=[float('nan')] * n_values)
            msg.header.frame_id = frame
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000, 123_456_789
            v = parse_joint_state(serialize_message(msg))
            assert v.stamp_ns == 1_700_000_000_123_456_789
            assert v.name == tuple(names)
            assert v.position == tuple(msg.position)
            assert v.velocity == tuple(msg.velocity)
            assert len(v.effort) == n_values and all(math.isnan(x) for x in v.effort)


def test_parse_joint_state_refuses_truncated_data():
    # Content ends at byte 60 (name, two empty arrays, 2 efforts at 44..60);
    # serialize_message may append slack beyond it.
    data = serialize_message(JointState(name=['a'], effort=[1.0, 2.0]))
    for cut in (3, 10, 20, 30, 50):
        with pytest.raises(ValueError, match='malformed JointState'):
            parse_joint_state(data[:cut])


def _big_endian_joint_state(sec, nsec, frame, names, *arrays):
    """XCDR1 big-endian JointState, built by hand (Fast DDS on x86 never writes one)."""
    import struct
    out = bytearray(b'\x00\x00\x00\x00') + struct.pack('>iI', sec, nsec)

    def align(n):
        out.extend(bytes(-(len(out) - 4) % n))

    def string(s):
        align(4)
        b = s.encode() + b'\x00'
        out.extend(struct.pack('>I', len(b)) + b)
    string(frame)
    align(4)
    out.extend(struct.pack('>I', len(names)))
    for n in names:
        string(n)
    for values in arrays:
        align(4)
        out.extend(struct.pack('>I', len(values)))
        if values:
            align(8)
            out.extend(struct.pack(f'>{len(values)}d', *values))
    return bytes(out)


def test_parse_joint_state_reads_big_endian():
    data = _big_endian_joint_state(12, 34, 'f', ['input_joint', 'out'],
                                   [1.5, -2.0], [], [0.25])
    v = parse_joint_state(data)
    assert v == (12_000_000_034, ('input_joint', 'out'), (1.5, -2.0), (), (0.25,))


# -- canonical length: what publish(msg) sends and strict readers accept (issue 9, item 5) --

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _stamped(msg, frame, *setters):
    msg.header.frame_id = frame
    return RawMessage(msg, stamp=lambda m: m.header.stamp, setters=setters)


def _published():
    """(name, RawMessage, ros type name, values -> equal rosidl message) of every node message."""
    def js(names, fields, values):
        m = JointState(name=list(names))
        k = 0
        for f in fields:
            setattr(m, f, values[k:k + len(names)])
            k += len(names)
        return m

    def wrench(frame):
        def build(values):
            m = WrenchStamped()
            m.header.frame_id = frame
            m.wrench.torque.z = values[0]
            return m
        return build

    def deflection(values):
        m = Vector3Stamped()
        m.header.frame_id = 'output_joint'
        m.vector.x, m.vector.y, m.vector.z = values
        return m

    torque_z = (lambda m, v: setattr(m.wrench.torque, 'z', v))
    sim_js = _joint_state(('input_joint', 'output_joint'))
    return [
        ('joint_states', sim_js, 'sensor_msgs/msg/JointState', 6,
         lambda v: js(('input_joint', 'output_joint'), ('position', 'velocity', 'effort'), v)),
        ('joint_commands', command_message('input_joint'), 'sensor_msgs/msg/JointState', 1,
         lambda v: js(('input_joint',), ('effort',), v)),
        ('setpoint', setpoint_message('output_joint'), 'sensor_msgs/msg/JointState', 2,
         lambda v: js(('output_joint',), ('position', 'velocity'), v)),
        ('gear_torque', _stamped(WrenchStamped(), 'output_joint', torque_z),
         'geometry_msgs/msg/WrenchStamped', 1, wrench('output_joint')),
        ('motor_torque', _stamped(WrenchStamped(), 'input_joint', torque_z),
         'geometry_msgs/msg/WrenchStamped', 1, wrench('input_joint')),
        ('deflection', _stamped(Vector3Stamped(), 'output_joint',
                                *(lambda m, v, a=a: setattr(m.vector, a, v) for a in 'xyz')),
         'geometry_msgs/msg/Vector3Stamped', 3, deflection),
        ('clock', RawMessage(Clock(), stamp=lambda m: m.clock), 'rosgraph_msgs/msg/Clock', 0,
         lambda v: Clock()),
    ]


def _set_stamp(msg, sec, nsec):
    st = msg.clock if isinstance(msg, Clock) else msg.header.stamp
    st.sec, st.nanosec = sec, nsec
    return msg


def test_published_messages_are_canonical_cdr_for_a_strict_reader():
    rng = np.random.default_rng(9)
    for name, raw, typename, n, build in _published():
        for _ in range(20):
            vals = [float(x) for x in rng.normal(size=n) * 10.0 ** rng.integers(-9, 9)]
            sec, nsec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
            data = raw.pack(sec, nsec, *vals)
            msg = _set_stamp(build(vals), sec, nsec)
            assert len(data) == cdr_layout(msg)[0], name
            decoded = TYPESTORE.deserialize_cdr(data, typename)   # strict: no trailing bytes
            # rosbags' own serializer writes the canonical form with zero padding.
            assert TYPESTORE.serialize_cdr(decoded, typename) == data, name
            assert deserialize_message(data, type(msg)) == msg, name


def test_joint_commands_and_setpoint_have_the_length_publish_sends():
    """The 68-byte form (serialize_message's buffer) is refused by rosbags; 60 is on the wire."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ros_harness import Probe
    probe = Probe('raw_message_wire_probe')
    try:
        qos = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
        wire = []
        probe.node.create_subscription(JointState, 'raw_length_check',
                                       lambda b: wire.append(bytes(b)), qos, raw=True)
        pub = probe.node.create_publisher(JointState, 'raw_length_check', qos)
        probe.spin_until(lambda: pub.get_subscription_count() >= 1, 20.0, 'loopback match')
        cases = [(command_message('input_joint'), JointState(name=['input_joint'], effort=[2.5])),
                 (setpoint_message('output_joint'),
                  JointState(name=['output_joint'], position=[0.1], velocity=[-0.2])),
                 (_joint_state(('input_joint', 'output_joint')),
                  JointState(name=['input_joint', 'output_joint'], position=[1.0, 2.0],
                             velocity=[3.0, 4.0], effort=[5.0, 6.0]))]
        for _, msg in cases:
            pub.publish(msg)
        probe.spin_until(lambda: len(wire) >= len(cases), 20.0, 'the typed messages')
    finally:
        probe.close()
    for (raw, msg), sent in zip(cases, wire):
        assert len(raw.template) == len(sent) == cdr_layout(msg)[0]
    assert [len(b) for b in wire] == [60, 80, 132]
    # What serialize_message returns for the command is longer, and strict readers refuse it.
    long_form = bytes(serialize_message(cases[0][1]))
    if len(long_form) > len(wire[0]) + 3:
        with pytest.raises(Exception, match='size mismatch'):
            TYPESTORE.deserialize_cdr(long_form, 'sensor_msgs/msg/JointState')


def test_cdr_layout_matches_rosbags_for_random_joint_states():
    types = TYPESTORE.types
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = [int(x) for x in rng.integers(0, 4, size=4)]
        names = ['j' * int(k) for k in rng.integers(1, 9, size=n[0])]
        frame = 'f' * int(rng.integers(0, 7))
        arrays = [rng.normal(size=k) for k in n[1:]]
        msg = JointState(name=names, position=list(arrays[0]), velocity=list(arrays[1]),
                         effort=list(arrays[2]))
        msg.header.frame_id = frame
        header = types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id=frame)
        ref = TYPESTORE.serialize_cdr(types['sensor_msgs/msg/JointState'](
            header=header, name=names, position=arrays[0], velocity=arrays[1],
            effort=arrays[2]), 'sensor_msgs/msg/JointState')
        assert cdr_layout(msg)[0] == len(ref), (names, frame, n)


# -- any bytes from the wire: ValueError or a consistent view, nothing else (issue 9, item 1) --

def _rosbags_view(data):
    """Return the strict reader's decode of ``data`` as a view tuple, or None."""
    try:
        m = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
    except Exception:  # noqa: BLE001 - any refusal of the reference decoder
        return None
    st = m.header.stamp
    return (stamp_to_ns(st), tuple(m.name), tuple(m.position),
            tuple(m.velocity), tuple(m.effort))


def _same(a, b):
    """Equal views, NaN equal to NaN (random bytes make NaNs with any payload)."""
    if a[:2] != b[:2]:
        return False
    return all(len(x) == len(y) and all(p == q or (p != p and q != q) for p, q in zip(x, y))
               for x, y in zip(a[2:], b[2:]))


def _check_view(v, data):
    assert isinstance(v.stamp_ns, int) and 0 <= v.stamp_ns % 1_000_000_000 < 10**9
    assert all(isinstance(n, str) for n in v.name)
    assert all(isinstance(x, float) for arr in v[2:] for x in arr)
    # No array longer than the data could hold: nothing was invented.
    assert sum(len(a) for a in v[2:]) * 8 + sum(len(n) for n in v.name) <= len(data)


def _adversarial_cases(rng):
    """Yield valid messages of both byte orders, then mutated ones: the strings to throw."""
    valid = []
    for k in range(12):
        names = ['j' * int(n) for n in rng.integers(1, 12, size=k % 4)]
        arrays = [list(rng.normal(size=int(n))) for n in rng.integers(0, 4, size=3)]
        frame = 'f' * (k % 5)
        msg = JointState(name=names, position=arrays[0], velocity=arrays[1], effort=arrays[2])
        msg.header.frame_id = frame
        valid.append(bytes(serialize_message(msg)))
        valid.append(_big_endian_joint_state(k, 1000 * k, frame, names, *arrays))
    huge = [0xFFFFFFFF, 0xFFFFFFFE, 0x7FFFFFFF, 0x80000000, 0x10000000, 1 << 20, 0]
    for data in valid:
        yield data
        for cut in range(0, len(data), 3):                   # every truncation
            yield data[:cut]
        for at in range(4, len(data) - 3, 4):                # absurd counts/lengths anywhere
            for value in huge:
                for order in '<>':
                    b = bytearray(data)
                    b[at:at + 4] = value.to_bytes(4, 'little' if order == '<' else 'big')
                    yield bytes(b)
        for _ in range(40):                                  # random byte and bit damage
            b = bytearray(data)
            for _ in range(int(rng.integers(1, 4))):
                i = int(rng.integers(0, len(b)))
                b[i] = int(rng.integers(0, 256)) if rng.random() < 0.5 else b[i] ^ (
                    1 << int(rng.integers(0, 8)))
            yield bytes(b)
        b = bytearray(data)                                  # invalid UTF-8 in the names
        for i in range(len(b)):
            if b[i] == ord('j'):
                b[i] = 0xFF
                break
        yield bytes(b)
    for n in range(300):                                     # noise behind each header
        head = [b'\x00\x01\x00\x00', b'\x00\x00\x00\x00', b'\x00\x03\x00\x00',
                bytes(rng.integers(0, 256, size=4, dtype=np.uint8))][n % 4]
        yield head + bytes(rng.integers(0, 256, size=int(rng.integers(0, 120)),
                                        dtype=np.uint8))
    # The issue's case: 24 bytes, big-endian header, counts that overrun the body.
    yield (b'\x00\x00\x00\x00' + (1).to_bytes(4, 'big') + (2).to_bytes(4, 'big')
           + (1).to_bytes(4, 'big') + b'\x00\x00\x00\x00' + (0xFFFFFFF0).to_bytes(4, 'big'))
    yield memoryview(valid[0])
    yield bytearray(valid[1])


def test_parse_joint_state_raises_only_value_error_on_any_bytes():
    rng = np.random.default_rng(20261215)
    n_cases = n_views = n_agree = 0
    for data in _adversarial_cases(rng):
        n_cases += 1
        try:
            v = parse_joint_state(data)
        except ValueError as exc:
            assert str(exc).startswith('malformed JointState: ') and '\n' not in str(exc)
            ref = _rosbags_view(bytes(data))
            if ref is not None:
                # Where the strict reader takes what this parser refuses, the reason is
                # one of the two rules it does not check.
                assert 'NUL-terminated' in str(exc) or 'nanosec' in str(exc), (exc, ref)
            continue
        n_views += 1
        _check_view(v, bytes(data))
        ref = _rosbags_view(bytes(data))
        if ref is not None:
            assert _same(tuple(v), ref), (bytes(data).hex(), v, ref)
            n_agree += 1
    assert n_cases > 5000 and n_views > 100 and n_agree > 50, (n_cases, n_views, n_agree)


def test_parse_joint_state_refuses_the_issue_cases_with_a_reason():
    ok = serialize_message(JointState(name=['input_joint'], effort=[1.0]))
    be = _big_endian_joint_state(1, 2, '', ['a'], [], [], [1.0])
    cases = {
        'encapsulation 0003': b'\x00\x03' + bytes(ok)[2:],
        'name count 4294967295': bytes(ok)[:20] + b'\xff\xff\xff\xff' + bytes(ok)[24:],
        'effort count 4294967295': bytes(ok)[:48] + b'\xff\xff\xff\xff' + bytes(ok)[52:],
        'not UTF-8': bytes(ok)[:28] + b'\xff' + bytes(ok)[29:],
        'nanosec = 4294967295': bytes(ok)[:8] + b'\xff\xff\xff\xff' + bytes(ok)[12:],
        'frame_id length 16777216': be[:12] + (1 << 24).to_bytes(4, 'big') + be[16:],
    }
    for why, data in cases.items():
        with pytest.raises(ValueError, match=why):
            parse_joint_state(data)


@pytest.mark.parametrize('names', [['a'], ['joint_1', 'joint_22', 'j3'],
                                   [f'j{k}' for k in range(7)]])
def test_bound_packer_equals_pack_and_follows_the_array(names):
    raw = joint_state_message(names)
    values = np.zeros(3 * len(names))
    pack = raw.bind(values)
    rng = np.random.default_rng(len(names))
    for _ in range(5):
        values[:] = rng.normal(size=values.size)
        sec, nsec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        data = pack(sec, nsec)
        assert data == raw.pack(sec, nsec, *values)
        msg = deserialize_message(data, JointState)
        assert list(msg.position) + list(msg.velocity) + list(msg.effort) == list(values)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nsec)


def test_bound_packer_refuses_a_wrong_array():
    raw = joint_state_message(['a', 'b'])
    with pytest.raises(ValueError, match='6 float64 values expected'):
        raw.bind(np.zeros(5))
    with pytest.raises(ValueError, match='6 float64 values expected'):
        raw.bind(np.zeros(6, dtype=np.float32))


def test_a_remembered_layout_reads_commands_as_parse_joint_state_does():
    # the loops' inputs go through JointStateLayout(): the same answers as
    # parse_joint_state, trailing bytes ignored as Fast-CDR does, the names kept as
    # one tuple; a change of layout is learnt again, garbage still refused
    layout = JointStateLayout()
    first = None
    for k in range(4):
        msg = JointState(name=['joint_1', 'joint_2'], position=[0.1 * k, -0.2],
                         velocity=[1.0, 2.0 * k])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 1000 * k
        raw = serialize_message(msg) + b'\0' * 8
        got = layout(raw)
        assert got == parse_joint_state(raw)
        first = first or got.name
        assert got.name is first                      # read at the remembered offsets
    other = serialize_message(JointState(name=['joint_3'], effort=[4.0]))
    assert layout(other) == parse_joint_state(other)
    with pytest.raises(ValueError):
        layout(other[:-9])                            # the effort value cut off
    with pytest.raises(ValueError, match='ends at'):
        JointStateLayout(strict_joint_state)(raw)     # a bag must not hold trailing bytes
