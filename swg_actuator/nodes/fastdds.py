"""Fast DDS settings of this package's node processes, made before rclpy starts.

These settings, written as one default profiles file (``FASTRTPS_DEFAULT_PROFILES_FILE``)
in a private per-user directory:

* **No shared-memory transport** (every node).  A process killed while it holds a
  Fast DDS shared-memory port's interprocess mutex leaves that mutex locked: every
  writer that next pushes to the port blocks for good in
  ``SharedMemManager::Port::regenerate_port`` (seen in a soak with a recorder
  SIGKILLed every 30 s: setpoint_node's loop thread and its parameter service both
  stuck there, SIGINT ignored; Fast DDS 2.14.5, rmw_fastrtps_cpp 8.4.3; upstream
  eProsima/Fast-DDS#5469, #2811).  Over UDP a dead peer's port just refuses the
  datagram.  What UDP costs a writer: ``bench/bench_transport.py``.
  With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps adds the shared-memory
  transport itself, whatever the profile says; there the process takes the range
  ``SYSTEM_DEFAULT`` and the profile does what rmw_fastrtps does for LOCALHOST
  (``rmw_fastrtps_shared_cpp/src/participant.cpp``: no multicast, a unicast
  metatraffic locator, initial peers 127.0.0.1 and ``ROS_STATIC_PEERS``, UDPv4 with
  ``maxInitialPeersRange`` 32), less the shared memory.
* **Deep reader queues** (the recorder).  A reliable keep_last reader acknowledges a
  sample when it enters its queue, and Fast DDS caps a reader at 5000 samples
  (``max_samples``) whatever depth rclpy asks for: a recorder that falls 5 s behind
  a 1 kHz topic would lose samples.  ``max_samples`` goes up to
  :data:`~swg_actuator.bag.qos.MAX_QUEUE`.
* **Reader queues allocated at the start** (the recorder).  rmw_fastrtps gives every
  reader a ``PREALLOCATED_WITH_REALLOC`` history: its sample pool grows to the largest
  backlog the reader has seen and never shrinks, so a recorder's memory rose in steps,
  one with each new deepest backlog, for as long as it ran.  Each recording reader's
  pool now holds :data:`~swg_actuator.bag.qos.RECORD_DEPTH` samples from the start
  (``allocated_samples``; about 0.48 KiB per sample, 4.8 MiB per topic): a backlog up
  to the queue's live depth then adds only the payload bytes of slots used for the
  first time (a third of what it took before).  Readers that never
  queue much keep small pools (:data:`SMALL_POOL_READERS`: rmw's service and client
  readers and its graph topic, which look up these profile names first, and the
  recorder's event topics).
* **A user-data port of its own** (the recorder, with the UDP transport above).  Fast
  DDS numbers a process's participant with the lowest free id, and its ports follow
  from it: a recorder started after one that was SIGKILLed gets the dead one's ports,
  and the writers keep sending to the dead reader there until its lease runs out
  (20 s), on top of what they send the new one.  Restarted recorders were the only
  ones to miss states (a soak: 277 in 5 of 120 restarted bags, all in a bag's first
  0.1 s).  The recorder's user traffic goes to a port the operating system just
  handed out (ephemeral range), announced in discovery as any locator is; discovery
  keeps the well-known ports.
* **A deep socket receive buffer** (the recorder, same condition).  A recorder that
  starts beside a running 1 kHz loop takes every topic's samples at once while its
  Python side is still building the node; its user-data socket, at the system's
  default 208 KiB, dropped 66–165 datagrams at such starts in a soak (``ss -m``,
  ``d``), each then repaired by the writer.  It asks for
  :data:`RECORDER_RECEIVE_BUFFER`; Linux caps that at ``net.core.rmem_max``.

Nothing is changed when another RMW is selected, when the user set a profiles file,
or when the directory cannot be written; the transports are left alone when the user
chose them (``FASTDDS_BUILTIN_TRANSPORTS``), configures discovery in the middleware
(``SYSTEM_DEFAULT``), turned discovery off, uses the deprecated
``ROS_LOCALHOST_ONLY=1``, or sets ``SWG_FASTDDS_SHM=1`` (keep shared memory).
"""

import hashlib
import os
from pathlib import Path
import re
import socket
import time
from typing import NamedTuple, Optional
from xml.sax.saxutils import escape

from swg_actuator.bag.qos import MAX_QUEUE, RECORD_DEPTH

__all__ = ['FastDdsSetup', 'configure_fastdds', 'PROFILE_ENV', 'KEEP_SHM_ENV', 'RECORDER_POOL',
           'SMALL_POOL_READERS', 'SMALL_POOL']

