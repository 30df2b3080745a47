"""The recorder's ROS side: raw subscriptions taken by one thread through one wait set.

Through the executor every 1 kHz message costs a wait-set rebuild over all of the
node's entities (measured: 126 % CPU at 2000 msg/s, 73 % with this thread).  So the
subscriptions belong to a callback group the executor never runs
(:class:`~swg_actuator.nodes.polling.NeverScheduled`) and this thread blocks on a wait
set over all of them, taking each message serialized.  Every message is handed to
``on_message``; an exception from it is logged and counted, never fatal to the thread.
QoS follows the publishers (:func:`swg_actuator.bag.qos.adapt_request_to_offers`).

The subscription queues are the recorder's only buffer: a reliable keep_last reader
acknowledges a sample when it enters the queue, and a sample arriving at a full queue
evicts the oldest unread one without a word.  Fast DDS limits a reader to 5000 samples
(its default ``max_samples``) whatever the depth asked for;
:func:`swg_actuator.nodes.fastdds.configure_fastdds` lifts that limit for the
recorder's process before rclpy starts, and gives each of its readers a sample pool
of ``RECORD_DEPTH`` from the start, so that a backlog adds only payload bytes.
"""

from contextlib import ExitStack
import importlib
import threading
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from swg_actuator.bag.qos import adapt_request_to_offers, QosProfile as Offer
from swg_actuator.nodes.polling import NeverScheduled
from swg_actuator.nodes.raw_message import JointStateLayout, strict_joint_state

__all__ = ['RecorderLoop', 'offers', 'decoder_for', 'message_class', 'fixed_layout_check',
           'FIXED_LAYOUT_DOUBLES']

# Messages taken from one subscription per wake-up, so that one busy topic (a
# 5000-deep history replay) cannot hold the others back for long.
_BATCH = 500
# Pause after each round of takes (s).  Each round costs a wait-set rebuild and one take
# attempt per subscription whatever it finds; woken per message (six 1 kHz topics arrive
# apart) the thread spent most of its time on that.  The queues hold 10 s, so 2 ms of
# collecting costs nothing but bounds the rounds to 500/s, each taking a dozen messages.
_COALESCE_S = 0.002


def message_class(type_name):
    """Return the rosidl class of ``pkg/msg/Type`` (ImportError/AttributeError if absent)."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


#: Types made of a ``std_msgs/Header`` and a fixed number of float64 only: their whole
#: layout follows from the frame_id length, so a length check validates them.
FIXED_LAYOUT_DOUBLES = {
    'geometry_msgs/msg/WrenchStamped': 6,
    'geometry_msgs/msg/Vector3Stamped': 3,
    'geometry_msgs/msg/PointStamped': 3,
    'geometry_msgs/msg/QuaternionStamped': 4,
    'geometry_msgs/msg/TwistStamped': 6,
    'geometry_msgs/msg/AccelStamped': 6,
}
_NS_PER_S = 1_000_000_000


def fixed_layout_check(type_name, doubles):
    """Return ``check(bytes) -> None`` for a Header + ``doubles`` float64 message.

    XCDR1 (either byte order): 4-byte encapsulation ``00 00`` / ``00 01``, int32 sec,
    uint32 nanosec (below 10⁹), uint32 frame_id length n (NUL included, n ≥ 1), n bytes
    of NUL-terminated UTF-8, padding to 8 (counted from the end of the encapsulation),
    then the doubles.  The length must be exactly the canonical one: a strict reader
    (``rosbags``) refuses trailing bytes.  Every float64 bit pattern is a value, so
    nothing else can be wrong.  About 1 µs, against 10–15 µs for rclpy's decode.

    Raises
    ------
    ValueError
        For any bytes that are not such a message.
    """
    short = type_name.rsplit('/', 1)[-1]
    tail = 8 * int(doubles)

    def check(data):
        end = len(data)
        if end < 16 or data[0] != 0 or data[1] > 1:
            raise ValueError(f'malformed {short}: {end} bytes, encapsulation '
                             f'{bytes(data[:4]).hex() or "(empty)"}')
        order = 'little' if data[1] else 'big'
        if int.from_bytes(data[8:12], order) >= _NS_PER_S:
            raise ValueError(f'malformed {short}: header.stamp.nanosec >= 10^9')
        n = int.from_bytes(data[12:16], order)
        rel = 12 + n
        want = 4 + rel + (-rel % 8) + tail
        if n < 1 or end != want:
            raise ValueError(f'malformed {short}: {end} bytes, frame_id length {n} '
                             f'gives {want if n >= 1 else "none"}')
        if data[15 + n] != 0:
            raise ValueError(f'malformed {short}: frame_id is not NUL-terminated')
        if n > 1:
            try:
                bytes(data[16:15 + n]).decode()
            except UnicodeDecodeError:
                raise ValueError(f'malformed {short}: frame_id is not UTF-8') from None
    return check


def decoder_for(type_name):
    """Return ``decode(bytes) -> message or None`` that raises on data that cannot be decoded.

    JointState goes through :class:`JointStateLayout` (≈ 2 µs; one per topic), the Header + float64
    types of :data:`FIXED_LAYOUT_DOUBLES` through :func:`fixed_layout_check` (≈ 1 µs,
    returns None: only validated), others through rclpy's typesupport (≈ 10–15 µs).  All
    raise on truncated or inconsistent CDR (rclpy raises ``RMWError``, so callers catch
    ``Exception``).
    """
    if type_name == 'sensor_msgs/msg/JointState':
        return JointStateLayout(strict_joint_state)
    if type_name in FIXED_LAYOUT_DOUBLES:
        message_class(type_name)             # the type must exist here to be recorded
        return fixed_layout_check(type_name, FIXED_LAYOUT_DOUBLES[type_name])
    cls = message_class(type_name)
    return lambda data: deserialize_message(data, cls)


def _ns(duration):
    return int(duration.nanoseconds)


def offers(node, topic):
    """Return the offered QoS of ``topic``'s publishers as :class:`~swg_actuator.bag.qos.QosProfile`."""  # noqa: E501
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        q = info.qos_profile
        out.append(Offer(
            reliability=('best_effort' if q.reliability == ReliabilityPolicy.BEST_EFFORT
                         else 'reliable'),
            durability=('transient_local' if q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        else 'volatile'),
            history=q.history.name.lower(), depth=int(q.depth),
            deadline_ns=_ns(q.deadline), lifespan_ns=_ns(q.lifespan),
            liveliness=q.liveliness.name.lower(),
            liveliness_lease_ns=_ns(q.liveliness_lease_duration),
            avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions)))
    return out


