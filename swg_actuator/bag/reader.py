"""Read rosbag2 MCAP bags (ours or rosbag2's) without ROS: topics, counts, decoded messages.

Decoding uses ``mcap_ros2`` (schemas from the file itself), so no rclpy and no installed
message packages are needed. Every failure a user can cause (wrong path, empty,
truncated or non-MCAP file, bad metadata.yaml, missing topics) raises :class:`BagError`
with a one-line message; damaged messages and chunks inside a readable file are skipped and
counted (:meth:`BagReader.messages`), never fatal.
"""

from dataclasses import dataclass
from pathlib import Path
import struct

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
import yaml

__all__ = ['BagReader', 'BagError', 'TopicInfo', 'BagMessage', 'MCAP_MAGIC',
           'check_mcap_file']

MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(Exception):
    """A bag that cannot be read as asked; ``str()`` is a one-line message for the user."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag.

    Attributes
    ----------
    name : str
        Topic name as recorded (``/joint_states``).
    type : str
        ``pkg/msg/Type``.
    count : int
        Messages in the bag.
    serialization_format : str
        ``cdr``.
    offered_qos_profiles : str
        The QoS YAML stored with the channel.
    """

    name: str
    type: str
    count: int
    serialization_format: str = 'cdr'
    offered_qos_profiles: str = ''


