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
deadlines (no drift; a 1 kHz executor timer would cost about half a core); with
``use_sim_time`` a node-clock timer follows /clock.
"""

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from sensor_msgs.msg import JointState

from swg_actuator.control.parameters import SETPOINT_SCHEMA, setpoint_vector
from swg_actuator.control.signals import signal_value
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import SETPOINT_NODE_SCHEMA
from swg_actuator.nodes.polling import LoopThread, precise_sleep_until
from swg_actuator.nodes.raw_message import RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node

__all__ = ['SetpointNode', 'main', 'setpoint_message']


def setpoint_message(output_joint: str) -> RawMessage:
    """Return the setpoint message: ``output_joint`` with θ_ref (rad) and ω_ref (rad/s).

    Serialized once, stamp and values patched per period (see RawMessage).
    """
    return RawMessage(JointState(name=[output_joint]), stamp=lambda m: m.header.stamp,
                      sequences=[(lambda m, x: setattr(m, 'position', x), 1),
                                 (lambda m, x: setattr(m, 'velocity', x), 1)])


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
        self.raw = setpoint_message(v['output_joint'])
        self.pub = self.create_publisher(
            JointState, 'setpoint', QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.period_ns = int(1e9 / v['rate'])
        # With the wall clock a thread paces the publications (see start()); a
        # simulated clock drives a node-clock timer through the executor.
        self.timer = (self.create_timer(1.0 / v['rate'], self._on_timer) if self.sim_time
                      else None)
        self._loop = None
        self._due_ns = 0
        self.create_timer(1.0, self._publish_diag, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'{v["waveform"]}: amplitude {v["amplitude"]:g} rad, '
                               f'frequency {v["frequency"]:g} Hz at {v["rate"]:g} Hz')

    def start(self):
        """Start the publishing thread (wall clock; with use_sim_time the timer runs)."""
        if self.timer is None:
            self._due_ns = time.monotonic_ns()
            self._loop = LoopThread(self, self._paced_once, 'setpoint')
            self._loop.start()

    def stop(self):
        """Stop the publishing thread (call before destroying the node)."""
        if self._loop is not None:
            self._loop.stop()

    def _apply(self, changes):
        self.signal = setpoint_vector(self.params.subset(SETPOINT_SCHEMA))
        if 'rate' in changes:
            self.period_ns = int(1e9 / changes['rate'])
            if self.timer is not None:
                self.timer.timer_period_ns = self.period_ns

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

    def _on_timer(self):
        now = self.get_clock().now()
        ns = now.nanoseconds
        if self.sim_time:
            if ns == 0:
                return   # /clock not started yet
            self.t0_ns = 0
        elif self.t0_ns is None:
            self.t0_ns = ns
        ref, ref_vel = signal_value(self.signal, (ns - self.t0_ns) * 1e-9)
        sec, nsec = divmod(ns, 1_000_000_000)
        self.pub.publish(self.raw.pack(sec, nsec, ref, ref_vel))
        self.count += 1

    def _publish_diag(self):
        v = self.params.values
        level = diag.OK if self.count else diag.WARN
        msg = (f'{v["waveform"]} {v["amplitude"]:g} rad at {v["frequency"]:g} Hz'
               if self.count else 'waiting for the clock')
        st = diag.status('setpoint_node: setpoint', level, msg,
                         {'published': self.count, 'waveform': v['waveform'],
                          'use_sim_time': self.sim_time})
        self.diag_pub.publish(diag.diagnostic_array(self.get_clock().now().to_msg(), [st]))


def main(args=None):
    """Run setpoint_node until SIGINT/SIGTERM or shutdown; return the exit code."""
    return run_node(SetpointNode, 'setpoint_node', args)


if __name__ == '__main__':
    raise SystemExit(main())
