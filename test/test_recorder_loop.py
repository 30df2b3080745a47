"""Recorder thread's ROS side: reader queues as deep as the recording asks (real Fast DDS)."""

import os

import numpy as np
import pytest
import subprocess
import sys

from swg_actuator.bag.qos import MAX_QUEUE, RECORD_DEPTH
from swg_actuator.nodes.fastdds import configure_fastdds

from ros_harness import child_env

# A transient-local publisher with 5000 states of history and a recorder that has not
# taken anything yet: everything published after the history must still be queued.
_QUEUE_CHECK = r'''
import sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
depth, n = int(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('queue_check')
keep = dict(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(Header, '/queue_check', QoSProfile(depth=5000, **keep))
sub = node.create_subscription(Header, '/queue_check', lambda m: None,
                               QoSProfile(depth=depth, **keep), raw=True)
end = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.01)
msg = Header()
for k in range(n):
    msg.stamp.nanosec = k
    pub.publish(msg)
# the reader acknowledges what entered its queue: wait until the writer has it all acked
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
taken = 0
while True:
    with sub.handle:
        item = sub.handle.take_message(sub.msg_type, True)
    if item is None:
        break
    taken += 1
print(taken)
'''


def _queued(env, depth, n):
    out = subprocess.run([sys.executable, '-c', _QUEUE_CHECK, str(depth), str(n)], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1])


def test_reader_queue_profile_lets_a_reader_hold_more_than_5000_samples(tmp_path):
    # Fast DDS's default max_samples (5000) caps any reader, whatever depth rclpy asks
    # for: a recorder that received 5000 states of a publisher's history has no room left
    env = child_env()
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    env['XDG_CACHE_HOME'] = str(tmp_path)
    assert configure_fastdds(env, reader_queues=True).path is not None
    n = RECORD_DEPTH + 2000
    assert _queued(env, RECORD_DEPTH + 5000, n) == n


def test_profile_respects_a_users_own_profile_and_other_middlewares(tmp_path):
    env = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml', 'HOME': str(tmp_path)}
    assert configure_fastdds(env, reader_queues=True).path is None
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == '/mine.xml'
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp', 'HOME': str(tmp_path)}
    assert configure_fastdds(env, reader_queues=True).path is None
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    env = {'XDG_CACHE_HOME': str(tmp_path)}
    path = configure_fastdds(env, reader_queues=True).path
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(path)
    assert f'<max_samples>{MAX_QUEUE}</max_samples>' in path.read_text()
    assert oct(os.stat(path.parent).st_mode & 0o777) == '0o700'


