"""Patched pre-serialized messages decode to the intended message; raw JointState parsing.

Bytes are compared after decoding: rosidl's serializer leaves its alignment
padding uninitialised, so two serializations of one message may differ there.
"""

import math

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from swg_actuator.nodes.raw_message import RawMessage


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
        assert len(data) == len(serialize_message(msg))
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
    from swg_actuator.nodes.raw_message import parse_joint_state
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
    from swg_actuator.nodes.raw_message import parse_joint_state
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


def test_parse_joint_state_big_endian_goes_through_rosidl():
    from swg_actuator.nodes.raw_message import parse_joint_state
    data = _big_endian_joint_state(12, 34, 'f', ['input_joint', 'out'],
                                   [1.5, -2.0], [], [0.25])
    v = parse_joint_state(data)
    assert v == (12_000_000_034, ('input_joint', 'out'), (1.5, -2.0), (), (0.25,))
