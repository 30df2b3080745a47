"""setpoint_node: publish the output-position setpoint θ_ref(t), ω_ref(t).

Wiring only: the waveforms are :func:`swg_actuator.control.signals.signal_value`.

Topics::

    pub  setpoint      sensor_msgs/JointState  [output_joint]: position θ_ref (rad),
                       velocity ω_ref (rad/s), stamped with the node clock
    pub  /diagnostics  diagnostic_msgs/DiagnosticArray

Time t of the waveform: with ``use_sim_time`` it is the ROS time itself (a
simulation owned by sim_node starts at 0, as the batch runs do); otherwise it is
the time since the node's first publication.  Nothing is published while a
simulated clock has not started (ROS time 0).

Pacing: with the wall clock a thread publishes at ``rate`` to absolute steady-clock
deadlines (no drift; a 1 kHz executor timer would cost about half a core).  With
``use_sim_time`` the same thread takes /clock itself and publishes one setpoint for
every period boundary the simulated clock has crossed, stamped with that boundary,
so the rate is ``rate`` per *simulated* second however fast /clock runs (a
node-clock timer through the executor managed about 174 Hz under a 1 kHz /clock).
"""

import struct
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from swg_actuator.stamps import ns_to_stamp_parts, ns_to_text, stamp_parts_to_ns
from swg_actuator.control.parameters import SETPOINT_SCHEMA, setpoint_vector
from swg_actuator.control.signals import signal_value
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import SETPOINT_NODE_SCHEMA
from swg_actuator.loop.step_clock import precise_sleep_until
from swg_actuator.nodes.loop_thread import LoopThread
from swg_actuator.nodes.polling import PolledSubscription
from swg_actuator.nodes.raw_message import joint_state_message, RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node, wait_acknowledged

__all__ = ['SetpointNode', 'main', 'setpoint_message']


def setpoint_message(output_joint: str) -> RawMessage:
    """Return the setpoint message: ``output_joint`` with θ_ref (rad) and ω_ref (rad/s)."""
    return joint_state_message([output_joint], ('position', 'velocity'))


