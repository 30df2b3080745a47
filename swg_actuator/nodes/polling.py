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
"""

import os
import threading
import time

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

__all__ = ['LoopThread', 'PolledSubscription', 'NeverScheduled', 'precise_sleep_until',
           'reduce_timer_slack', 'set_realtime_priority']


class _NeverScheduled(CallbackGroup):
    """A callback group the executor never runs (its entities are polled instead)."""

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

    def take(self):
        """Return ``(msg, info)`` of the next queued message, or None.

        ``info`` holds ``source_timestamp`` and ``received_timestamp`` (ns, system clock).
        """
        with self.sub.handle:
            item = self.sub.handle.take_message(self._type, self._decode is not None)
        if item is None or self._decode is None:
            return item
        try:
            return self._decode(item[0]), item[1]
        except ValueError:
            return None, item[1]

    def take_all(self):
        """Return every queued ``(msg, info)``, oldest first."""
        out = []
        while True:
            item = self.take()
            if item is None:
                return out
            out.append(item)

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


def reduce_timer_slack():
    """Set this thread's timer slack to 1 µs (Linux default 50 µs) for tighter wake-ups."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, in ns
    except (OSError, AttributeError):
        pass


def set_realtime_priority(priority: int) -> str:
    """Give the calling thread SCHED_FIFO ``priority`` (0: leave it); return '' or why not.

    The loop sleeps between periods, so a real-time priority cannot starve the
    machine; it makes the wake-up independent of other processes' load.
    """
    if priority <= 0:
        return ''
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f'SCHED_FIFO {priority} not permitted ({exc}); normal scheduling'
    return ''


def precise_sleep_until(deadline_ns: int) -> int:
    """Sleep until ``time.monotonic_ns() >= deadline_ns``; return the lateness in ns."""
    while True:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining <= 0:
            return -remaining
        time.sleep(remaining * 1e-9)


class LoopThread:
    """A node's real-time loop: ``once()`` is called until :meth:`stop` or shutdown.

    The thread takes 1 µs timer slack and, for ``priority`` > 0, SCHED_FIFO (a
    refusal is logged as a warning).  An exception from ``once()`` while the node
    runs is logged and re-raised, so the loop never dies silently; one raised
    because the context went away under a publish during shutdown ends it quietly.

    Parameters
    ----------
    node : rclpy.node.Node
        Owner: its logger and context.
    once : callable()
        One pass of the loop (it does its own waiting: a deadline sleep or a wait
        on a :class:`PolledSubscription`).
    name : str
        Thread name.
    priority : int
        SCHED_FIFO priority, 0 to leave the scheduling alone.
    """

    def __init__(self, node, once, name, priority=0):
        self._node = node
        self._once = once
        self._priority = priority
        self.running = True
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        """Start the thread."""
        self._thread.start()

    def stop(self, timeout=2.0):
        """Ask the loop to end and wait up to ``timeout`` s for it."""
        self.running = False
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _alive(self):
        return self.running and self._node.context.ok()

    def _run(self):
        reduce_timer_slack()
        why = set_realtime_priority(self._priority)
        if why:
            self._node.get_logger().warn(why)
        while self._alive():
            try:
                self._once()
            except Exception as exc:  # noqa: BLE001 - report, never die silently
                if self._alive():
                    self._node.get_logger().error(
                        f'{self._thread.name} loop stopped: {exc!r}')
                    raise
                return   # shutting down: the context went away under a publish
