"""The nodes' Fast DDS profile: no shared-memory transport, and the user's settings kept.

A process SIGKILLed while it holds a Fast DDS shared-memory port's mutex leaves every
writer that next pushes to the port blocked for good (a soak: setpoint_node's loop
thread stuck in ``SharedMemManager::Port::regenerate_port``, SIGINT ignored).  The
unit tests check what :func:`configure_fastdds` writes for each environment; the
process tests check, in ``/proc/<pid>/maps``, that a real node maps no Fast DDS
shared-memory segment while a probe using rmw's defaults (shared memory on) still
gets its messages, and that ``SWG_FASTDDS_SHM=1`` gives the segments back.
"""

import os
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from sensor_msgs.msg import JointState

from swg_actuator.nodes.fastdds import (configure_fastdds, KEEP_SHM_ENV, PROFILE_ENV,
                                        RECORDER_RECEIVE_BUFFER)

from ros_harness import child_env, NodeProcess, Probe

ROOT = Path(__file__).resolve().parents[1]
NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def _rtps(path):
    root = ET.parse(path).getroot()
    part = root.find(f'{NS}participant')
    return None if part is None else part.find(f'{NS}rtps')


def test_localhost_range_is_emulated_in_the_profile_without_shared_memory(tmp_path):
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'XDG_CACHE_HOME': str(tmp_path),
           'ROS_STATIC_PEERS': '192.168.0.7; robot.local'}
    setup = configure_fastdds(env)
    assert setup.path is not None and not setup.shared_memory
    # rmw_fastrtps adds shared memory itself for LOCALHOST: the profile does LOCALHOST
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    rtps = _rtps(setup.path)
    assert rtps.find(f'{NS}useBuiltinTransports').text == 'false'
    assert rtps.find(f'{NS}userTransports/{NS}transport_id').text == 'swg_udpv4'
    peers = [a.text for a in rtps.find(f'{NS}builtin/{NS}initialPeersList').iter(f'{NS}address')]
    assert peers == ['127.0.0.1', '192.168.0.7', 'robot.local']
    desc = ET.parse(setup.path).getroot().find(f'{NS}transport_descriptors')
    assert desc.find(f'.//{NS}type').text == 'UDPv4'
    assert desc.find(f'.//{NS}maxInitialPeersRange').text == '32'


def test_default_range_only_replaces_the_transports(tmp_path):
    env = {'XDG_CACHE_HOME': str(tmp_path)}
    setup = configure_fastdds(env)
    rtps = _rtps(setup.path)
    assert rtps.find(f'{NS}useBuiltinTransports').text == 'false'
    assert rtps.find(f'{NS}builtin') is None          # discovery as rmw sets it
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env
    assert ET.parse(setup.path).getroot().find(f'{NS}data_reader') is None


@pytest.mark.parametrize('extra, kept', [
    ({KEEP_SHM_ENV: '1'}, 'SWG_FASTDDS_SHM=1'),
    ({'FASTDDS_BUILTIN_TRANSPORTS': 'SHM'}, 'FASTDDS_BUILTIN_TRANSPORTS'),
    ({'ROS_LOCALHOST_ONLY': '1'}, 'ROS_LOCALHOST_ONLY'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT'}, 'SYSTEM_DEFAULT'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'}, 'OFF'),
])
def test_the_users_transport_choices_are_left_alone(tmp_path, extra, kept):
    env = dict(extra, XDG_CACHE_HOME=str(tmp_path))
    setup = configure_fastdds(env)
    assert setup.path is None and setup.shared_memory and kept in setup.note
    assert PROFILE_ENV not in env and env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == \
        extra.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    # the recorder still gets its deep queues, and nothing about transports
    setup = configure_fastdds(dict(env), reader_queues=True)
    root = ET.parse(setup.path).getroot()
    assert root.find(f'{NS}data_reader') is not None and root.find(f'{NS}participant') is None