@dataclass(frozen=True)
class BagMessage:
    """One message: topic, type, MCAP log/publish times (ns), CDR bytes, decoded object."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message: object = None


# Smallest complete MCAP: magic, Header record (opcode, length, two empty strings),
# Footer record (opcode, length, 20 bytes), magic.
_MIN_MCAP_SIZE = 2 * len(MCAP_MAGIC) + (1 + 8 + 4 + 4) + (1 + 8 + 20)


def check_mcap_file(f, bag):
    """Raise BagError unless ``f`` is a non-empty, complete MCAP file.

    Parameters
    ----------
    f : Path
        Storage file.
    bag : Path
        The bag it belongs to (named in the ``recover`` hint).
    """
    try:
        size = f.stat().st_size
    except OSError as exc:
        raise BagError(f'cannot read {f}: {exc.strerror}') from None
    if size == 0:
        raise BagError(f'{f} is empty (0 bytes): nothing was recorded')
    with open(f, 'rb') as fh:
        head = fh.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC[:len(head)] or len(head) < len(MCAP_MAGIC):
            if len(head) < len(MCAP_MAGIC) and head == MCAP_MAGIC[:len(head)]:
                raise BagError(f'{f} is truncated ({size} bytes, not even a header)')
            raise BagError(f'{f} is not an MCAP file (bad magic bytes)')
        if size < _MIN_MCAP_SIZE:
            # the magic alone (8 bytes) also "ends in the magic": not a complete file
            raise BagError(f'{f} is truncated ({size} bytes, a complete MCAP has at least '
                           f'{_MIN_MCAP_SIZE}): nothing to read or recover')
        fh.seek(max(0, size - len(MCAP_MAGIC)))
        if fh.read() != MCAP_MAGIC:
            raise BagError(f'{f} is truncated (no MCAP footer; recorder killed?): '
                           f'run "python -m swg_actuator.bag.recover {bag}"')


def _relative_files(bag, meta_file, rel):
    """Storage files named by metadata.yaml, refusing any outside the bag directory."""
    if not isinstance(rel, list) or not all(isinstance(p, str) and p for p in rel):
        raise BagError(f'{meta_file}: relative_file_paths = {rel!r} refused: must be a list '
                       'of file names')
    root = bag.resolve()
    files = []
    for p in rel:
        f = (bag / p)
        if Path(p).is_absolute() or root not in f.resolve().parents:
            raise BagError(f'{meta_file}: relative_file_paths entry {p!r} refused: it points '
                           f'outside the bag directory {bag}')
        files.append(f)
    return files


class BagReader:
    """A rosbag2 bag directory (metadata.yaml + .mcap) or a single .mcap file.

    Parameters
    ----------
    path : str or Path
        Bag directory or ``.mcap`` file.

    Raises
    ------
    BagError
        Missing path, unreadable metadata, empty/truncated/non-MCAP storage file.

    Examples
    --------
    >>> r = BagReader('/work/shared/fixtures/rosbag2/talker')   # doctest: +SKIP
    >>> r.topics['/topic'].count                                # doctest: +SKIP
    10
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'bag not found: {self.path}')
        self.metadata = None
        self.undecodable = {}
        self.undecodable_errors = {}
        self.damaged_chunks = []
        self._decoders = {}
        if self.path.is_dir():
            meta_file = self.path / 'metadata.yaml'
            if meta_file.is_file():
                try:
                    meta = yaml.safe_load(meta_file.read_text(encoding='utf-8'))
                    info = meta['rosbag2_bagfile_information']
                    if not isinstance(info, dict):
                        raise TypeError(type(info).__name__)
                    rel = info.get('relative_file_paths') or []
                    storage = info.get('storage_identifier') or 'mcap'
                except (OSError, UnicodeError, yaml.YAMLError, KeyError, TypeError) as exc:
                    raise BagError(f'{meta_file} is not rosbag2 metadata '
                                   f'({type(exc).__name__})') from None
                self.metadata = info
                if storage != 'mcap':
                    raise BagError(f'{self.path} uses storage "{storage}", only mcap is read')
                self.files = _relative_files(self.path, meta_file, rel)
                for f in self.files:
                    if not f.is_file():
                        raise BagError(f'{f} listed in metadata.yaml does not exist')
            else:
                self.files = sorted(self.path.glob('*.mcap'))
            if not self.files:
                raise BagError(f'no metadata.yaml and no .mcap file in {self.path}')
        else:
            self.files = [self.path]
        for f in self.files:
            check_mcap_file(f, self.path)
        self._read_summaries()

    def _read_summaries(self):
        topics = {}
        self.start_ns, self.end_ns = None, None
        for f in self.files:
            try:
                with open(f, 'rb') as fh:
                    summary = make_reader(fh).get_summary()
            except (McapError, struct.error, ValueError, EOFError, OSError) as exc:
                raise BagError(f'{f} is damaged ({type(exc).__name__}: {exc}); try '
                               f'"python -m swg_actuator.bag.recover {self.path}"') from None
            if summary is None:
                raise BagError(f'{f} has no summary section; run '
                               f'"python -m swg_actuator.bag.recover {self.path}"')
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for cid, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                name = schema.name if schema else ''
                old = topics.get(ch.topic)
                n = counts.get(cid, 0) + (old.count if old else 0)
                topics[ch.topic] = TopicInfo(ch.topic, name, n, ch.message_encoding,
                                             ch.metadata.get('offered_qos_profiles', ''))
            st = summary.statistics
            if st and st.message_count:
                self.start_ns = (st.message_start_time if self.start_ns is None
                                 else min(self.start_ns, st.message_start_time))
                self.end_ns = (st.message_end_time if self.end_ns is None
                               else max(self.end_ns, st.message_end_time))
        self.topics = topics

    @property
    def message_count(self):
        """Total messages (from the MCAP statistics)."""
        return sum(t.count for t in self.topics.values())

    @property
    def duration_s(self):
        """Time between the first and the last message (s)."""
        if self.start_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def resolve(self, topic):
        """Match a user topic name to a recorded one (exact, then with '/', then suffix).

        Returns None when nothing or more than one topic matches.
        """
        if topic in self.topics:
            return topic
        if '/' + topic.lstrip('/') in self.topics:
            return '/' + topic.lstrip('/')
        hits = [t for t in self.topics if t.endswith('/' + topic.lstrip('/'))]
        return hits[0] if len(hits) == 1 else None

    def require(self, *topics):
        """Return the resolved names of ``topics``; raise BagError naming any missing one."""
        resolved = [self.resolve(t) for t in topics]
        missing = [t for t, r in zip(topics, resolved) if r is None]
        if missing:
            have = ', '.join(sorted(self.topics)) or 'none'
            raise BagError(f'{self.path} has no topic {", ".join(missing)} '
                           f'(topics: {have})')
        return resolved

    def messages(self, topics=None, decode=True):
        """Iterate messages, chunk by chunk (chunks in start-time order, log-time order inside).

        A damaged message or chunk does not end the iteration: a message whose CDR does not
        decode is skipped and counted in :attr:`undecodable` (per topic, first error in
        :attr:`undecodable_errors`); a chunk that fails to decompress or its CRC is skipped
        and described in :attr:`damaged_chunks` (with the messages its index says it
        held). Both are reset at the start of every iteration.

        Parameters
        ----------
        topics : iterable of str, optional
            Recorded topic names to keep (see :meth:`resolve`); all when None.
        decode : bool
            Decode the CDR payload with the schema stored in the file.

        Yields
        ------
        BagMessage
        """
        wanted = None if topics is None else set(topics)
        self.undecodable = {}
        self.undecodable_errors = {}
        self.damaged_chunks = []
        factory = DecoderFactory()
        for f in self.files:
            try:
                with open(f, 'rb') as fh:
                    reader = make_reader(fh)
                    summary = reader.get_summary()
                    if summary is None or not summary.chunk_indexes:
                        records = (m for _, _, m in reader.iter_messages(log_time_order=True))
                        yield from self._decoded(f, summary, records, wanted, decode, factory)
                        continue
                    for ci in sorted(summary.chunk_indexes,
                                     key=lambda c: (c.message_start_time, c.chunk_start_offset)):
                        if wanted is not None and not any(
                                summary.channels[c].topic in wanted
                                for c in ci.message_index_offsets if c in summary.channels):
                            continue
                        msgs = self._chunk_messages(fh, f, summary, ci)
                        yield from self._decoded(f, summary, msgs, wanted, decode, factory)
            except BagError:
                raise
            except (McapError, struct.error, ValueError, EOFError, IndexError, OSError) as exc:
                raise BagError(f'{f}: cannot read messages ({type(exc).__name__}: '
                               f'{exc})') from None

    def _chunk_messages(self, fh, f, summary, ci):
        """Messages of one chunk in log-time order, or [] (recorded as damaged)."""
        try:
            fh.seek(ci.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(fh))
            records = breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:  # noqa: BLE001 - zstd/lz4/CRC/struct: the chunk is unusable
            lost = {}
            for cid, off in ci.message_index_offsets.items():
                try:
                    fh.seek(off + 1 + 8)
                    n = len(MessageIndex.read(ReadDataStream(fh)).records)
                except Exception:  # noqa: BLE001 - index damaged too: count unknown
                    n = None
                ch = summary.channels.get(cid)
                lost[ch.topic if ch else f'channel {cid}'] = n
            self.damaged_chunks.append({
                'file': str(f), 'offset': ci.chunk_start_offset,
                'start_ns': ci.message_start_time, 'end_ns': ci.message_end_time,
                'error': f'{type(exc).__name__}: {exc}'.splitlines()[0][:200],
                'messages_lost': lost})
            return []
        msgs = [r for r in records if isinstance(r, Message)]
        msgs.sort(key=lambda m: m.log_time)
        return msgs

    def _decoded(self, f, summary, records, wanted, decode, factory):
        """Decode ``records`` into BagMessages; undecodable ones are counted and skipped."""
        decoders = self._decoders.setdefault(str(f), {})
        for msg in records:
            channel = summary.channels.get(msg.channel_id) if summary else None
            if channel is None:
                self._undecodable(f'channel {msg.channel_id}', 'channel not in the summary')
                continue
            if wanted is not None and channel.topic not in wanted:
                continue
            schema = summary.schemas.get(channel.schema_id)
            obj = None
            if decode:
                dec = decoders.get(channel.id)
                if dec is None:
                    try:
                        dec = factory.decoder_for(channel.message_encoding, schema)
                    except Exception as exc:  # noqa: BLE001 - a schema mcap_ros2 cannot parse
                        dec = None
                        why = f'schema: {type(exc).__name__}: {exc}'
                    else:
                        why = f'no decoder for {channel.message_encoding}'
                    decoders[channel.id] = dec or why
                if isinstance(dec, str):
                    self._undecodable(channel.topic, dec)
                    continue
                try:
                    obj = dec(msg.data)
                except Exception as exc:  # noqa: BLE001 - untrusted bytes: any decode failure
                    self._undecodable(channel.topic, f'{type(exc).__name__}: {exc}')
                    continue
            yield BagMessage(channel.topic, schema.name if schema else '',
                             msg.log_time, msg.publish_time, msg.data, obj)

    def _undecodable(self, topic, why):
        self.undecodable[topic] = self.undecodable.get(topic, 0) + 1
        self.undecodable_errors.setdefault(topic, why.splitlines()[0][:200])

    def close(self):
        """Nothing to release (files are opened per iteration); kept for symmetry."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
