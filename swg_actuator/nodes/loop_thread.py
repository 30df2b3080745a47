"""The real-time loop thread of a node, and what keeps it honest (no executor involved).

A node's 1 kHz loop runs in a :class:`LoopThread` of its own, with a 1 µs timer slack
and, where permitted, SCHED_FIFO (as ros2_control's controller_manager does); it
takes its messages through :class:`~swg_actuator.nodes.polling.PolledSubscription`.
The process's GIL switch interval is cut to :data:`GIL_SWITCH_S`: a loop thread that
wakes while the executor thread runs Python (a diagnostics callback, a parameter
set) waits for the GIL up to that interval, 5 ms by CPython's default.

Supervision.  A loop that dies (a bug: the wire's data never raises here) must not
leave a node that looks healthy: :class:`LoopThread` logs one line, records the
failure (:func:`loop_failures`) and shuts the node's context down, so the executor
returns and :func:`~swg_actuator.nodes.runtime.run_node` exits with code 1.
"""

import os
import sys
import threading

import rclpy

__all__ = ['LoopThread', 'reduce_timer_slack', 'set_realtime_priority', 'loop_failures',
           'describe_error', 'GIL_SWITCH_S']

#: GIL switch interval (s) of a process with a loop thread.  sim_node's p99 publish
#: jitter under the ros2_control emulation (bench/bench_robot_loop.py, 2026-12-15,
#: 2 cores, three runs each): 0.20–0.62 ms at 5 ms, 0.18–0.24 ms at 0.1 ms, and p99.9
#: 0.60–1.45 ms against 0.36–0.93 ms.
GIL_SWITCH_S = 1e-4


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
    refusal is logged as a warning); starting it sets the process's GIL switch
    interval to at most :data:`GIL_SWITCH_S`.  An exception from ``once()`` while the node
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
        """Cut the process's GIL switch interval to GIL_SWITCH_S, start the thread."""
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_S))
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
