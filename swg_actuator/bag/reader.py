"""Read rosbag2 MCAP bags (ours or rosbag2's) without ROS: topics, counts, decoded messages.

Decoding uses ``mcap_ros2`` (schemas from the file itself), so no rclpy and no installed
message packages are needed. Every failure a user can cause (wrong path, empty,
truncated or non-MCAP file, missing topics) raises :class:`BagError` with a one-line
message.
"""

from dataclasses import dataclass
from pathlib import Path
import struct

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import yaml

__all__ = ['BagReader', 'BagError', 'TopicInfo', 'BagMessage', 'MCAP_MAGIC']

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


def _check_mcap_file(f, bag):
    """Raise BagError unless ``f`` is a non-empty, complete MCAP file."""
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
        fh.seek(max(0, size - len(MCAP_MAGIC)))
        if fh.read() != MCAP_MAGIC:
            raise BagError(f'{f} is truncated (no MCAP footer; recorder killed?): '
                           f'run "python -m swg_actuator.bag.recover {bag}"')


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
        if self.path.is_dir():
            meta_file = self.path / 'metadata.yaml'
            if meta_file.is_file():
                try:
                    meta = yaml.safe_load(meta_file.read_text(encoding='utf-8'))
                    info = meta['rosbag2_bagfile_information']
                    rel = info.get('relative_file_paths') or []
                except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
                    raise BagError(f'{meta_file} is not rosbag2 metadata '
                                   f'({type(exc).__name__})') from None
                self.metadata = info
                if info.get('storage_identifier', 'mcap') != 'mcap':
                    raise BagError(f'{self.path} uses storage '
                                   f'"{info.get("storage_identifier")}", only mcap is read')
                self.files = [self.path / p for p in rel]
                for f in self.files:
                    if not f.exists():
                        raise BagError(f'{f} listed in metadata.yaml does not exist')
            else:
                self.files = sorted(self.path.glob('*.mcap'))
            if not self.files:
                raise BagError(f'no metadata.yaml and no .mcap file in {self.path}')
        else:
            self.files = [self.path]
        for f in self.files:
            _check_mcap_file(f, self.path)
        self._read_summaries()

    def _read_summaries(self):
        topics = {}
        self.start_ns, self.end_ns = None, None
        for f in self.files:
            try:
                with open(f, 'rb') as fh:
                    summary = make_reader(fh).get_summary()
            except (McapError, struct.error, ValueError, EOFError) as exc:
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
        """Iterate messages in log-time order per file.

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
        factory = DecoderFactory()
        decoders = {}
        for f in self.files:
            try:
                with open(f, 'rb') as fh:
                    reader = make_reader(fh)
                    for schema, channel, msg in reader.iter_messages(
                            topics=None if wanted is None else list(wanted),
                            log_time_order=True):
                        obj = None
                        if decode:
                            dec = decoders.get(channel.id)
                            if dec is None:
                                dec = factory.decoder_for(channel.message_encoding, schema)
                                if dec is None:
                                    raise BagError(f'{f}: no decoder for channel '
                                                   f'{channel.topic} '
                                                   f'({channel.message_encoding})')
                                decoders[channel.id] = dec
                            obj = dec(msg.data)
                        yield BagMessage(channel.topic, schema.name if schema else '',
                                         msg.log_time, msg.publish_time, msg.data, obj)
            except BagError:
                raise
            except (McapError, struct.error, ValueError, EOFError, IndexError) as exc:
                raise BagError(f'{f}: cannot read messages ({type(exc).__name__}: '
                               f'{exc})') from None

    def close(self):
        """Nothing to release (files are opened per iteration); kept for symmetry."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
