"""rosbag2-layout MCAP bag writer for already-serialized CDR messages (no ROS import).

A bag is a directory ``<name>/`` holding ``metadata.yaml`` (rosbag2 version 9, as
Jazzy writes it) and ``<name>_0.mcap``, ``<name>_1.mcap``, ... (profile ``ros2``,
``ros2msg`` schemas, ``cdr`` channels). Chunks are compressed (zstd or lz4) and forced
out at least every ``flush_interval`` seconds, so a killed recorder loses at most that
much data and the file can be rebuilt with ``python -m swg_actuator.bag.recover``.

Why files are split.  An open MCAP file keeps one chunk index per closed chunk in memory
until its summary is written at the end (≈ 1.4 KB with 11 channels; a chunk closes every
0.5 s: ≈ 9.3 MiB/h).  With ``max_duration`` or ``max_size`` set, the writer finishes the
file (summary, indexes) and goes on in the next one, as rosbag2's ``--max-bag-duration``
and ``--max-bag-size`` do, so a recorder running for days holds at most one file's index;
nothing is lost at a split (the next message goes into the new file).

Loss counts that match the data.  A recorder's counts of what it missed belong with
the data they describe: metadata.yaml is rewritten only every ``metadata_interval``
(5 s) and a killed recorder leaves it older or newer than the last chunk on disk.  So
:meth:`BagWriter.flush` writes the counts of ``counts_source`` (when they changed) as
an MCAP Metadata record named :data:`COUNTS_RECORD` right before the chunk it closes,
and both reach the file in one write (the file's buffer holds everything between
flushes); ``recover`` takes the counts of the last such record followed by its chunk.
"""

import datetime
import os
from pathlib import Path
import threading
import time

from mcap.writer import CompressionType, Writer
import yaml

from .. import __version__
from .schema import message_definition, SchemaError, type_description_hash

__all__ = ['BagWriter', 'BagWriteError', 'default_qos_profile', 'qos_to_yaml',
           'write_metadata', 'metadata_dict', 'default_bag_path', 'INFINITE_DURATION',
           'COUNTS_RECORD']

#: Name of the MCAP Metadata records holding the recorder's counts at each flush.
COUNTS_RECORD = 'swg_actuator.recorder_counts'
#: Key of a counts record telling whether a chunk follows it in the same write.
CHUNK_FOLLOWS = 'chunk_follows'

#: rmw's "infinite" duration as rosbag2 Jazzy stores it in metadata v9.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}


class BagWriteError(OSError):
    """The bag cannot be created or written (one-line, user-facing message)."""


def default_bag_path(root='swg_bags'):
    """Return ``./swg_bags/rosbag2_<YYYY_MM_DD-HH_MM_SS>``, like ``ros2 bag record`` names."""
    return str(Path(root) / datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))


def default_qos_profile(depth=10, reliability='reliable', durability='volatile'):
    """Return an offered-QoS entry in metadata-v9 form (names, not enum integers)."""
    return {
        'history': 'keep_last', 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': dict(INFINITE_DURATION),
        'lifespan': dict(INFINITE_DURATION), 'liveliness': 'automatic',
        'liveliness_lease_duration': dict(INFINITE_DURATION),
        'avoid_ros_namespace_conventions': False,
    }


def qos_to_yaml(profiles):
    """Serialize offered QoS profiles the way rosbag2 puts them into MCAP channel metadata."""
    if not profiles:
        return ''
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False).strip()


def metadata_dict(files, topics, storage_identifier='mcap', custom_data=None):
    """Build the ``rosbag2_bagfile_information`` mapping (version 9).

    Parameters
    ----------
    files : list of dict
        ``{'path', 'start_ns', 'end_ns', 'message_count'}`` per storage file.
    topics : list of dict
        ``{'name', 'type', 'serialization_format', 'offered_qos_profiles' (list),
        'type_description_hash', 'message_count'}`` per topic.
    custom_data : dict of str to str, optional
        rosbag2's free-form string map (None is written as null, as rosbag2 does).

    Returns
    -------
    dict
    """
    starts = [f['start_ns'] for f in files if f['message_count']]
    ends = [f['end_ns'] for f in files if f['message_count']]
    start = min(starts) if starts else 0
    end = max(ends) if ends else 0
    return {'rosbag2_bagfile_information': {
        'version': 9,
        'storage_identifier': storage_identifier,
        'duration': {'nanoseconds': int(end - start)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(sum(f['message_count'] for f in files)),
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t['name'], 'type': t['type'],
                'serialization_format': t.get('serialization_format', 'cdr'),
                'offered_qos_profiles': list(t.get('offered_qos_profiles') or []),
                'type_description_hash': t.get('type_description_hash', ''),
            }, 'message_count': int(t['message_count'])}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [{
            'path': f['path'],
            'starting_time': {'nanoseconds_since_epoch': int(f['start_ns'] if
                                                             f['message_count'] else 0)},
            'duration': {'nanoseconds': int(f['end_ns'] - f['start_ns']
                                            if f['message_count'] else 0)},
            'message_count': int(f['message_count']),
        } for f in files],
        'custom_data': ({str(k): str(v) for k, v in custom_data.items()}
                        if custom_data else None),
        'ros_distro': 'jazzy',
    }}