def test_a_child_process_starts_from_the_users_settings_not_the_parents_profile(tmp_path):
    parent = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'XDG_CACHE_HOME': str(tmp_path)}
    configure_fastdds(parent)                       # no reader queues in the parent
    child = dict(parent)                             # what a subprocess inherits
    setup = configure_fastdds(child, reader_queues=True)
    assert child['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    assert setup.path != Path(parent[PROFILE_ENV])
    root = ET.parse(setup.path).getroot()
    assert root.find(f'{NS}data_reader') is not None
    assert root.find(f'{NS}participant/{NS}rtps/{NS}builtin/{NS}initialPeersList') is not None
    # a profile that is not ours is the user's, whatever its name
    mine = tmp_path / 'fastdds_mine.xml'
    mine.write_text('<profiles/>')
    user = {PROFILE_ENV: str(mine), 'XDG_CACHE_HOME': str(tmp_path)}
    assert configure_fastdds(user).path is None and user[PROFILE_ENV] == str(mine)


def _user_port(path):
    loc = _rtps(path).find(f'{NS}defaultUnicastLocatorList')
    return None if loc is None else int(loc.find(f'.//{NS}port').text)


def test_the_recorder_gets_a_user_data_port_of_its_own(tmp_path):
    # a recorder started after a SIGKILLed one took the dead one's ports (lowest free
    # participant id) and with them samples its writer had not matched it for
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'XDG_CACHE_HOME': str(tmp_path)}
    first = configure_fastdds(dict(env), reader_queues=True)
    second = configure_fastdds(dict(env), reader_queues=True)
    ports = _user_port(first.path), _user_port(second.path)
    assert None not in ports and ports[0] != ports[1]
    assert not any(7400 <= p < 7650 for p in ports)     # not domain 0's well-known ports
    assert first.path.name.endswith(f'_p{ports[0]}.xml')
    assert _user_port(configure_fastdds(dict(env)).path) is None     # other nodes: none
    size = ET.parse(first.path).getroot().find(f'.//{NS}receiveBufferSize')
    assert size is not None and int(size.text) == RECORDER_RECEIVE_BUFFER
    assert ET.parse(configure_fastdds(dict(env)).path).getroot().find(
        f'.//{NS}receiveBufferSize') is None
    # the user's transports keep their ports
    user = dict(env, FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    assert ET.parse(configure_fastdds(user, reader_queues=True).path).getroot().find(
        f'{NS}participant') is None


def test_old_one_process_profiles_are_removed(tmp_path):
    import time
    env = {'XDG_CACHE_HOME': str(tmp_path)}
    base = tmp_path / 'swg_actuator'
    base.mkdir()
    old = base / 'fastdds_0123456789abcdef_p40000.xml'
    fresh = base / 'fastdds_0123456789abcdef_p40001.xml'
    shared = base / 'fastdds_0123456789abcdef.xml'
    other = base / 'fastdds_notours_p40002.xml'
    for f in (old, fresh, shared, other):
        f.write_text('<profiles/>')
    day_ago = time.time() - 2 * 24 * 3600
    for f in (old, shared, other):
        os.utime(f, (day_ago, day_ago))
    configure_fastdds(env, reader_queues=True)
    assert not old.exists()
    assert fresh.exists() and shared.exists() and other.exists()
    # a child of a long-lived parent whose one-process file is gone starts from the
    # user's settings, as when it is there
    child = dict(env, **{PROFILE_ENV: str(old)})
    setup = configure_fastdds(child)
    assert setup.path is not None and child[PROFILE_ENV] == str(setup.path)


def _fastdds_segments(pid):
    maps = Path(f'/proc/{pid}/maps').read_text()
    return {line.split()[-1] for line in maps.splitlines() if '/dev/shm/fastrtps' in line}


@pytest.mark.parametrize('keep_shm', [False, True])
def test_a_node_maps_no_shared_memory_and_still_talks_to_an_rmw_default_peer(
        tmp_path, keep_shm, monkeypatch):
    if keep_shm:
        monkeypatch.setenv(KEEP_SHM_ENV, '1')
    probe = Probe(f'fastdds_probe_{int(keep_shm)}')     # rmw defaults: shared memory on
    got = probe.collect(JointState, '/setpoint', lambda m: m.position[0])
    node = NodeProcess('setpoint_node', ['-p', 'rate:=200.0', '-p', 'waveform:=sine'],
                       log_dir=tmp_path)
    try:
        probe.spin_until(lambda: len(got) >= 50, 60.0, '50 setpoints from setpoint_node')
        segments = _fastdds_segments(node.proc.pid)
        assert (len(segments) > 0) == keep_shm, segments
        assert _fastdds_segments(os.getpid()), 'the probe should use shared memory'
    finally:
        assert node.stop() == 0, node.log()
        probe.close()


def test_the_recorder_process_takes_both_settings(tmp_path):
    """analyzer_node's main writes UDP-only transports and deep reader queues.

    rclpy.init is replaced by a print of the profile path: what main set up before
    rclpy would start is what is checked, without starting a node.
    """
    code = ('import os, sys\n'
            'from swg_actuator.nodes import runtime\n'
            'runtime.rclpy.init = lambda **kw: sys.exit(print(os.environ["'
            + PROFILE_ENV + '"]))\n'
            'from swg_actuator.nodes.analyzer_node import main\n'
            'main([])\n')
    env = dict(child_env(), XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=str(ROOT))
    env.pop(PROFILE_ENV, None)
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=120)
    path = Path(out.stdout.strip().splitlines()[-1])
    root = ET.parse(path).getroot()
    assert root.find(f'{NS}data_reader') is not None
    assert root.find(f'{NS}participant/{NS}rtps/{NS}useBuiltinTransports').text == 'false'