class SetpointNode(Node):
    """ROS wiring around the setpoint waveforms (see module docstring)."""

    #: Every parameter it declares (also what ``--help`` lists).
    SCHEMAS = (SETPOINT_SCHEMA, SETPOINT_NODE_SCHEMA)

    def __init__(self):
        super().__init__('setpoint_node')
        self.params = SchemaParameters(self, self.SCHEMAS, apply=self._apply)
        v = self.params.values
        self.signal = setpoint_vector(self.params.subset(SETPOINT_SCHEMA))
        self.sim_time = self.get_parameter('use_sim_time').value
        self.t0_ns = None
        self.count = 0
        self.last_ns = 0          # stamp of the newest setpoint published
        self.raw = setpoint_message(v['output_joint'])
        # Reliable and 1000 deep (1 s at 1 kHz): a reliable writer drops what a stalled
        # reader (a recorder on a loaded machine) has not acknowledged once it leaves the
        # history; keep-last never blocks the writer.
        self.pub = self.create_publisher(
            JointState, 'setpoint', QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.period_ns = int(1e9 / v['rate'])
        # A thread paces the publications (see start()): on the steady clock, or on the
        # /clock messages it takes itself (best effort: matches any /clock publisher).
        self.clock_sub = None
        if self.sim_time:
            self.clock_sub = PolledSubscription(self, ClockMsg, '/clock', QoSProfile(depth=1000),
                                                decode=_clock_ns)
            # The thread also sets the node clock (diagnostics stamps): rclpy's own 1 kHz
            # /clock callback through the executor would cost a good part of a core.
            self.destroy_subscription(self._time_source._clock_sub)
            self._time_source._clock_sub = None
        self._loop = None
        self._due_ns = 0
        self.create_timer(1.0, self._publish_diag, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'{v["waveform"]}: amplitude {v["amplitude"]:g} rad, '
                               f'frequency {v["frequency"]:g} Hz at {v["rate"]:g} Hz')

    def start(self):
        """Start the publishing thread (on the steady clock, or following /clock)."""
        self._due_ns = 0 if self.sim_time else time.monotonic_ns()
        self._loop = LoopThread(self, self._clocked_once if self.sim_time else self._paced_once,
                                'setpoint')
        self._loop.start()

    def stop(self):
        """Stop the publishing thread, let reliable readers acknowledge the last setpoints."""
        if self._loop is not None:
            self._loop.stop()
        unacked = wait_acknowledged(self.pub)
        print(f'setpoint_node: published {self.count} setpoints, the last stamped '
              f'{ns_to_text(self.last_ns)}'
              + unacked,
              flush=True)

    def _apply(self, changes):
        self.signal = setpoint_vector(self.params.subset(SETPOINT_SCHEMA))
        if 'rate' in changes:
            self.period_ns = int(1e9 / changes['rate'])

    def _paced_once(self):
        # A 1 kHz rclpy timer costs about half a core in executor overhead (the
        # wait set is rebuilt on every wake-up); a thread sleeping to absolute
        # deadlines costs a few percent and does not drift.
        precise_sleep_until(self._due_ns)
        self._on_timer()
        self._due_ns += self.period_ns
        now = time.monotonic_ns()
        if now - self._due_ns > 100 * self.period_ns:
            self._due_ns = now   # stalled (suspended, debugger): resume, do not burst

    def _clocked_once(self):
        """Publish one setpoint per period boundary the simulated clock has crossed."""
        if not self.clock_sub.wait(0.1):
            return
        newest = 0
        for ns, _ in self.clock_sub.take_all():
            if not ns:
                continue     # undecodable, or /clock not started (time 0)
            newest = ns
            if self._due_ns == 0 or ns - self._due_ns > 100 * 1_000_000_000:
                # First reading, or a jump (a restarted simulation): start on the
                # first boundary at or after it rather than publish a burst.
                self._due_ns = -(-ns // self.period_ns) * self.period_ns
            while self._due_ns <= ns:
                self._publish(self._due_ns)
                self._due_ns += self.period_ns
        if newest:
            sec, nsec = ns_to_stamp_parts(newest)
            self._time_source.clock_callback(ClockMsg(clock=Time(sec=sec, nanosec=nsec)))

    def _on_timer(self):
        self._publish(self.get_clock().now().nanoseconds)

    def _publish(self, ns):
        if self.sim_time:
            self.t0_ns = 0          # the waveform time is the ROS time itself
        elif self.t0_ns is None:
            self.t0_ns = ns
        ref, ref_vel = signal_value(self.signal, (ns - self.t0_ns) * 1e-9)
        sec, nsec = ns_to_stamp_parts(ns)
        self.pub.publish(self.raw.pack(sec, nsec, ref, ref_vel))
        self.count += 1
        self.last_ns = ns

    def _publish_diag(self):
        v = self.params.values
        level = diag.OK if self.count else diag.WARN
        msg = (f'{v["waveform"]} {v["amplitude"]:g} rad at {v["frequency"]:g} Hz'
               if self.count else 'waiting for the clock')
        st = diag.status('setpoint_node: setpoint', level, msg,
                         {'published': self.count, 'waveform': v['waveform'],
                          'use_sim_time': self.sim_time})
        self.diag_pub.publish(diag.diagnostic_array(self.get_clock().now().to_msg(), [st]))


def _clock_ns(data: bytes) -> int:
    """Return the time of a serialized rosgraph_msgs/Clock in ns (0 if undecodable)."""
    if len(data) < 12 or data[1] not in (0, 1):
        return 0
    sec, nsec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)
    return stamp_parts_to_ns(sec, nsec) if sec >= 0 and nsec < 1_000_000_000 else 0


def main(args=None):
    """Run setpoint_node until SIGINT/SIGTERM or shutdown; return the exit code."""
    return run_node(SetpointNode, 'setpoint_node', args, own_signals=True)


if __name__ == '__main__':
    raise SystemExit(main())