class _Sub:
    __slots__ = ('name', 'type', 'sub', 'qos')


class RecorderLoop:
    """Raw subscriptions of one node, drained by one thread.

    Parameters
    ----------
    node : rclpy.node.Node
        Owner of the subscriptions.
    on_message : callable(name, data, info)
        Called on the recorder thread for every message; ``info`` holds
        ``source_timestamp`` and ``received_timestamp`` (ns).
    on_lost : callable(name, count)
        Middleware ``message_lost`` events.
    on_error : callable(name, exc)
        An exception escaped ``on_message`` (the thread goes on).
    on_subscribed : callable(name), optional
        A new subscription of ``name`` was made (the publishers' history may be
        delivered again).
    on_matched : callable(name, change), optional
        ``change`` writers matched (> 0) or unmatched (< 0) a subscription of
        ``name``.

    All of them run on the recorder thread.
    """

    def __init__(self, node, on_message, on_lost, on_error, on_subscribed=None,
                 on_matched=None):
        self._node = node
        self._on_message, self._on_lost, self._on_error = on_message, on_lost, on_error
        self._on_subscribed = on_subscribed or (lambda name: None)
        self._on_matched = on_matched or (lambda name, change: None)
        self._lock = threading.Lock()        # guards the subscription set
        self._subs = {}
        self._never = NeverScheduled()
        self._running = False
        self._thread = None
        #: Rounds of takes so far (wake-ups of the thread, timeouts included).
        self.rounds = 0

    def subscribed(self, name):
        """Return the SubscriptionQos ``name`` is subscribed with, None if it is not."""
        s = self._subs.get(name)
        return None if s is None else s.qos

    def adapt(self, name, type_name):
        """(Re-)subscribe ``name`` if its publishers' offers call for another QoS.

        Returns True when a new subscription was made (``on_subscribed`` was told).
        """
        s = self._subs.get(name)
        qos = adapt_request_to_offers(name, offers(self._node, name),
                                      default=None if s is None else s.qos)
        if s is not None and (s.qos.reliability, s.qos.durability) == (
                qos.reliability, qos.durability):
            return False
        for text in qos.warnings:
            self._node.get_logger().warn(text)
        self._subscribe(name, type_name, qos)
        return True

    def resubscribe(self, name):
        """Replace ``name``'s subscription by a new one with the same QoS; False if none.

        For a reader that the middleware never delivered to although the topic has
        publishers (see :class:`~swg_actuator.nodes.analyzer_support.SilenceWatch`): a
        new reader is discovered and matched afresh.
        """
        s = self._subs.get(name)
        if s is None:
            return False
        self._subscribe(name, s.type, s.qos)
        return True

    def _subscribe(self, name, type_name, qos):
        cls = message_class(type_name)
        with self._lock:
            s = self._subs.get(name)
            if s is not None:
                self._node.destroy_subscription(s.sub)
            s = self._subs[name] = _Sub()
            s.name, s.type, s.qos = name, type_name, qos
            # before the new subscription exists: its first matched event counts after
            self._on_subscribed(name)

            def lost(info, name=name):
                self._on_lost(name, info.total_count_change)

            def matched(info, name=name):
                self._on_matched(name, info.current_count_change)

            s.sub = self._node.create_subscription(
                cls, name, lambda data: None, QoSProfile(
                    history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                    reliability=(ReliabilityPolicy.RELIABLE if qos.reliability == 'reliable'
                                 else ReliabilityPolicy.BEST_EFFORT),
                    durability=(DurabilityPolicy.TRANSIENT_LOCAL
                                if qos.durability == 'transient_local'
                                else DurabilityPolicy.VOLATILE)),
                raw=True, callback_group=self._never,
                event_callbacks=SubscriptionEventCallbacks(message_lost=lost,
                                                           matched=matched))

    def start(self):
        """Start the recorder thread."""
        self._running = True
        self._thread = threading.Thread(target=self._run, name='recorder', daemon=True)
        self._thread.start()

    def stop(self, timeout=2.0):
        """Stop the thread, then take everything still queued (context still valid).

        Every queue to its end, not one batch of each: a recorder behind by seconds at
        SIGINT (seen: 8 s on a busy machine) would otherwise close its bag without
        the thousands of states its readers had already acknowledged.
        """
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout)
        if self._node.context.ok():
            with self._lock:
                for s in list(self._subs.values()):
                    while self._drain(s) == _BATCH:
                        pass

    def _run(self):
        wait_set, size = None, None
        ctx = self._node.context
        while self._running:
            with self._lock:
                subs = list(self._subs.values())
                # The subscriptions' middleware events (matched, message_lost, QoS
                # warnings) are this thread's too: rclpy gives them the subscription's
                # callback group, which no executor runs (polling._NeverScheduled).
                events = [(s.name, h) for s in subs for h in s.sub.event_handlers]
                try:
                    with ExitStack() as stack:
                        for s in subs:
                            stack.enter_context(s.sub.handle)
                        for _, h in events:
                            stack.enter_context(h)
                        stack.enter_context(ctx.handle)
                        if size != (len(subs), len(events)):
                            size = (len(subs), len(events))
                            wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, len(events),
                                                      ctx.handle)
                        wait_set.clear_entities()
                        for s in subs:
                            wait_set.add_subscription(s.sub.handle)
                        for _, h in events:
                            h.add_to_wait_set(wait_set)
                        wait_set.wait(50_000_000)          # ns: wake to see _running
                        taken = [(name, h, h.take_data()) for name, h in events
                                 if h.is_ready(wait_set)]
                    for s in subs:
                        self._drain(s)
                    for name, h, data in taken:
                        self._event(name, h, data)
                    self.rounds += 1
                except Exception:
                    if ctx.ok() and self._running:
                        raise
                    return                                 # shutting down
            time.sleep(_COALESCE_S)

    def _event(self, name, handler, data):
        if not data:
            return
        try:
            handler.callback(data)
        except Exception as exc:  # noqa: BLE001 - an event must not end recording
            self._on_error(name, exc)

    def _drain(self, s):
        """Take up to ``_BATCH`` messages of ``s``; return how many were taken."""
        sub = s.sub
        handle, msg_type, name, on_message = sub.handle, sub.msg_type, s.name, self._on_message
        with handle:                       # once per batch, not per message
            take = handle.take_message
            for k in range(_BATCH):
                item = take(msg_type, True)
                if item is None:
                    return k
                try:
                    on_message(name, *item)
                except Exception as exc:  # noqa: BLE001 - one message must not end recording
                    self._on_error(name, exc)
        return _BATCH