def write_metadata(bag_dir, meta):
    """Write ``metadata.yaml`` atomically (temp file + rename: never half a file)."""
    bag_dir = Path(bag_dir)
    tmp = bag_dir / '.metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=False),
                   encoding='utf-8')
    os.replace(tmp, bag_dir / 'metadata.yaml')


class _Topic:
    __slots__ = ('name', 'type', 'channel_id', 'qos', 'hash', 'count', 'sequence',
                 'serialization_format')


class BagWriter:
    """Write serialized CDR messages into a rosbag2-layout MCAP bag.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (must not exist, or be empty).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size (bytes) at which a chunk is closed regardless of time.
    flush_interval : float
        Longest time (s) data may sit in the open chunk; bounds the loss after SIGKILL.
    metadata_interval : float
        Period (s) of provisional ``metadata.yaml`` rewrites while recording (0 = only on
        close).
    max_duration : float
        Start a new storage file once the open one spans this many seconds of log time
        (0 = never), like rosbag2's ``--max-bag-duration``.
    max_size : int
        Start a new storage file once the open one holds this many bytes (0 = never),
        like rosbag2's ``--max-bag-size``.

    Notes
    -----
    Memory is bounded by one chunk plus one index entry per chunk of the open file.
    Writes are guarded by a lock, so a timer thread may call :meth:`flush` while
    callbacks write.

    Examples
    --------
    >>> import tempfile, os
    >>> d = os.path.join(tempfile.mkdtemp(), 'bag')
    >>> with BagWriter(d) as w:
    ...     channel = w.add_topic('/x', 'std_msgs/msg/Float64')
    ...     w.write('/x', bytes([0, 1, 0, 0]) + bytes(4) + bytes(8), 1)
    >>> sorted(os.listdir(d))
    ['bag_0.mcap', 'metadata.yaml']
    """

    def __init__(self, path, compression='zstd', chunk_size=1 << 20, flush_interval=0.5,
                 metadata_interval=5.0, max_duration=0.0, max_size=0):
        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise ValueError(f'compression must be one of {sorted(_COMPRESSION)}')
        if not (max_duration >= 0 and max_size >= 0):
            raise ValueError(f'max_duration = {max_duration!r} / max_size = {max_size!r} '
                             'refused: allowed >= 0 (0 = no splitting)')
        self.max_duration_ns = int(max_duration * 1e9)
        self.max_size = int(max_size)
        self._compression = _COMPRESSION[compression]
        self._chunk_size = chunk_size
        try:
            if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
                raise BagWriteError(f'bag path exists and is not an empty directory: '
                                    f'{self.path}')
            self.path.mkdir(parents=True, exist_ok=True)
        except BagWriteError:
            raise
        except OSError as exc:
            raise BagWriteError(f'cannot create bag {self.path}: {exc.strerror or exc}') \
                from None
        self._lock = threading.RLock()
        self._topics = {}
        self._types = {}                  # msg type -> ros2msg definition text
        self._files = []                  # per storage file: path, start_ns, end_ns, count
        self._start_ns = None
        self._end_ns = None
        self._count = 0
        self._open_file()
        self._custom_data = None
        self.flush_interval = float(flush_interval)
        self.metadata_interval = float(metadata_interval)
        self._last_flush = time.monotonic()
        self._last_meta = self._last_flush
        self.closed = False
        #: Callable returning the recorder's counts (str -> str) to store with each
        #: flushed chunk (see the module docstring), or None.
        self.counts_source = None
        self._last_counts = None
        self._pending = 0                 # messages in the open chunk
        self._write_metadata()

    # -- storage files --------------------------------------------------------------------
    def _open_file(self):
        """Open storage file ``<name>_<n>.mcap`` and register every known topic in it."""
        name = f'{self.path.name}_{len(self._files)}.mcap'
        try:
            # one buffer for everything between two flushes: a chunk and the counts
            # record before it reach the file in one write
            self._stream = open(self.path / name, 'wb',
                                buffering=max(4 * int(self._chunk_size), 1 << 22))
        except OSError as exc:
            raise BagWriteError(f'cannot create {self.path / name}: '
                                f'{exc.strerror or exc}') from None
        self.file_name = name
        self._files.append({'path': name, 'start_ns': None, 'end_ns': None,
                            'message_count': 0})
        self._mcap = Writer(self._stream, chunk_size=self._chunk_size,
                            compression=self._compression)
        self._mcap.start(profile='ros2', library=f'swg_actuator {__version__} (mcap python)')
        self._schemas = {}
        self._last_counts = None          # every file opens with its own counts record
        for t in self._topics.values():
            t.channel_id = self._register(t)

    def _register(self, t):
        schema_id = self._schemas.get(t.type)
        if schema_id is None:
            schema_id = self._schemas[t.type] = self._mcap.register_schema(
                t.type, 'ros2msg', self._types[t.type].encode('utf-8'))
        return self._mcap.register_channel(
            t.name, t.serialization_format, schema_id,
            {'offered_qos_profiles': qos_to_yaml(t.qos), 'topic_type_hash': t.hash})

    def _finish_file(self):
        """Write the open file's summary (with the rosbag2 metadata record) and close it."""
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
            self._metadata()['rosbag2_bagfile_information'], sort_keys=False)})
        self._mcap.finish()
        self._stream.close()

    def _split_due(self, log_time_ns):
        f = self._files[-1]
        if not f['message_count']:
            return False
        if self.max_duration_ns and log_time_ns - f['start_ns'] >= self.max_duration_ns:
            return True
        return bool(self.max_size) and self._stream.tell() >= self.max_size

    def split(self):
        """Finish the open storage file and continue in a new one (nothing is lost)."""
        with self._lock:
            if self.closed:
                return
            try:
                self._finish_file()
                self._open_file()
            except OSError as exc:
                raise BagWriteError(f'splitting {self.path}: {exc.strerror or exc}') \
                    from None
            self._write_metadata()

    @property
    def file_count(self):
        """Return the number of storage files so far (the open one included)."""
        return len(self._files)

    # -- topics ---------------------------------------------------------------------------
    def add_topic(self, name, msg_type, offered_qos_profiles=None, serialization_format='cdr',
                  type_hash=None):
        """Register a topic (idempotent); returns the MCAP channel id.

        Parameters
        ----------
        name : str
            Fully qualified topic name, e.g. ``'/joint_states'``.
        msg_type : str
            ``pkg/msg/Type``; its schema is built from the installed definition.
        offered_qos_profiles : list of dict, optional
            Publisher QoS in metadata-v9 form (see :func:`default_qos_profile`).
        serialization_format : str
            ``'cdr'``.
        type_hash : str, optional
            ``RIHS01_…``; looked up from the installed type description when None.

        Raises
        ------
        BagWriteError
            If the topic already exists with another type or the type is unknown.
        """
        with self._lock:
            t = self._topics.get(name)
            if t is not None:
                if t.type != msg_type:
                    raise BagWriteError(f'topic {name} already recorded as {t.type}, '
                                        f'not {msg_type}')
                if offered_qos_profiles:
                    t.qos = list(offered_qos_profiles)
                return t.channel_id
            if msg_type not in self._types:
                try:
                    self._types[msg_type] = message_definition(msg_type)
                except SchemaError as exc:
                    raise BagWriteError(str(exc)) from None
            t = _Topic()
            t.name, t.type, t.count, t.sequence = name, msg_type, 0, 0
            t.qos = list(offered_qos_profiles or [default_qos_profile()])
            t.hash = type_description_hash(msg_type) if type_hash is None else type_hash
            t.serialization_format = serialization_format
            t.channel_id = self._register(t)
            self._topics[name] = t
            return t.channel_id

    def has_topic(self, name):
        """Return True if ``name`` has been registered."""
        return name in self._topics

    # -- data -----------------------------------------------------------------------------
    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A registered topic.
        data : bytes
            CDR payload exactly as received (``raw=True`` subscription).
        log_time_ns : int
            Receive time (ns since epoch), rosbag2's ``recv_timestamp``.
        publish_time_ns : int, optional
            Send time (ns); defaults to ``log_time_ns``.
        """
        with self._lock:
            if self.closed:
                raise BagWriteError(f'bag {self.path} is closed')
            t = self._topics[topic]
            log_time_ns = int(log_time_ns)
            if (self.max_duration_ns or self.max_size) and self._split_due(log_time_ns):
                self.split()
            try:
                self._mcap.add_message(
                    t.channel_id, log_time=log_time_ns, data=bytes(data),
                    publish_time=int(log_time_ns if publish_time_ns is None
                                     else publish_time_ns),
                    sequence=t.sequence)
            except OSError as exc:
                raise BagWriteError(f'writing {self.path}: {exc.strerror or exc}') from None
            t.sequence = (t.sequence + 1) & 0xFFFFFFFF
            t.count += 1
            self._count += 1
            self._pending += 1
            f = self._files[-1]
            f['message_count'] += 1
            if f['start_ns'] is None or log_time_ns < f['start_ns']:
                f['start_ns'] = log_time_ns
            if f['end_ns'] is None or log_time_ns > f['end_ns']:
                f['end_ns'] = log_time_ns
            self.maybe_flush()

    @property
    def lock(self):
        """The writer's (re-entrant) lock: hold it to make a count and a write one step."""
        return self._lock

    def maybe_flush(self):
        """Flush if ``flush_interval`` elapsed; rewrite provisional metadata if due."""
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval:
            self.flush()
        if self.metadata_interval > 0 and now - self._last_meta >= self.metadata_interval:
            # Under the lock: a split on the recording thread rewrites metadata.yaml too,
            # through the same temporary file (unlocked, one rename found it gone and the
            # recorder stopped: "writing metadata.yaml: No such file or directory", after
            # 20 min of a 1-hour soak), and _metadata() reads the file and topic lists.
            with self._lock:
                if not self.closed:
                    self._write_metadata()

    def flush(self):
        """Close the open chunk and push everything written so far to the OS."""
        with self._lock:
            if self.closed:
                return
            try:
                self._write_counts()
                self._mcap.flush()
            except OSError as exc:
                raise BagWriteError(f'writing {self.path}: {exc.strerror or exc}') from None
            self._pending = 0
            self._last_flush = time.monotonic()

    def _write_counts(self):
        """Store the recorder's counts before the chunk about to close, if they changed."""
        if self.counts_source is None:
            return
        counts = {str(k): str(v) for k, v in self.counts_source().items()}
        if counts == self._last_counts:
            return
        self._last_counts = counts
        self._mcap.add_metadata(COUNTS_RECORD, dict(
            counts, **{CHUNK_FOLLOWS: '1' if self._pending else '0'}))

    # -- bookkeeping ----------------------------------------------------------------------
    @property
    def message_count(self):
        """Return the number of messages written so far (all topics)."""
        return self._count

    def counts(self):
        """Messages written per topic, ``{name: count}``."""
        return {name: t.count for name, t in self._topics.items()}

    def set_custom_data(self, data):
        """Set metadata.yaml's ``custom_data`` (str → str), written at the next rewrite."""
        with self._lock:
            self._custom_data = {str(k): str(v) for k, v in data.items()} or None

    def _metadata(self):
        files = [{'path': f['path'], 'start_ns': f['start_ns'] or 0,
                  'end_ns': f['end_ns'] or 0, 'message_count': f['message_count']}
                 for f in self._files]
        topics = [{'name': t.name, 'type': t.type,
                   'serialization_format': t.serialization_format,
                   'offered_qos_profiles': t.qos, 'type_description_hash': t.hash,
                   'message_count': t.count} for t in self._topics.values()]
        return metadata_dict(files, topics, custom_data=self._custom_data)

    def _write_metadata(self):
        self._last_meta = time.monotonic()
        try:
            write_metadata(self.path, self._metadata())
        except OSError as exc:
            raise BagWriteError(f'writing {self.path}/metadata.yaml: '
                                f'{exc.strerror or exc}') from None

    def close(self):
        """Finish the MCAP (summary, indexes, rosbag2 metadata record) and metadata.yaml."""
        with self._lock:
            if self.closed:
                return
            meta = self._metadata()
            try:
                # rosbag2 also stores the metadata inside the MCAP as a Metadata record
                self._finish_file()
            except OSError as exc:
                raise BagWriteError(f'closing {self.path}: {exc.strerror or exc}') from None
            finally:
                self.closed = True
            write_metadata(self.path, meta)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