#: Fast DDS 2.x (Jazzy) default profiles file.
PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
#: Set to 1 to keep Fast DDS's shared-memory transport in this package's nodes.
KEEP_SHM_ENV = 'SWG_FASTDDS_SHM'
_RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: The range as the user set it, kept when this module changed it, so that a child
#: process (which inherits the changed environment) starts from the user's settings.
_USER_RANGE_ENV = 'SWG_USER_DISCOVERY_RANGE'
_HEADER = '<!-- swg_actuator node profile (swg_actuator/nodes/fastdds.py) -->'
#: Names of the files written here: by content, and with the user-data port if any.
_NAME = re.compile(r'fastdds_[0-9a-f]{16}(_p\d+)?\.xml')
#: A file with a port of its own is one process's: removed once older than this (s).
_PORT_FILE_MAX_AGE_S = 24 * 3600.0

_READER = """  <data_reader profile_name="{name}"{default}>
    <topic>
      <resourceLimitsQos>
        <max_samples>{limit}</max_samples>
        <max_instances>10</max_instances>
        <max_samples_per_instance>{limit}</max_samples_per_instance>
        <allocated_samples>{allocated}</allocated_samples>
      </resourceLimitsQos>
    </topic>
  </data_reader>
"""
#: Samples a recording reader's pool holds from its creation (Fast DDS
#: ``allocated_samples``): the live part of a recording queue.
RECORDER_POOL = RECORD_DEPTH
#: Data-reader profiles kept at a small pool (:data:`SMALL_POOL`) in the recorder's
#: process.  rmw_fastrtps_cpp looks a reader's QoS up under ``service`` / ``client``
#: for a service's or client's reader (``rmw_service.cpp``, ``rmw_client.cpp``), and
#: under a topic's fully qualified ROS name (its graph topic: ``ros_discovery_info``).
#: Measured on 2026-12-21 with rmw_fastrtps_cpp 8.4.3: a node's creation took 39.6 MiB
#: of heap with every reader at :data:`RECORDER_POOL`, 6.3 MiB with these small, as
#: with no pool at all.  The two topics are ones the recorder records that carry
#: events, not a 1 kHz stream.
SMALL_POOL_READERS = ('service', 'client', 'ros_discovery_info',
                      '/diagnostics', '/parameter_events')
SMALL_POOL = 100


def _reader_profiles():
    """Return the data-reader profiles of the recorder's process (XML)."""
    default = _READER.format(name='swg_recorder_reader', default=' is_default_profile="true"',
                             limit=MAX_QUEUE, allocated=RECORDER_POOL)
    return default + ''.join(_READER.format(name=escape(n), default='', limit=MAX_QUEUE,
                                            allocated=SMALL_POOL)
                             for n in SMALL_POOL_READERS)


_TRANSPORT = """  <transport_descriptors>
    <transport_descriptor>
      <transport_id>swg_udpv4</transport_id>
      <type>UDPv4</type>{peers_range}{buffers}
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="swg_participant" is_default_profile="true">
    <rtps>{builtin}{user_port}
      <userTransports><transport_id>swg_udpv4</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
"""

_LOCALHOST_BUILTIN = """
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>0.0.0.0</address><port>0</port></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
{peers}
        </initialPeersList>
      </builtin>"""


class FastDdsSetup(NamedTuple):
    """What :func:`configure_fastdds` did: the profiles file (or None) and why."""

    path: Optional[Path]
    shared_memory: bool
    note: str


def _transport_section(env, user_port='', buffers=''):
    """Return (XML or '', range to set or None, note) for the transports.

    ``user_port``: the participant's user-data locator XML, if it gets one;
    ``buffers``: socket buffer sizes of the UDP transport, if set.
    """
    if env.get(KEEP_SHM_ENV, '') == '1':
        return '', None, f'shared memory kept ({KEEP_SHM_ENV}=1)'
    if env.get('FASTDDS_BUILTIN_TRANSPORTS'):
        return '', None, 'transports as FASTDDS_BUILTIN_TRANSPORTS chose'
    if env.get('ROS_LOCALHOST_ONLY', '') == '1':
        return '', None, 'shared memory kept (ROS_LOCALHOST_ONLY=1 makes rmw add it)'
    rng = env.get(_RANGE_ENV, '').strip().upper()
    if rng in ('OFF', 'SYSTEM_DEFAULT'):
        return '', None, f'transports left to the middleware ({_RANGE_ENV}={rng})'
    if rng == 'LOCALHOST':
        peers = ['127.0.0.1'] + [p.strip() for p in env.get('ROS_STATIC_PEERS', '').split(';')
                                 if p.strip()]
        lines = '\n'.join(f'          <locator><udpv4><address>{escape(p)}</address></udpv4>'
                          f'</locator>' for p in peers)
        xml = _TRANSPORT.format(
            peers_range='\n      <maxInitialPeersRange>32</maxInitialPeersRange>',
            builtin=_LOCALHOST_BUILTIN.format(peers=lines), user_port=user_port,
            buffers=buffers)
        return xml, 'SYSTEM_DEFAULT', 'UDPv4 only; LOCALHOST discovery set in the profile'
    return (_TRANSPORT.format(peers_range='', builtin='', user_port=user_port,
                              buffers=buffers), None, 'UDPv4 only')


#: Receive buffer asked for the recorder's sockets (B); the kernel caps it at
#: ``net.core.rmem_max``.
RECORDER_RECEIVE_BUFFER = 4 * 2**20
_BUFFERS = """
      <receiveBufferSize>{n}</receiveBufferSize>"""