def test_recorder_thread_collects_messages_instead_of_waking_for_each(tmp_path):
    # three 1 kHz topics published apart: woken per message the thread paid a wait-set
    # rebuild and a take attempt on every subscription for each one (most of its CPU)
    import threading
    import time

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from swg_actuator.nodes.recorder_loop import RecorderLoop

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('rounds_check', context=ctx)
    got, done = [], threading.Event()
    n = 1500

    def on_message(name, data, info):
        got.append(name)
        if len(got) == 3 * n:
            done.set()
    loop = RecorderLoop(node, on_message, lambda *a: None, lambda *a: None)
    topics = [f'/rounds_{k}' for k in range(3)]
    pubs = [node.create_publisher(Header, t, QoSProfile(
        depth=5000, reliability=ReliabilityPolicy.RELIABLE)) for t in topics]
    try:
        for t in topics:
            loop.adapt(t, 'std_msgs/msg/Header')
        end = time.monotonic() + 30
        while min(p.get_subscription_count() for p in pubs) < 1 and time.monotonic() < end:
            time.sleep(0.01)
        loop.start()
        msg, t0 = Header(), time.monotonic()
        for k in range(n):
            for i, p in enumerate(pubs):
                time.sleep(max(0.0, t0 + (3 * k + i) / 3000 - time.monotonic()))
                p.publish(msg)
        elapsed = time.monotonic() - t0
        assert done.wait(60), f'{len(got)} of {3 * n} taken'
        # at most one round per 2 ms (plus the rounds while waiting for the last ones)
        assert loop.rounds <= (elapsed + 2.0) / 0.002
        assert loop.rounds < len(got) / 4                  # ≈ a dozen messages a round
    finally:
        loop.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_topic_subscribed_again_keeps_its_qos_and_delivers(tmp_path):
    # the recovery for a reader the middleware never delivered to: a new reader
    import threading
    import time

    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from swg_actuator.nodes.recorder_loop import RecorderLoop

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('resubscribe_check', context=ctx)
    got, subscribed = threading.Event(), []
    loop = RecorderLoop(node, lambda name, data, info: got.set(), lambda *a: None,
                        lambda *a: None, subscribed.append)
    pub = node.create_publisher(Header, '/again', QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    try:
        assert not loop.resubscribe('/again')               # nothing to replace yet
        end = time.monotonic() + 30
        while not node.get_publishers_info_by_topic('/again') and time.monotonic() < end:
            time.sleep(0.01)
        assert loop.adapt('/again', 'std_msgs/msg/Header')
        first, qos = loop._subs['/again'].sub, loop.subscribed('/again')
        assert qos.durability == 'transient_local'
        assert loop.resubscribe('/again')
        assert loop._subs['/again'].sub is not first and loop.subscribed('/again') == qos
        assert first not in node.subscriptions                # the old reader is gone
        assert subscribed == ['/again', '/again']
        loop.start()
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.01)
        pub.publish(Header())
        assert got.wait(30)
    finally:
        loop.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _canonical(msg):
    from rclpy.serialization import serialize_message
    from swg_actuator.nodes.raw_message import cdr_layout
    return serialize_message(msg)[:cdr_layout(msg)[0]]


def _hostile(raw, rng, n):
    """Mutations of a valid message: flips, cuts, extensions, forged lengths, noise."""
    yield raw
    yield raw + b'\0' * 8                        # trailing bytes: strict readers refuse
    yield raw[:-1]
    yield raw[:1] + bytes([1 - raw[1]]) + raw[2:]  # other byte order, same body
    for _ in range(n):
        b = bytearray(raw)
        kind = rng.integers(5)
        if kind == 0:
            for _ in range(rng.integers(1, 4)):
                b[rng.integers(len(b))] = rng.integers(256)
        elif kind == 1:
            b = b[:rng.integers(len(b))]
        elif kind == 2:
            b += bytes(rng.integers(0, 256, rng.integers(1, 24), dtype=np.uint8))
        elif kind == 3:
            b[12:16] = int(rng.integers(0, 64)).to_bytes(4, 'little')
        else:
            b = bytearray(rng.integers(0, 256, rng.integers(0, 96), dtype=np.uint8))
            if len(b) > 2 and rng.integers(2):
                b[0:2] = b'\x00\x01'
        yield bytes(b)


@pytest.mark.parametrize('type_name', ['geometry_msgs/msg/WrenchStamped',
                                       'geometry_msgs/msg/Vector3Stamped',
                                       'sensor_msgs/msg/JointState'])
def test_what_the_recorder_accepts_rosbags_decodes_whatever_the_bytes(type_name):
    # the recorder validates cheaply (length, frame_id bounds) instead of decoding; any
    # bytes it lets into a bag must be decodable by the strict reader, and none may
    # make it raise anything but ValueError
    from rosbags.typesys import get_typestore, Stores
    from swg_actuator.nodes.recorder_loop import decoder_for, message_class
    ts = get_typestore(Stores.ROS2_JAZZY)
    check = decoder_for(type_name)
    rng = np.random.default_rng(9)
    accepted = refused = 0
    for frame in ('', 'a', 'output', 'gear_ü', 'x' * 13):
        msg = message_class(type_name)()
        msg.header.frame_id = frame
        if type_name.endswith('JointState'):
            msg.name, msg.position, msg.effort = ['motor', 'output'], [1.0, 2.0], [3.0]
        for data in _hostile(_canonical(msg), rng, 600):
            try:
                check(data)
            except ValueError:
                refused += 1
                continue
            ts.deserialize_cdr(data, type_name)    # raises on anything strictly wrong
            accepted += 1
    assert accepted >= 10 and refused >= 1000


