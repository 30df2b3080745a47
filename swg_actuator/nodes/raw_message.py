"""Publish 1 kHz messages as pre-serialized CDR bytes with only the changing fields patched.

At 1 kHz, rclpy's per-message conversion from the Python object to the C message
(lists into sequences, nested headers) and its serialization cost more than the
DDS write itself: filling and publishing a JointState with ``publish(msg)`` took
≈ 18 µs here (no reader), ``publish(bytes)`` of the same message ≈ 5 µs.  The
loop nodes publish messages whose layout never changes between periods (same
joint names, same frame ids), only a stamp and a few float64 values do.  So the
message is serialized once by rosidl's own serializer, the byte offsets of the
changing fields are found, and each period those 8-byte (or 4-byte) slots are
overwritten in place.

The offsets are not computed from CDR alignment rules by hand: the prototype is
serialized with distinctive sentinel values in the fields that change, and each
sentinel must occur exactly once in the bytes, so the layout comes from the
same typesupport that ``publish(msg)`` would use.  ``test_raw_message.py``
checks that the patched bytes decode to the equal message.  (They are not
compared byte for byte with ``serialize_message``: its alignment padding is
uninitialised memory.)
"""

import struct
from typing import Callable, NamedTuple, Sequence

from rclpy.serialization import serialize_message

__all__ = ['RawMessage', 'JointStateView', 'parse_joint_state']

# Sentinels: values no real field of the prototype holds (subnormal-ish doubles
# with distinct mantissas, and an improbable int32/uint32 pair for the stamp).
_SEC = 0x5A5EC0DE
_NSEC = 987_654_321


def _sentinel(k: int) -> float:
    return (k + 1) * 1.234567891234567e-300


class RawMessage:
    """A serialized message with patchable stamp and float64 slots.

    Parameters
    ----------
    prototype : rosidl message
        The message with every constant field set (names, frame ids).
    stamp : callable(msg) -> builtin_interfaces/Time, optional
        Returns the message's stamp field (``lambda m: m.header.stamp``), or None
        for a message without one.
    setters : sequence of callable(msg, float)
        One per float64 slot, storing a value into the prototype (e.g.
        ``lambda m, v: m.wrench.torque.__setattr__('z', v)``).  Sequence fields are
        set as a whole by the caller through ``sequences``.
    sequences : sequence of (callable(msg, list), int)
        Float64 sequence fields of fixed length: setter and length.  Their elements
        become slots after those of ``setters``, in order.

    Examples
    --------
    >>> from geometry_msgs.msg import WrenchStamped
    >>> raw = RawMessage(WrenchStamped(), stamp=lambda m: m.header.stamp,
    ...                  setters=[lambda m, v: setattr(m.wrench.torque, 'z', v)])
    >>> len(raw.pack(1, 2, 3.0)) == len(raw.template)
    True
    """

    def __init__(self, prototype, stamp: Callable = None,
                 setters: Sequence[Callable] = (), sequences: Sequence = ()):
        k = 0
        for set_value in setters:
            set_value(prototype, _sentinel(k))
            k += 1
        for set_sequence, length in sequences:
            set_sequence(prototype, [_sentinel(k + j) for j in range(length)])
            k += length
        if stamp is not None:
            st = stamp(prototype)
            st.sec, st.nanosec = _SEC, _NSEC
        self.template = bytes(serialize_message(prototype))
        self._buf = bytearray(self.template)
        self._slots = [self._find(struct.pack('<d', _sentinel(j)), f'slot {j}')
                       for j in range(k)]
        self._stamp = None
        if stamp is not None:
            sec = self._find(struct.pack('<i', _SEC), 'stamp.sec')
            nsec = self._find(struct.pack('<I', _NSEC), 'stamp.nanosec')
            if nsec != sec + 4:
                raise ValueError('stamp.sec and stamp.nanosec are not adjacent')
            self._stamp = sec
        if self.template[:2] != b'\x00\x01':
            # Encapsulation CDR_LE is what '<' packing assumes.
            raise ValueError(f'unexpected CDR encapsulation {self.template[:4].hex()}')

    def _find(self, pattern: bytes, what: str) -> int:
        at = self.template.find(pattern)
        if at < 0 or self.template.find(pattern, at + 1) >= 0:
            raise ValueError(f'{what}: sentinel found {"no" if at < 0 else "more than one"} '
                             'time(s) in the serialized prototype')
        return at

    def pack(self, sec: int, nanosec: int, *values: float) -> bytes:
        """Return the serialized message with the stamp (s, ns) and the slot values."""
        if len(values) != len(self._slots):
            raise ValueError(f'{len(self._slots)} values expected, got {len(values)}')
        buf = self._buf
        if self._stamp is not None:
            struct.pack_into('<iI', buf, self._stamp, sec, nanosec)
        for at, v in zip(self._slots, values):
            struct.pack_into('<d', buf, at, v)
        return bytes(buf)


class JointStateView(NamedTuple):
    """The fields of a sensor_msgs/JointState the loop nodes read (stamp in ns)."""

    stamp_ns: int
    name: tuple
    position: tuple
    velocity: tuple
    effort: tuple


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def parse_joint_state(data: bytes) -> JointStateView:
    """Decode a serialized sensor_msgs/JointState (CDR) without building the rosidl object.

    Taking a message as bytes and reading it here costs about a fifth of
    rclpy's typed take (≈ 35 µs for a JointState on this machine), which at
    1 kHz is several percent of a core per subscription.  Layout (XCDR1, little
    endian, alignment counted from the end of the 4-byte encapsulation header)::

        int32 sec, uint32 nanosec, string frame_id,
        string[] name, float64[] position, float64[] velocity, float64[] effort

    Big-endian payloads (encapsulation 0x0000) go through ``deserialize_message``.

    Raises
    ------
    ValueError
        Truncated or inconsistent data.
    """
    if data[:2] != b'\x00\x01':
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        m = deserialize_message(data, JointState)
        return JointStateView(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                              tuple(m.name), tuple(m.position), tuple(m.velocity),
                              tuple(m.effort))
    try:
        sec, nsec = _STAMP.unpack_from(data, 4)
        (n,) = _U32.unpack_from(data, 12)
        pos = 16 + n                              # past frame_id (length includes NUL)
        pos += -pos % 4                           # 16 ≡ 0 (mod 4) relative to offset 4
        (count,) = _U32.unpack_from(data, pos)
        pos += 4
        names = []
        for _ in range(count):
            pos += -pos % 4
            (n,) = _U32.unpack_from(data, pos)
            names.append(data[pos + 4:pos + 3 + n].decode())
            pos += 4 + n
        arrays = []
        for _ in range(3):
            pos += -pos % 4
            (count,) = _U32.unpack_from(data, pos)
            pos += 4
            if count:
                pos += -(pos - 4) % 8             # float64 alignment (none for an empty one)
            arrays.append(struct.unpack_from(f'<{count}d', data, pos))
            pos += 8 * count
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f'malformed JointState: {exc}') from exc
    if pos > len(data):
        raise ValueError('malformed JointState: truncated')
    return JointStateView(sec * 1_000_000_000 + nsec, tuple(names), *arrays)
