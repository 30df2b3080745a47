"""Test harness for the ROS 2 integration tests: real node processes, an in-process probe.

Every test session gets its own ``ROS_DOMAIN_ID`` (from the pid, 1..100) and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, so parallel sessions and a developer's own
nodes never see each other.  Nodes run as child processes
(``python -m swg_actuator.nodes.<name> --ros-args ...``) and are always stopped
(SIGINT, then SIGKILL).  Waiting is on the graph or on messages, with bounded
timeouts, never on fixed sleeps.
"""

import math
import os
import signal
import subprocess
import sys
import time

from rcl_interfaces.msg import Parameter as ParameterMsg
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

from swg_actuator.analysis.latency import stamp_to_ns
from swg_actuator.loop.witness import MachineWitness

__all__ = ['DOMAIN_ID', 'child_env', 'NodeProcess', 'Probe', 'stamp_ns', 'level_of',
           'unless_frozen', 'FROZEN_MS', 'Starved']

DOMAIN_ID = int(os.environ.get('ROS_DOMAIN_ID') or (os.getpid() % 100) + 1)
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
RELIABLE = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


def child_env():
    """Return the environment of node processes (same isolated domain as the probe)."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


#: A stall of every process this long (ms) makes a real-time run no test of the loop.
FROZEN_MS = 50.0


class Starved(AssertionError):
    """An assertion failed in a run whose node under test said it lost the CPU.

    Raised by a ``run`` given to :func:`unless_frozen`, with the node's own figure
    (e.g. sim_node's ``command_delivery_max_ms``) in the message: a process starved
    of the CPU while the rest of the machine ran, which a bare witness does not see.
    """


def unless_frozen(run, tmp_path, attempts=2):
    """Return ``run(run_dir)``; run it again (``attempts`` in all) if the machine froze.

    The test machine freezes for up to 196 ms every 120 s (swg_actuator.loop.witness):
    sim_node then catches up, or slips beyond max_catch_up, and what a real-time run
    compares lands tens of periods late.  A bare witness process tells such a freeze
    from a fault of the loop (it stalls too).  An assertion that fails in a frozen
    run counts as that freeze, and so does a :class:`Starved` one; the test fails if
    every run failed so.  A run that passes is a pass, frozen or not.
    """
    froze = []
    for attempt in range(attempts):
        run_dir = tmp_path / f'run{attempt}'
        run_dir.mkdir()
        result = failure = None
        with MachineWitness() as witness:
            try:
                result = run(run_dir)
            except AssertionError as exc:
                failure = exc
        if failure is None:
            return result              # a freeze excuses a failure; a pass is a pass
        worst = witness.worst_ms()
        if worst < FROZEN_MS and not isinstance(failure, Starved):
            raise failure
        froze.append(f'a bare process stalled {worst:.1f} ms; {failure}')
    raise AssertionError(f'the machine froze or the node starved in all {attempts} runs: '
                         f'{froze}')


def stamp_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return stamp_to_ns(stamp)


def level_of(status):
    """Return a DiagnosticStatus level as int (the message field is one byte)."""
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


class NodeProcess:
    """One node as a real child process; ``stop()`` is idempotent."""

    def __init__(self, module, ros_args=(), log_dir='/tmp', name=None):
        self.name = name or module
        self.log_path = os.path.join(str(log_dir), f'{self.name}-{time.monotonic_ns()}.log')
        self._log = open(self.log_path, 'w')
        # At the nodes' default log level, as users run them: an info line is code too.
        cmd = [sys.executable, '-m', f'swg_actuator.nodes.{module}', '--ros-args', *ros_args]
        self.proc = subprocess.Popen(cmd, env=child_env(), stdout=self._log,
                                     stderr=subprocess.STDOUT)

    def alive(self):
        """Return True while the process runs."""
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout=15.0):
        """Stop with ``sig`` (SIGKILL after ``timeout``); return the exit code.

        15 s: a node waits up to ACK_TIMEOUT_S (4 s) for its readers' acknowledgements
        at SIGINT, and its teardown took seconds more at load 5 (setpoint_node was
        killed after 8 s in a clean-clone run with three busy processes beside it).
        """
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._log.close()
        return self.proc.returncode

    def log(self):
        """Return the process output so far."""
        with open(self.log_path) as f:
            return f.read()


class Probe:
    """An in-process rclpy node (own context) to subscribe, publish and call services."""

    def __init__(self, name='swg_test_probe'):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._subs = []
        self._lists = {}              # id(list) -> the subscription that fills it

    def close(self):
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, predicate, timeout, what='condition'):
        """Spin until ``predicate()`` is true; raise AssertionError after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until_found(self, seq, cond, timeout, what='an entry', start=0):
        """Spin until an entry of the growing list ``seq`` from ``start`` on meets ``cond``.

        Returns that entry.

        Each check looks only at the entries added since the last one: a predicate that
        scans a 1 kHz stream's whole list after every callback costs the probe more per
        message the longer a test runs (60 000 states: 12 ms per check on a busy 2-core
        machine, measured on 2026-12-22), so that the probe falls ever further behind the
        stream it waits on.
        """
        pos = start
        found = []

        def seen():
            nonlocal pos
            while pos < len(seq):
                entry = seq[pos]
                pos += 1
                if cond(entry):
                    found.append(entry)
                    return True
            return False
        self.spin_until(seen, timeout, what)
        return found[0]

    def spin_for(self, duration):
        """Spin for ``duration`` s (used only to collect data over a span, never to wait)."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def collect(self, msg_type, topic, extract=None, qos=RELIABLE, with_info=False):
        """Subscribe ``topic`` and return the list its messages (or ``extract(msg)``) go to.

        With ``with_info`` the extractor is called as ``extract(msg, info)``, ``info``
        holding the DDS ``source_timestamp`` and ``received_timestamp`` (ns).
        """
        out = []
        if with_info:
            callback = (lambda m, i: out.append(extract(m, i)))
        else:
            f = extract or (lambda m: m)
            callback = (lambda m: out.append(f(m)))
        self._subs.append(self.node.create_subscription(msg_type, topic, callback, qos))
        self._lists[id(out)] = self._subs[-1]
        return out

    def drop(self, collected):
        """Destroy the subscription that fills the list ``collected`` (from :meth:`collect`).

        A probe that takes a 1 kHz stream it no longer needs has that much less time for
        the ones it still waits on.
        """
        sub = self._lists.pop(id(collected))
        self._subs.remove(sub)
        self.node.destroy_subscription(sub)

    def matched(self, topic):
        """Return how many publishers this probe's subscription of ``topic`` is matched to.

        Matched in the middleware, not just seen in the graph: from then on it receives
        what they publish (volatile publishers drop what they sent before).
        """
        return sum(sub.get_publisher_count() for sub in self._subs
                   if sub.topic_name == topic)

    def drop_subscriptions(self):
        """Destroy every subscription made by :meth:`collect`."""
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        self._lists = {}

    def wait_publishers(self, topic, n=1, timeout=20.0):
        """Wait until ``topic`` has at least ``n`` publishers."""
        self.spin_until(lambda: self.node.count_publishers(topic) >= n, timeout,
                        f'{n} publisher(s) on {topic}')

    def params(self, node_name):
        """Return an AsyncParameterClient for ``node_name``, services ready."""
        client = AsyncParameterClient(self.node, node_name)
        self.spin_until(client.services_are_ready, 20.0, f'parameter services of {node_name}')
        return client

    def call(self, future, timeout=10.0):
        """Spin until ``future`` is done; return its result."""
        self.spin_until(future.done, timeout, 'a service response')
        return future.result()

    def set_params(self, client, **values):
        """Set parameters (``a__b`` for ``a.b``) one by one; return their results."""
        params = [Parameter(k.replace('__', '.'), value=v) for k, v in values.items()]
        return self.call(client.set_parameters(params)).results

    def get_params(self, client, names):
        """Return the values of ``names`` as Python values."""
        vals = self.call(client.get_parameters(list(names))).values
        return [Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, vals)]


def finite(values):
    """Return True if every value is finite."""
    return all(math.isfinite(v) for v in values)