def test_joint_state_with_trailing_bytes_is_refused():
    # parse_joint_state ignores trailing bytes as Fast-CDR does; rosbags refuses them
    from sensor_msgs.msg import JointState
    from swg_actuator.nodes.recorder_loop import decoder_for
    raw = _canonical(JointState(name=['a'], position=[1.0]))
    decoder_for('sensor_msgs/msg/JointState')(raw)
    with pytest.raises(ValueError, match='ends at'):
        decoder_for('sensor_msgs/msg/JointState')(raw + b'\0' * 8)


def test_joint_state_layout_reads_what_parse_joint_state_reads_and_relearns():
    from sensor_msgs.msg import JointState
    from swg_actuator.nodes.raw_message import (JointStateLayout, parse_joint_state,
                                                strict_joint_state)
    check = JointStateLayout(strict_joint_state)
    rng = np.random.default_rng(3)
    for names, eff in ((['motor', 'output'], 2), (['motor', 'output'], 0), (['a'], 1)):
        for _ in range(5):                   # the same layout: remembered offsets
            msg = JointState(name=names, position=list(rng.normal(size=len(names))),
                             effort=list(rng.normal(size=eff)))
            msg.header.stamp.sec, msg.header.stamp.nanosec = 7, int(rng.integers(10**9))
            raw = _canonical(msg)
            assert check(raw) == parse_joint_state(raw)
        bad = bytearray(raw)
        bad[8:12] = (10**9).to_bytes(4, 'little')       # nanosec out of range
        with pytest.raises(ValueError):
            check(bytes(bad))


def test_the_recorders_middleware_events_are_delivered():
    # rclpy puts a subscription's event handlers in the subscription's callback group,
    # which no executor runs: `matched` and `message_lost` of the recorder's readers
    # were never seen (the recorder's middleware_lost count could not leave 0)
    import threading

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from swg_actuator.nodes.recorder_loop import RecorderLoop

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('events_check', context=ctx)
    matched, got_match = [], threading.Event()

    def on_matched(name, change):
        matched.append((name, change))
        got_match.set()
    loop = RecorderLoop(node, lambda *a: None, lambda *a: None, lambda *a: None,
                        on_matched=on_matched)
    try:
        loop.adapt('/events', 'std_msgs/msg/Header')
        loop.start()                      # no executor: the recorder thread alone
        pub = node.create_publisher(Header, '/events', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        assert got_match.wait(30), 'no matched event reached the recorder'
        assert matched[0] == ('/events', 1)
        got_match.clear()
        node.destroy_publisher(pub)
        assert got_match.wait(30), 'no unmatched event reached the recorder'
        assert matched[-1] == ('/events', -1)
    finally:
        loop.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_stop_takes_every_queued_message_not_one_batch(tmp_path):
    # A recorder seconds behind at SIGINT: its readers hold thousands of acknowledged
    # messages, which must all reach the bag (one batch of 500 per topic did).
    import time

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    from swg_actuator.nodes import recorder_loop
    from swg_actuator.nodes.recorder_loop import RecorderLoop

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('stop_check', context=ctx)
    got = []
    n = 6 * recorder_loop._BATCH + 7
    loop = RecorderLoop(node, lambda name, data, info: got.append(name),
                        lambda *a: None, lambda *a: None)
    pub = node.create_publisher(Header, '/stop_check', QoSProfile(
        depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        loop.adapt('/stop_check', 'std_msgs/msg/Header')
        end = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.01)
        for _ in range(n):
            pub.publish(Header())
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
        loop.stop()            # never started: everything is still in the reader's queue
        assert len(got) == n, f'{len(got)} of {n} taken at stop'
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