# A process set up as the recorder: its participant's sockets, (port, SO_RCVBUF) each.
_SOCKETS = r'''
import json, os, socket, sys
from swg_actuator.nodes.fastdds import configure_fastdds
setup = configure_fastdds(reader_queues=True)
import rclpy
rclpy.init()
node = rclpy.create_node('socket_check')
out = []
for fd in os.listdir('/proc/self/fd'):
    try:
        s = socket.socket(fileno=os.dup(int(fd)))
    except OSError:
        continue
    try:
        if s.type == socket.SOCK_DGRAM:
            out.append((s.getsockname()[1], s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)))
    except OSError:
        pass
    finally:
        s.detach()
print(json.dumps({'profile': str(setup.path), 'sockets': out}))
'''


def test_a_real_recorder_listens_on_its_own_port_with_a_deep_buffer(tmp_path):
    # participant k of domain d listens on 7400 + 250 d + 10 + 2 k (discovery) and
    # + 11 + 2 k (user data): a recorder restarted after a SIGKILL is the dead one's k
    import json
    from ros_harness import DOMAIN_ID
    env = dict(child_env(), XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=str(ROOT))
    env.pop(PROFILE_ENV, None)
    out = subprocess.run([sys.executable, '-c', _SOCKETS], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    ports = dict(got['sockets'])
    base = 7400 + 250 * DOMAIN_ID
    discovery = [p for p in ports if base + 10 <= p < base + 250 and (p - base) % 2 == 0]
    assert discovery, ports                                  # discovery: well-known
    assert not [p for p in ports if p - 1 in discovery], ports   # user data: not there
    user = _user_port(got['profile'])
    assert user in ports, (user, ports)
    # Linux reports twice what was set, at most twice net.core.rmem_max
    rmem_max = int(Path('/proc/sys/net/core/rmem_max').read_text())
    assert ports[user] >= 2 * min(RECORDER_RECEIVE_BUFFER, rmem_max), ports[user]


def test_recording_readers_allocate_their_live_depth_and_others_stay_small(tmp_path):
    from swg_actuator.bag.qos import MAX_QUEUE, RECORD_DEPTH
    from swg_actuator.nodes.fastdds import SMALL_POOL, SMALL_POOL_READERS
    setup = configure_fastdds({'XDG_CACHE_HOME': str(tmp_path)}, reader_queues=True)
    readers = {r.get('profile_name'): r for r in ET.parse(setup.path).getroot().iter(
        f'{NS}data_reader')}

    def limits(r):
        q = r.find(f'{NS}topic/{NS}resourceLimitsQos')
        return {t: int(q.find(f'{NS}{t}').text) for t in (
            'max_samples', 'max_samples_per_instance', 'allocated_samples')}

    default = [r for r in readers.values() if r.get('is_default_profile') == 'true']
    assert len(default) == 1
    assert limits(default[0]) == {'max_samples': MAX_QUEUE, 'max_samples_per_instance': MAX_QUEUE,
                                  'allocated_samples': RECORD_DEPTH}
    assert set(readers) - {default[0].get('profile_name')} == set(SMALL_POOL_READERS)
    for name in SMALL_POOL_READERS:
        assert limits(readers[name])['allocated_samples'] == SMALL_POOL, name
        assert limits(readers[name])['max_samples'] == MAX_QUEUE, name      # still deep
    # the nodes that record nothing get no reader profile at all
    plain = configure_fastdds({'XDG_CACHE_HOME': str(tmp_path)})
    assert ET.parse(plain.path).getroot().find(f'{NS}data_reader') is None


# A reader set up as the recorder's (argv[1] 'control': its pool at allocated_samples
# 100, as Fast DDS grows one by default), left unspun while a backlog queues up:
# malloc's bytes in use (glibc mallinfo2) before rclpy, after the node, after the
# subscription and with the backlog queued.
_BACKLOG = r'''
import json, sys
from swg_actuator.nodes import fastdds
from swg_actuator.nodes.heap import heap_bytes
if sys.argv[1] == 'control':
    fastdds.RECORDER_POOL = 100
fastdds.configure_fastdds(reader_queues=True)
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
use = lambda: heap_bytes()['in_use']
out = {'before': use()}
rclpy.init()
node = rclpy.create_node('backlog_reader')
out['node'] = use()
got = [0]
node.create_subscription(JointState, '/backlog', lambda m: got.__setitem__(0, got[0] + 1),
                         QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
out['subscribed'] = use()
print(json.dumps(out), flush=True)
sys.stdin.readline()            # the writer has all its samples acknowledged: queued here
out['full'] = use()
while got[0] < int(sys.argv[2]):
    rclpy.spin_once(node, timeout_sec=1.0)
out['taken'] = got[0]
print(json.dumps(out), flush=True)
'''


def _backlog_heap(tmp_path, mode, n):
    """Run :data:`_BACKLOG` against *n* queued JointStates; its heap figures (MiB)."""
    import json
    import time
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    env = dict(child_env(), XDG_CACHE_HOME=str(tmp_path / mode), PYTHONPATH=str(ROOT))
    env.pop(PROFILE_ENV, None)
    reader = subprocess.Popen([sys.executable, '-c', _BACKLOG, mode, str(n)], env=env,
                              text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    probe = Probe(f'backlog_writer_{mode}')
    try:
        json.loads(reader.stdout.readline())
        pub = probe.node.create_publisher(
            JointState, '/backlog', QoSProfile(depth=n, reliability=ReliabilityPolicy.RELIABLE))
        probe.spin_until(lambda: pub.get_subscription_count() > 0, 60.0, 'the reader')
        msg = JointState(name=[f'joint_{k}' for k in range(6)], position=[0.1] * 6,
                         velocity=[0.2] * 6, effort=[0.3] * 6)
        for k in range(n):
            msg.header.stamp.nanosec = k
            pub.publish(msg)
            if k % 50 == 49:
                # paced: a burst overflows the reader's socket, and a lost sample is
                # repaired only at the writer's next heartbeat
                time.sleep(0.002)
        assert pub.wait_for_all_acked(Duration(seconds=60.0)), 'the reader acknowledged'
        reader.stdin.write('take\n')
        reader.stdin.flush()
        out = json.loads(reader.stdout.readline())
    finally:
        probe.close()
        reader.kill()
        reader.wait()
    assert out['taken'] == n, out
    return {'node': (out['node'] - out['before']) / 2**20,
            'pool': (out['subscribed'] - out['node']) / 2**20,
            'backlog': (out['full'] - out['subscribed']) / 2**20}


def test_a_recording_readers_backlog_takes_under_half_the_new_memory(tmp_path):
    """The pool's samples are there from the start; a backlog adds only payload bytes.

    Control: the same reader with ``allocated_samples`` 100, whose pool grows with each
    new deepest backlog and is never given back (Fast DDS ``PREALLOCATED_WITH_REALLOC``,
    what rmw gives every reader).  What a preallocated slot still takes when first used
    is its payload's bytes beyond the type's initial size (about 220 B for these
    JointStates).  Measured on 2026-12-22 on a 2-core machine (rmw_fastrtps_cpp 8.4.3),
    a 5000-sample backlog, three runs: +1.07 to +1.09 MiB against +3.07 MiB, the pool
    4.8 MiB at creation; a node's creation 6.3 MiB of heap with rmw's service readers
    kept small, 39.6 MiB with them at the recorder's pool (2026-12-21).
    """
    from swg_actuator.bag.qos import RECORD_DEPTH
    n = RECORD_DEPTH // 2
    mine, control = (_backlog_heap(tmp_path, mode, n) for mode in ('recorder', 'control'))
    assert mine['pool'] > RECORD_DEPTH * 300 / 2**20, mine        # allocated at the start
    assert control['pool'] < 0.25 * mine['pool'], control
    assert control['backlog'] > n * 300 / 2**20, control          # the control grew
    assert mine['backlog'] < 0.5 * control['backlog'], (mine, control)
    # with rmw's service and graph readers at the recorder's pool a node's creation
    # took 39.6 MiB (2026-12-21)
    assert mine['node'] < 15.0, mine
