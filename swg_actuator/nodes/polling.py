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

Supervision.  What arrives on a subscription is untrusted: whatever a decoder raises
on it, the message is counted and returned as ``(None, info)``.  A loop that dies
anyway (a bug) must not leave a node that looks healthy: :class:`LoopThread` logs
one line, records the failure and shuts the node's context down, so the executor
returns and :func:`~swg_actuator.nodes.runtime.run_node` exits with code 1.
"""

import os
import threading
import time

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from swg_actuator.loop.step_clock import precise_sleep_until  # noqa: F401 (re-export)

__all__ = ['LoopThread', 'PolledSubscription', 'NeverScheduled', 'precise_sleep_until',
           'reduce_timer_slack', 'set_realtime_priority', 'loop_failures', 'describe_error']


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


def describe_error(exc: BaseException) -> str:
    """Return one line: the exception, its message and where it was raised (file:line)."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    where = ''
    if tb is not None:
        code = tb.tb_frame.f_code
        where = f' at {os.path.basename(code.co_filename)}:{tb.tb_lineno} in {code.co_name}'
    text = ' '.join(str(exc).split()) or '(no message)'
    return f'{type(exc).__name__}: {text}{where}'


_FAILURES = []            # (context, one line) of every loop that died, in order
_FAILURES_LOCK = threading.Lock()


def loop_failures(context=None):
    """Return the one-line reasons of the loops that died (of ``context``'s nodes, or all)."""
    with _FAILURES_LOCK:
        return [why for ctx, why in _FAILURES if context is None or ctx is context]


def _shutdown_context(node):
    rclpy.try_shutdown(context=node.context)


class LoopThread:
    """A node's real-time loop: ``once()`` is called until :meth:`stop` or shutdown.

    The thread takes 1 µs timer slack and, for ``priority`` > 0, SCHED_FIFO (a
    refusal is logged as a warning).  An exception from ``once()`` while the node
    runs ends the loop loudly: one error line is logged, the reason is kept in
    :attr:`failure` and :func:`loop_failures`, and ``on_failure(node)`` is called,
    by default shutting the node's context down so the executor returns and
    ``run_node`` exits with code 1 (a node whose loop is dead must not keep
    answering parameter services and look healthy).  An exception raised because
    the context went away under a publish during shutdown ends it quietly.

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
    on_failure : callable(node), optional
        Called once from the loop thread after a failure (default: shut the
        node's context down).
    """

    def __init__(self, node, once, name, priority=0, on_failure=None):
        self._node = node
        self._once = once
        self._priority = priority
        self._on_failure = on_failure or _shutdown_context
        self.running = True
        #: One line on the exception that ended the loop, or None.
        self.failure = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        """Start the thread."""
        self._thread.start()

    def stop(self, timeout=2.0):
        """Ask the loop to end and wait up to ``timeout`` s for it."""
        self.running = False
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def is_alive(self):
        """Return True while the thread runs."""
        return self._thread.is_alive()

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
                    self._fail(exc)
                return   # else shutting down: the context went away under a publish

    def _fail(self, exc):
        self.failure = f'{self._thread.name} loop died: {describe_error(exc)}'
        with _FAILURES_LOCK:
            _FAILURES.append((self._node.context, self.failure))
        try:
            self._node.get_logger().error(f'{self.failure}; shutting the node down')
        except Exception:  # noqa: BLE001 - the logger may be gone at shutdown
            pass
        self._on_failure(self._node)