_USER_PORT = """
      <defaultUnicastLocatorList>
        <locator><udpv4><address>0.0.0.0</address><port>{port}</port></udpv4></locator>
      </defaultUnicastLocatorList>"""


def fresh_udp_port(domain_id=0) -> int:
    """Return a UDP port the operating system has just handed out (ephemeral, free now).

    Fast DDS's own sending sockets take ports from the same range.  One inside the
    250 well-known ports of ``domain_id`` (``7400 + 250 * domain_id`` on) is not used:
    a participant started later would want it.  Another process could take the port
    before Fast DDS binds it; the kernel picks ephemeral ports at random from tens of
    thousands, so that is not expected.
    """
    low = 7400 + 250 * int(domain_id)
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(('0.0.0.0', 0))
            port = s.getsockname()[1]
        if not low <= port < low + 250:
            return port


def _remove_old_port_files(base, now=None):
    """Remove this module's one-process files (``_p<port>``) older than a day."""
    now = time.time() if now is None else now
    for f in base.glob('fastdds_*_p*.xml'):
        try:
            if _NAME.fullmatch(f.name) and now - f.stat().st_mtime > _PORT_FILE_MAX_AGE_S:
                f.unlink()
        except OSError:
            pass                  # another process removed it, or not ours to remove


def _forget_inherited(env):
    """Undo what a parent process's :func:`configure_fastdds` left in ``env``."""
    path = env.get(PROFILE_ENV, '')
    try:
        ours = bool(path) and _HEADER in Path(path).read_text()[:300]
    except OSError:
        # one of ours already removed (a one-process file of a long-lived parent)
        ours = bool(path) and bool(_NAME.fullmatch(Path(path).name))
    if ours:
        del env[PROFILE_ENV]
        if _USER_RANGE_ENV in env:
            env[_RANGE_ENV] = env.pop(_USER_RANGE_ENV)


def configure_fastdds(env=None, reader_queues=False, cache_dir=None) -> FastDdsSetup:
    """Write this process's Fast DDS profile and point the environment at it.

    Call before ``rclpy.init`` (module docstring: what and why).

    Parameters
    ----------
    env : dict, optional
        Environment to read and update (default ``os.environ``).
    reader_queues : bool
        Also let readers queue up to :data:`~swg_actuator.bag.qos.MAX_QUEUE` samples,
        with :data:`RECORDER_POOL` of them allocated at the start, and give user
        traffic a port of its own when the transports are this module's
        (analyzer_node's recorder).
    cache_dir : str or Path, optional
        Where to write the file (default ``$XDG_CACHE_HOME/swg_actuator`` or
        ``~/.cache/swg_actuator``, created mode 0700).

    Returns
    -------
    FastDdsSetup
        ``path`` None when nothing was written (``note`` says why).
    """
    env = os.environ if env is None else env
    rmw = env.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if not rmw.startswith('rmw_fastrtps'):
        return FastDdsSetup(None, False, f'RMW {rmw}: no Fast DDS profile')
    _forget_inherited(env)
    if env.get(PROFILE_ENV):
        return FastDdsSetup(None, True, f'the user\'s {PROFILE_ENV} is used as it is')
    try:
        domain = int(env.get('ROS_DOMAIN_ID', '') or 0)
    except ValueError:
        domain = 0                 # rcl refuses it with its own message
    port = fresh_udp_port(domain) if reader_queues else None
    transport, new_range, note = _transport_section(
        env, '' if port is None else _USER_PORT.format(port=port),
        _BUFFERS.format(n=RECORDER_RECEIVE_BUFFER) if reader_queues else '')
    port = port if transport else None        # the user's transports: their ports too
    body = transport + (_reader_profiles() if reader_queues else '')
    if not body:
        return FastDdsSetup(None, True, note)
    text = ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'{_HEADER}\n'
            '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
            f'{body}</profiles>\n')
    base = Path(cache_dir or Path(env.get('XDG_CACHE_HOME') or Path.home() / '.cache')
                / 'swg_actuator')
    # Named by content: processes with different settings never share a file.
    suffix = '' if port is None else f'_p{port}'
    path = base / f'fastdds_{hashlib.sha256(text.encode()).hexdigest()[:16]}{suffix}.xml'
    try:
        base.mkdir(mode=0o700, parents=True, exist_ok=True)
        if port is not None:
            _remove_old_port_files(base)
        if not path.is_file() or path.read_text() != text:
            tmp = base / f'.{path.name}.{os.getpid()}'
            tmp.write_text(text)
            os.replace(tmp, path)
    except OSError as exc:
        return FastDdsSetup(None, True, f'profile not written ({exc.strerror}): defaults')
    env[PROFILE_ENV] = str(path)
    if new_range is not None:
        env[_USER_RANGE_ENV] = env.get(_RANGE_ENV, '')
        env[_RANGE_ENV] = new_range
    return FastDdsSetup(path, not transport, note)
