"""The real-time loop thread of a node, and what keeps it honest (no executor involved).

A node's 1 kHz loop runs in a :class:`LoopThread` of its own, with a 1 µs timer slack
and, where permitted, SCHED_FIFO (as ros2_control's controller_manager does); it
takes its messages through :class:`~swg_actuator.nodes.polling.PolledSubscription`.
The process's GIL switch interval is cut to :data:`GIL_SWITCH_S`: a loop thread that
wakes while the executor thread runs Python (a diagnostics callback, a parameter
set) waits for the GIL up to that interval, 5 ms by CPython's default.

Priority inversion.  The loop writes its topics itself, under each Fast DDS writer's
lock, and Fast DDS's event thread takes the same lock for its timed work: heartbeats,
and the lease check that drops a dead peer's readers from this process's writers.  At
normal priority on a busy machine that thread can be preempted holding the lock, and
the SCHED_FIFO loop then waits for it: a dead recorder's removal, 18 s after its
SIGKILL, stalled sim_node up to 15.3 ms in a 1-hour soak (docs/analysis.md).  A loop
thread with a real-time priority therefore gives this process's middleware threads
named in :data:`MIDDLEWARE_THREADS` SCHED_FIFO one step below its own
(:func:`middleware_priority`, :func:`raise_middleware_threads`): above every normal
thread, so never preempted holding the lock by one, and below the loop, which takes
the CPU back from it (at equal FIFO priorities a thread runs until it blocks: the
event threads of sim_node and controller_node, dropping the same dead reader at the
same moment, could hold both cores while the loop waited).  Fast DDS 2.14's XML
``timed_events_thread`` setting left that thread at normal priority.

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
           'describe_error', 'GIL_SWITCH_S', 'MIDDLEWARE_THREADS', 'middleware_priority',
           'raise_middleware_threads', 'threads_named']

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


#: Names (their start, as in ``/proc/self/task/<tid>/comm``) of the middleware threads
#: that take the locks of the writers a loop thread writes with, given SCHED_FIFO
#: :func:`middleware_priority`.  Fast DDS names its participant's event thread ``dds.ev.<n>``
#: (Fast DDS 2.14.5, ``ResourceEvent``).  Its receive threads (``dds.udp.<port>``) are
#: left at normal priority: a flood from a peer would run there at real-time priority.
MIDDLEWARE_THREADS = ('dds.ev.',)


def middleware_priority(loop_priority: int) -> int:
    """Return the SCHED_FIFO priority of the middleware threads: one below the loop's.

    ``max(1, loop_priority - 1)``; 0 (leave them) when the loop's is 0.
    """
    return max(1, loop_priority - 1) if loop_priority > 0 else 0


def threads_named(prefixes=MIDDLEWARE_THREADS, task_dir='/proc/self/task'):
    """Return [(tid, name)] of the threads in ``task_dir`` whose name starts with ``prefixes``.

    ``task_dir``: a process's thread directory (``/proc/<pid>/task``); raises OSError
    when it cannot be listed.  A thread that ends while it is read is left out.
    """
    found = []
    for tid in os.listdir(task_dir):
        try:
            with open(os.path.join(task_dir, tid, 'comm')) as f:
                name = f.read().strip()
        except OSError:
            continue                    # the thread ended meanwhile
        if name.startswith(tuple(prefixes)):
            found.append((int(tid), name))
    return sorted(found)


def raise_middleware_threads(priority: int, prefixes=MIDDLEWARE_THREADS,
                             task_dir='/proc/self/task'):
    """Give this process's threads named ``prefixes*`` SCHED_FIFO ``priority``.

    Parameters
    ----------
    priority : int
        SCHED_FIFO priority (1–99); 0 or less changes nothing.
    prefixes : tuple of str
        Starts of the thread names to raise (default :data:`MIDDLEWARE_THREADS`).
    task_dir : str
        The process's thread directory (``/proc/self/task``).

    Returns
    -------
    (list of str, str)
        The names of the threads now at that priority, and '' or why some or all
        were not raised (none found, or not permitted).
    """
    if priority <= 0:
        return [], ''
    raised, refused = [], []
    try:
        threads = threads_named(prefixes, task_dir)
    except OSError as exc:
        return [], f'threads not listed ({exc.strerror}): {", ".join(prefixes)} left as they are'
    for tid, name in threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError, ValueError) as exc:
            refused.append(f'{name} ({exc})')
            continue
        raised.append(name)
    if refused:
        return raised, f'SCHED_FIFO {priority} not permitted for {", ".join(refused)}'
    if not raised:
        return [], (f'no middleware thread named {", ".join(p + "*" for p in prefixes)}: '
                    'left at normal priority')
    return raised, ''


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
    refusal is logged as a warning), and then gives the process's
    :data:`MIDDLEWARE_THREADS` :func:`middleware_priority` (one info line names them; a
    refusal or none found is a warning); starting it sets the process's GIL switch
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
        elif self._priority > 0:
            priority = middleware_priority(self._priority)
            raised, why = raise_middleware_threads(priority)
            if why:
                self._node.get_logger().warn(why)
            if raised:
                self._node.get_logger().info(
                    f'{", ".join(raised)} at SCHED_FIFO {priority}, one below the loop')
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
