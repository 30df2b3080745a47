"""Fast path for the 1 kHz loop: subscriptions read by the loop's own thread, not the executor.

Why.  rclpy's Python executors rebuild a wait set over every entity of the node on
each wake-up (parameter services, timers, ...); on this class of machine that costs
several hundred microseconds per message, so a 1 kHz state/command exchange through
the executor alone eats most of a core and falls behind under load (measured in
docs/ros_interface.md).  A :class:`PolledSubscription` belongs to a callback group
the executor never schedules; the loop thread takes its messages directly
(``take``) or blocks on a one-entry wait set (``wait``).  Parameters, services and
slow timers stay with the ordinary executor in the main thread.

``_rclpy.WaitSet`` and ``Subscription.handle.take_message`` are what rclpy's own
executors call; they are internal API, stable from Humble to Jazzy.

What arrives on a subscription is untrusted: whatever a decoder raises on it, the
message is counted and returned as ``(None, info)``.  The thread that polls is a
:class:`~swg_actuator.nodes.loop_thread.LoopThread`.
"""

import time

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from swg_actuator.nodes.loop_thread import describe_error

__all__ = ['PolledSubscription', 'NeverScheduled', 'SubscriberCheck']


class _NeverScheduled(CallbackGroup):
    """A callback group the executor never runs (its entities are polled instead).

    That includes the subscriptions' middleware events, which rclpy puts in the same
    group.  An executor let run them was seen spinning in its wait loop, GIL held,
    while its subscription's thread waited on a 1 kHz /clock (setpoint_node published
    nothing; rmw_fastrtps_cpp 8.4.3).  Whoever polls the subscription handles its
    events, as :class:`~swg_actuator.nodes.recorder_loop.RecorderLoop` does.
    """

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


#: Public name: nodes that poll several subscriptions themselves (analyzer_node) use it.
NeverScheduled = _NeverScheduled


class PolledSubscription:
    """A subscription whose messages are taken by the caller's thread.

    Parameters
    ----------
    node : rclpy.node.Node
        Owner (the subscription appears in the graph under this node).
    msg_type, topic, qos
        As for ``Node.create_subscription``.
    decode : callable(bytes) -> object, optional
        Take messages serialized and decode them with this function instead of
        rclpy's typed take (e.g. :func:`~swg_actuator.nodes.raw_message.
        parse_joint_state`, a fifth of the cost).  Data it refuses (ValueError)
        is returned as ``(None, info)``.
    """

    def __init__(self, node, msg_type, topic, qos, decode=None):
        self._type = msg_type
        self._decode = decode
        self._context = node.context
        self.sub = node.create_subscription(msg_type, topic, lambda msg: None, qos,
                                            callback_group=_NeverScheduled())
        self._wait_set = None
        #: Messages taken but not decodable (returned as ``(None, info)``).
        self.undecodable = 0
        #: One line on the last of them ('' if none).
        self.last_error = ''

    def take(self):
        """Return ``(msg, info)`` of the next queued message, or None.

        ``info`` holds ``source_timestamp`` and ``received_timestamp`` (ns, system clock).
        A message the decoder refuses, whatever it raises, is counted in
        :attr:`undecodable` and returned as ``(None, info)``; so is a take that the
        middleware itself fails (then ``source_timestamp`` is 0).
        """
        try:
            with self.sub.handle:
                item = self.sub.handle.take_message(self._type, self._decode is not None)
        except Exception as exc:  # noqa: BLE001 - the wire must not end the loop
            if not self._context.ok():
                raise                       # shutting down: the caller's loop ends
            self._refused(exc)
            return None, {'source_timestamp': 0, 'received_timestamp': time.time_ns()}
        if item is None or self._decode is None:
            return item
        try:
            return self._decode(item[0]), item[1]
        except Exception as exc:  # noqa: BLE001 - any bytes may arrive: count, never die
            self._refused(exc)
            return None, item[1]

    def _refused(self, exc):
        self.undecodable += 1
        self.last_error = describe_error(exc)

    def take_all(self):
        """Return every queued ``(msg, info)``, oldest first.

        A failed take by the middleware ends the batch (it could repeat forever).
        """
        out = []
        while True:
            item = self.take()
            if item is None:
                return out
            out.append(item)
            if item[0] is None and item[1]['source_timestamp'] == 0:
                return out

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until a message is queued; return True if one is."""
        with self.sub.handle, self._context.handle:
            if self._wait_set is None:
                self._wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self._context.handle)
            ws = self._wait_set
            ws.clear_entities()
            ws.add_subscription(self.sub.handle)
            ws.wait(int(timeout * 1e9))
            return bool(ws.get_ready_entities('subscription'))


class SubscriberCheck:
    """Whether a publisher has subscribers, asked of the middleware every ``every`` calls.

    A loop publishing a volatile topic that nobody reads still pays for each message
    (Fast DDS stores it in the writer's history; in a profile of sim_node's one-joint
    loop on a 2-core machine, 2026-12-15, the line writing motor_states without a
    reader, an environment lookup included, took 6.2 % of the process's samples).
    The count is asked of rmw only every ``every`` calls, not every period: a new
    subscriber gets its first message at most ``every`` periods after it matched.
    Not for transient-local topics, whose history a late subscriber is owed.

    Examples
    --------
    >>> class Pub:
    ...     count = 0
    ...     def get_subscription_count(self):
    ...         return self.count
    >>> pub = Pub()
    >>> listened = SubscriberCheck(pub, every=3)
    >>> listened(), listened()
    (False, False)
    >>> pub.count = 1
    >>> listened(), listened()       # noticed at the next refresh
    (False, True)
    """

    __slots__ = ('_pub', '_every', '_left', '_listened')

    def __init__(self, publisher, every: int):
        self._pub = publisher
        self._every = max(1, int(every))
        self._left = 0
        self._listened = False

    def __call__(self) -> bool:
        """Return True if the publisher had subscribers at the last refresh."""
        self._left -= 1
        if self._left <= 0:
            self._left = self._every
            self._listened = self._pub.get_subscription_count() > 0
        return self._listened
