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
same typesupport that ``publish(msg)`` would use.

Length.  ``serialize_message`` returns a buffer sized by Fast-CDR's *estimate*,
which pads before the elements of every empty float64 sequence as if it held
one: a JointState with ``position = velocity = []`` and one effort comes back as
68 bytes whose last 8 are uninitialised memory, while ``publish(msg)`` puts the
exact 60 on the wire (measured on 2026-12-15 with rclpy 7.1.6 / rmw_fastrtps_cpp
8.4.3).  Strict readers (``rosbags``) refuse the longer form.  So the template is
cut to the canonical XCDR1 length, which :func:`cdr_layout` computes by walking
the message's rosidl introspection (alignment relative to the end of the 4-byte
encapsulation header, no padding for an empty sequence), and its alignment
padding is zeroed, so the bytes equal what an independent CDR serializer writes.
The cut template is decoded once by the typesupport and compared with the
prototype, so a wrong walk cannot go unnoticed.
"""

import struct
from typing import Callable, List, NamedTuple, Sequence, Tuple

import numpy as np

from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser.definition import (AbstractNestedType, AbstractSequence, AbstractString,
                                      AbstractWString, BasicType, NamespacedType)

__all__ = ['joint_state_message', 'RawMessage', 'JointStateView', 'parse_joint_state',
           'strict_joint_state', 'JointStateLayout', 'cdr_layout']

# Sentinels: values no real field of the prototype holds (subnormal-ish doubles
# with distinct mantissas, and an improbable int32/uint32 pair for the stamp).
_SEC = 0x5A5EC0DE
_NSEC = 987_654_321

#: Bytes of each rosidl basic type in CDR (``long double`` and ``wchar`` have no
#: single portable size and occur in no message the nodes publish).
_CDR_SIZE = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1,
             'int16': 2, 'uint16': 2, 'int32': 4, 'uint32': 4, 'float': 4,
             'int64': 8, 'uint64': 8, 'double': 8}


def _sentinel(k: int) -> float:
    return (k + 1) * 1.234567891234567e-300


def cdr_layout(msg) -> Tuple[int, List[Tuple[int, int]]]:
    """Return the canonical XCDR1 length of ``msg`` and its alignment-padding ranges.

    Each primitive of size ``n`` starts at a multiple of ``n`` counted from the end
    of the 4-byte encapsulation header; a string or sequence is a uint32 length
    followed by its elements (a string's length counts its NUL); an empty sequence
    has no element and therefore no padding after its length.

    Parameters
    ----------
    msg : rosidl message
        Any message built from basic types, strings, nested messages, arrays and
        sequences of them (no wide strings).

    Returns
    -------
    length : int
        Bytes, encapsulation header included (what ``publish(msg)`` puts on the wire).
    padding : list of (start, stop)
        Byte ranges (header included) that hold alignment padding.

    Examples
    --------
    >>> from sensor_msgs.msg import JointState
    >>> cdr_layout(JointState(name=['input_joint'], effort=[1.0]))[0]
    60
    """
    pads: List[Tuple[int, int]] = []
    end = _walk(msg, NamespacedType((), type(msg).__name__), 0, pads)
    return 4 + end, [(4 + a, 4 + b) for a, b in pads]


def _align(pos, n, pads):
    pad = -pos % n
    if pad:
        pads.append((pos, pos + pad))
    return pos + pad


def _walk(value, kind, pos, pads):
    if isinstance(kind, BasicType):
        n = _CDR_SIZE.get(kind.typename)
        if n is None:
            raise TypeError(f'CDR size of {kind.typename} is not defined here')
        return _align(pos, n, pads) + n
    if isinstance(kind, AbstractWString):
        raise TypeError('wide strings are not supported')
    if isinstance(kind, AbstractString):
        return _align(pos, 4, pads) + 4 + len(value.encode()) + 1
    if isinstance(kind, AbstractNestedType):
        if isinstance(kind, AbstractSequence):
            pos = _align(pos, 4, pads) + 4
        for item in value:
            pos = _walk(item, kind.value_type, pos, pads)
        return pos
    # A nested message: its fields in declaration order.
    for name, field_kind in zip(value.get_fields_and_field_types(), value.SLOT_TYPES):
        pos = _walk(getattr(value, name), field_kind, pos, pads)
    return pos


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

    Attributes
    ----------
    template : bytes
        The canonical serialization of the prototype with the sentinels in place
        (length from :func:`cdr_layout`, padding zeroed).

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
        serialized = bytes(serialize_message(prototype))
        if serialized[:2] != b'\x00\x01':
            # Encapsulation CDR_LE is what '<' packing assumes.
            raise ValueError(f'unexpected CDR encapsulation {serialized[:4].hex()}')
        length, padding = cdr_layout(prototype)
        if length > len(serialized):
            raise ValueError(f'{type(prototype).__name__}: canonical CDR length {length} '
                             f'exceeds the {len(serialized)} bytes serialized')
        buf = bytearray(serialized[:length])
        for a, b in padding:
            buf[a:b] = bytes(b - a)
        if deserialize_message(bytes(buf), type(prototype)) != prototype:
            raise ValueError(f'{type(prototype).__name__}: the canonical CDR cut does not '
                             'decode to the prototype')
        self.template = bytes(buf)
        self._buf = buf
        self._slots = [self._find(struct.pack('<d', _sentinel(j)), f'slot {j}')
                       for j in range(k)]
        self._stamp = None
        if stamp is not None:
            sec = self._find(struct.pack('<i', _SEC), 'stamp.sec')
            nsec = self._find(struct.pack('<I', _NSEC), 'stamp.nanosec')
            if nsec != sec + 4:
                raise ValueError('stamp.sec and stamp.nanosec are not adjacent')
            self._stamp = sec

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

    def bind(self, values: np.ndarray) -> Callable[[int, int], bytes]:
        """Return ``pack(sec, nanosec) -> bytes`` that reads the slot values from ``values``.

        ``values`` (float64, one per slot in slot order, e.g. a block of columns of a
        Fortran-ordered array the caller updates in place) is read at every call: one
        NumPy copy into the message buffer instead of one ``struct.pack_into`` per
        slot, which right after a sleep cost about 30 µs for a 6-joint JointState
        (measured on 2026-12-15 on a 2-core machine).
        """
        values = np.asarray(values)
        if values.shape != (len(self._slots),) or values.dtype != np.float64:
            raise ValueError(f'{len(self._slots)} float64 values expected, got '
                             f'{values.dtype} of shape {values.shape}')
        buf = self._buf
        # XCDR1 aligns float64 to 8 from the body (after the 4-byte encapsulation
        # header): every slot is on one 8-byte grid, so a float64 view indexes them all.
        base = 4
        if any(at % 8 != base for at in self._slots):
            raise ValueError('float64 slots off the XCDR1 8-byte grid: not a CDR_LE message')
        doubles = np.frombuffer(buf, dtype='<f8', offset=base,
                                count=(len(buf) - base) // 8)
        index = np.array([(at - base) // 8 for at in self._slots], dtype=np.intp)
        stamp = self._stamp
        pack_stamp = struct.Struct('<iI').pack_into

        def pack(sec: int, nanosec: int) -> bytes:
            if stamp is not None:
                pack_stamp(buf, stamp, sec, nanosec)
            doubles[index] = values
            return bytes(buf)
        return pack


class JointStateView(NamedTuple):
    """The fields of a sensor_msgs/JointState the loop nodes read (stamp in ns)."""

    stamp_ns: int
    name: tuple
    position: tuple
    velocity: tuple
    effort: tuple


# Encapsulation identifiers (first two bytes) of plain XCDR1: byte order of the body.
_BYTE_ORDER = {b'\x00\x01': '<', b'\x00\x00': '>'}
_U32 = {e: struct.Struct(e + 'I') for e in '<>'}
_STAMP = {e: struct.Struct(e + 'iI') for e in '<>'}
_NS_PER_S = 1_000_000_000


def _malformed(why: str) -> ValueError:
    return ValueError(f'malformed JointState: {why}')


def parse_joint_state(data: bytes) -> JointStateView:
    """Decode a serialized sensor_msgs/JointState (CDR) without building the rosidl object.

    Taking a message as bytes and reading it here costs about a fifth of
    rclpy's typed take (≈ 35 µs for a JointState,
    measured on 2026-12-13 on a 2-core machine), which at 1 kHz is several percent
    of a core per subscription.
    Layout (XCDR1, either byte order, alignment counted from the end of the 4-byte
    encapsulation header)::

        int32 sec, uint32 nanosec, string frame_id,
        string[] name, float64[] position, float64[] velocity, float64[] effort

    The bytes come from the wire and are untrusted: every length is checked
    against the data before anything is read or allocated (a 4-byte count of
    2³² − 1 costs nothing), strings must be NUL-terminated UTF-8, and
    ``nanosec`` must be below 10⁹.  Trailing bytes after the effort array are
    ignored, as Fast-CDR does.  The arrays are returned as sent: whether their
    lengths match ``name`` is for the reader to judge.

    Raises
    ------
    ValueError
        For any data that is not such a JointState (and nothing else, whatever
        the bytes).
    """
    if not isinstance(data, bytes):
        try:
            data = bytes(data)
        except TypeError as exc:
            raise _malformed(f'{type(data).__name__} is not bytes') from exc
    end = len(data)
    order = _BYTE_ORDER.get(data[:2])
    if order is None:
        raise _malformed(f'encapsulation {data[:4].hex() or "(empty)"} is not XCDR1 '
                         '(0000 big-endian or 0001 little-endian)')
    if end < 16:
        raise _malformed(f'truncated: {end} bytes, the stamp and frame_id need 16')
    u32 = _U32[order]
    sec, nsec = _STAMP[order].unpack_from(data, 4)
    if nsec >= _NS_PER_S:
        raise _malformed(f'header.stamp.nanosec = {nsec} refused: must be below 10^9')
    (n,) = u32.unpack_from(data, 12)
    if n < 1 or n > end - 16:
        raise _malformed(f'frame_id length {n} at byte 12 does not fit {end} bytes')
    pos = 16 + n                              # past frame_id (length includes NUL)
    if data[pos - 1] != 0:
        raise _malformed('frame_id is not NUL-terminated')
    pos += -pos % 4                           # 4 ≡ 0 (mod 4): absolute = relative here
    if pos + 4 > end:
        raise _malformed(f'truncated at byte {pos} (name count)')
    (count,) = u32.unpack_from(data, pos)
    pos += 4
    if count > (end - pos) // 5:              # each name takes at least 5 bytes
        raise _malformed(f'name count {count} does not fit {end} bytes')
    names = []
    try:
        for _ in range(count):
            pos += -pos % 4
            if pos + 4 > end:
                raise _malformed(f'truncated at byte {pos} (name length)')
            (n,) = u32.unpack_from(data, pos)
            if n < 1 or n > end - pos - 4:
                raise _malformed(f'name length {n} at byte {pos} does not fit {end} bytes')
            if data[pos + 3 + n] != 0:
                raise _malformed(f'name at byte {pos} is not NUL-terminated')
            names.append(data[pos + 4:pos + 3 + n].decode())
            pos += 4 + n
    except UnicodeDecodeError as exc:
        raise _malformed(f'name is not UTF-8 ({exc.reason} at byte {pos + 4 + exc.start})'
                         ) from None
    arrays = []
    for field in ('position', 'velocity', 'effort'):
        pos += -pos % 4
        if pos + 4 > end:
            raise _malformed(f'truncated at byte {pos} ({field} count)')
        (count,) = u32.unpack_from(data, pos)
        pos += 4
        if count:
            pos += -(pos - 4) % 8             # float64 alignment (none for an empty one)
            if count > (end - pos) // 8:
                raise _malformed(f'{field} count {count} does not fit {end} bytes')
            arrays.append(struct.unpack_from(f'{order}{count}d', data, pos))
            pos += 8 * count
        else:
            arrays.append(())
    return JointStateView(sec * _NS_PER_S + nsec, tuple(names), *arrays)


def strict_joint_state(data):
    """:func:`parse_joint_state`, refusing what a strict reader refuses.

    ``parse_joint_state`` ignores trailing bytes as Fast-CDR does and does not read
    frame_id; a bag must hold neither trailing bytes nor a frame_id that is not UTF-8
    (``rosbags`` refuses both), so the recorder wants the exact length and the text.
    """
    m = parse_joint_state(data)
    order = 'little' if data[1] else 'big'
    n = int.from_bytes(data[12:16], order)
    if n > 1:
        try:
            bytes(data[16:15 + n]).decode()
        except UnicodeDecodeError:
            raise ValueError('malformed JointState: frame_id is not UTF-8') from None
    pos = 16 + n
    pos += -pos % 4 + 4
    for name in m.name:
        pos += -pos % 4 + 5 + len(name.encode())
    for arr in (m.position, m.velocity, m.effort):
        pos += -pos % 4 + 4
        if arr:
            pos += -(pos - 4) % 8 + 8 * len(arr)
    if pos != len(data):
        raise ValueError(f'malformed JointState: {len(data)} bytes, the message ends at '
                         f'{pos}')
    return m


class JointStateLayout:
    """A JointState parser that remembers the layout of the last message.

    A topic's JointStates keep their frame_id, names and array lengths from message
    to message; only the stamp and the doubles change.  A message of the same length
    whose layout bytes (encapsulation, frame_id and names with their lengths, the three
    array counts) equal the remembered ones is the same layout, so it is valid (every
    float64 bit pattern is a value) and its fields are read at the remembered offsets
    (≈ 2 µs instead of ≈ 5), its names returned as the same tuple.  Anything else goes
    through ``parse``: :func:`parse_joint_state` (the loops' inputs: trailing bytes
    ignored, as Fast-CDR does) or :func:`strict_joint_state` (the recorder: what a bag
    may hold).
    """

    __slots__ = ('_layout', '_parse')

    def __init__(self, parse=parse_joint_state):
        self._layout = None
        self._parse = parse

    def __call__(self, data):
        """Return the JointStateView of ``data``; ValueError if it is not a JointState."""
        lay = self._layout
        if lay is not None and len(data) == lay[0] and data[:2] == lay[1] \
                and data[12:lay[2]] == lay[3] and data[lay[4]:lay[4] + 4] == lay[5] \
                and data[lay[6]:lay[6] + 4] == lay[7]:
            sec, nsec = lay[8].unpack_from(data, 4)
            if nsec < _NS_PER_S:
                return JointStateView(sec * _NS_PER_S + nsec, lay[9],
                                      *[f.unpack_from(data, o) if f else ()
                                        for f, o in lay[10]])
        m = self._parse(data)
        self._layout = self._learn(data, m)
        return m

    @staticmethod
    def _learn(data, m):
        e = '<' if data[1] else '>'
        pos = 16 + int.from_bytes(data[12:16], 'little' if data[1] else 'big')
        pos += -pos % 4 + 4
        for name in m.name:
            pos += -pos % 4 + 5 + len(name.encode())
        counts, arrays = [], []
        for arr in (m.position, m.velocity, m.effort):
            pos += -pos % 4
            counts.append(pos)
            pos += 4
            if arr:
                pos += -(pos - 4) % 8
                arrays.append((struct.Struct(f'{e}{len(arr)}d'), pos))
                pos += 8 * len(arr)
            else:
                arrays.append((None, 0))
        prefix_end = counts[0] + 4
        return (len(data), bytes(data[:2]), prefix_end, bytes(data[12:prefix_end]),
                counts[1], bytes(data[counts[1]:counts[1] + 4]),
                counts[2], bytes(data[counts[2]:counts[2] + 4]),
                struct.Struct(f'{e}iI'), m.name, tuple(arrays))


def joint_state_message(names, fields=('position', 'velocity', 'effort')) -> RawMessage:
    """Return a sensor_msgs/JointState of ``names`` with patchable stamp and ``fields``.

    Each field array holds one float64 per name; :meth:`RawMessage.pack` takes the
    stamp, then the values field by field (all positions, then all velocities, ...).
    """
    from sensor_msgs.msg import JointState
    n = len(names)
    return RawMessage(JointState(name=list(names)), stamp=lambda m: m.header.stamp,
                      sequences=[(lambda m, v, f=f: setattr(m, f, v), n) for f in fields])
