"""controller_node: cascaded position/velocity servo controller closing the loop over DDS.

Wiring only: the law is :func:`swg_actuator.control.law.controller_update`, the
same compiled function the batch runs of :mod:`swg_actuator.scenario` use.

Topics (relative names)::

    sub  joint_states    sensor_msgs/JointState  (from sim_node or real hardware)
    sub  setpoint        sensor_msgs/JointState  [output_joint]: θ_ref, ω_ref
    pub  joint_commands  sensor_msgs/JointState  [input_joint]: effort = T_m (N·m);
                         header.stamp = stamp of the joint_states message answered
    pub  /diagnostics    diagnostic_msgs/DiagnosticArray

With ``trigger: joint_states`` (default) every state is answered by exactly one
command, computed as soon as it arrives (dt = 1/rate), which is what sim_node's
lockstep mode waits for; a state that arrives twice (sim_node re-sends a state
nobody answered) gets the same command again without advancing the law.  With
``setpoint_source: internal`` the setpoint is evaluated from the ``setpoint.*``
parameters at the answered state's time since the first state, so a lockstep run
is a pure function of its parameters, bit for bit.

Inputs are untrusted (:mod:`swg_actuator.control.input_checks` says how each is
refused or clamped); every refusal is counted by reason in ``/diagnostics``.
"""

import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from sensor_msgs.msg import JointState

from swg_actuator.control import law
from swg_actuator.control.input_checks import (JointLookup, read_state, ReceivedState,
                                               SetpointGuard)
from swg_actuator.control.parameters import (CONTROLLER_SCHEMA, gains_vector,
                                             SETPOINT_SCHEMA, setpoint_vector)
from swg_actuator.control.signals import signal_value
from swg_actuator.loop.supervision import ControllerMonitor
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import (check_controller_runtime,
                                                CONTROLLER_NODE_SCHEMA,
                                                CONTROLLER_SETPOINT_SCHEMA)
from swg_actuator.nodes.loop_thread import LoopThread
from swg_actuator.nodes.polling import PolledSubscription
from swg_actuator.nodes.raw_message import joint_state_message, JointStateLayout, RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node, wait_acknowledged
from swg_actuator.stamps import ns_to_stamp_parts

__all__ = ['ControllerNode', 'command_message', 'main']

_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def command_message(input_joint: str) -> RawMessage:
    """Return the joint_commands message: ``input_joint`` with one effort (T_m, N·m)."""
    return joint_state_message([input_joint], ('effort',))


class ControllerNode(Node):
    """ROS wiring around the cascaded controller law (see module docstring)."""

    #: Every parameter it declares (also what ``--help`` lists).
    SCHEMAS = (CONTROLLER_SCHEMA, CONTROLLER_NODE_SCHEMA, CONTROLLER_SETPOINT_SCHEMA)

    def __init__(self):
        super().__init__('controller_node')
        self.params = SchemaParameters(self, self.SCHEMAS, check=check_controller_runtime,
                                       apply=self._apply)
        v = self.params.values
        self.input_joint, self.output_joint = v['input_joint'], v['output_joint']
        self.internal_setpoint = v['setpoint_source'] == 'internal'
        # With use_sim_time (sim_node owns the clock, maybe in lockstep) every state
        # gets its answer; in real time only the newest of a burst does.
        self.answer_every_state = bool(self.get_parameter('use_sim_time').value)
        self.law_state = law.new_controller_state()
        self._load_gains()
        self.state = None            # the latest ReceivedState
        self.setpoint = None         # (θ_ref, ω_ref) from the topic
        self.hold = None             # position held until the first setpoint arrives
        self.first_ns = None
        self.last = (None, 0.0)      # (stamp answered, command) for repeated states
        self.updates = 0
        self.error = 0.0
        self.state_lookup = JointLookup([self.input_joint, self.output_joint])
        self.state_refusals = dict.fromkeys(SetpointGuard.REASONS, 0)
        self.guard = SetpointGuard(self.output_joint, v['setpoint_min'], v['setpoint_max'],
                                   v['setpoint_max_velocity'])
        self.monitor = ControllerMonitor()

        self.cmd_raw = command_message(self.input_joint)
        self.cmd_pub = self.create_publisher(JointState, 'joint_commands', _QOS)
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.states = PolledSubscription(self, JointState, 'joint_states', _QOS,  # polled
                                         decode=JointStateLayout())
        self.setpoints = PolledSubscription(self, JointState, 'setpoint', _QOS,
                                            decode=JointStateLayout())
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.lock = threading.Lock()    # law state vs. live gain changes
        self._loop = None
        self.timer = (self.create_timer(self.dt, self._on_timer) if v['trigger'] == 'timer'
                      else None)
        self.diag_timer = self.create_timer(1.0 / v['diagnostics_rate'], self._publish_diag,
                                            clock=self.steady)
        self.get_logger().info(
            f'{v["rate"]:g} Hz, trigger {v["trigger"]}, setpoint {v["setpoint_source"]}, '
            f'feedback {v["feedback"]}, gear_ratio {v["gear_ratio"]:g}')

    def start(self):
        """Start the control thread (trigger joint_states; the timer trigger needs none)."""
        if self.timer is None:
            self._loop = LoopThread(self, self._control_once, 'control',
                                    self.params.values['thread_priority'])
            self._loop.start()

    def stop(self):
        """Stop the control thread, let reliable readers acknowledge the last commands."""
        if self._loop is not None:
            self._loop.stop()
        wait_acknowledged(self.cmd_pub)

    # -- parameters ---------------------------------------------------------------------
    def _load_gains(self):
        v = self.params.values
        self.gains = gains_vector(self.params.subset(CONTROLLER_SCHEMA))
        self.dt = 1.0 / v['rate']
        sp = {n.split('.', 1)[1]: v[n] for n in CONTROLLER_SETPOINT_SCHEMA.names()}
        self.signal = setpoint_vector(SETPOINT_SCHEMA.validate(sp))

    def _apply(self, changes):
        v = self.params.values
        with self.lock:
            self._load_gains()
            self.guard.set_bounds(v['setpoint_min'], v['setpoint_max'],
                                  v['setpoint_max_velocity'])
        if 'rate' in changes and self.timer is not None:
            self.timer.timer_period_ns = int(1e9 * self.dt)
        if 'diagnostics_rate' in changes:
            self.diag_timer.timer_period_ns = int(1e9 / changes['diagnostics_rate'])

    # -- inputs -------------------------------------------------------------------------
    def _control_once(self):
        """Wait for joint_states (≤ 0.1 s) and answer what arrived."""
        if not self.states.wait(0.1):
            return
        self._take_setpoints()
        # Every state is checked (so each refused one is counted), but when behind (a
        # burst) only the newest valid one is answered: older ones are already history
        # for the actuator.
        valid = [s for s in map(self._parse_state, (m for m, _ in self.states.take_all()))
                 if s is not None]
        for s in (valid if self.answer_every_state else valid[-1:]):
            self._answer(s)

    def _on_timer(self):
        self._take_setpoints()
        for msg, _ in self.states.take_all():
            s = self._parse_state(msg)
            if s is not None:
                self.state = s
        s = self.state
        age = None if s is None else (time.monotonic_ns() - s.received_ns) * 1e-9
        if age is not None and age <= self.params.values['state_timeout']:
            self._answer(s)
        # else: no command, so the actuator's own timeout takes it to zero torque

    def _parse_state(self, msg):
        if msg is None:
            self.state_refusals['undecodable'] += 1
            return None
        values, why = read_state(msg, self.state_lookup)
        if values is None:
            self.state_refusals[why] += 1
            return None
        self.state = ReceivedState(msg.stamp_ns, values, time.monotonic_ns())
        return self.state

    def _take_setpoints(self):
        for msg, _ in self.setpoints.take_all():
            if msg is None:
                self.guard.refuse('undecodable')
                continue
            with self.lock:
                sp = self.guard.accept(msg)
            if sp is not None:
                self.setpoint = sp

    # -- control ------------------------------------------------------------------------
    def _answer(self, s):
        stamp_ns = s.stamp_ns
        if stamp_ns == self.last[0]:
            self._publish(stamp_ns, self.last[1])   # a re-sent state: same answer
            return
        fb, fb_vel = law.feedback(self.gains, *s.gear)
        if self.first_ns is None:
            self.first_ns = stamp_ns
            self.hold = fb
        if self.internal_setpoint:
            ref, ref_vel = self.guard.bound(
                *signal_value(self.signal, (stamp_ns - self.first_ns) * 1e-9))
        elif self.setpoint is not None:
            ref, ref_vel = self.setpoint
        else:
            ref, ref_vel = self.hold, 0.0        # hold still until a setpoint arrives
        with self.lock:
            command = law.controller_update(self.law_state, self.gains, ref, ref_vel,
                                            fb, fb_vel, self.dt)
        self.error = ref - fb
        self.updates += 1
        self.last = (stamp_ns, command)
        self._publish(stamp_ns, command)

    def _publish(self, stamp_ns, command):
        self.cmd_pub.publish(self.cmd_raw.pack(*ns_to_stamp_parts(stamp_ns), command))

    def _publish_diag(self):
        s = self.state
        age = float('inf') if s is None else (time.monotonic_ns() - s.received_ns) * 1e-9
        counts = self.guard.counts
        values = {'updates': self.updates, 'state_age_s': age,
                  'motor_command_Nm': self.last[1], 'tracking_error_rad': self.error,
                  'integrator_Nm': float(self.law_state[law.C_I]),
                  'rejected_states': sum(self.state_refusals.values()),
                  'setpoint_source': self.params.values['setpoint_source'],
                  'accepted_setpoints': counts['accepted'],
                  'rejected_setpoints': self.guard.refused,
                  'clamped_setpoints': counts['clamped']}
        values.update({f'rejected_states {k}': n for k, n in self.state_refusals.items() if n})
        values.update({f'rejected_setpoints {k}': n for k, n in counts.items()
                       if n and k in SetpointGuard.REASONS})
        unknown = self.state_lookup.unknown + self.guard.lookup.unknown
        if unknown:
            values['unknown_joint_names'] = ', '.join(sorted(set(unknown)))
        level, msg = self.monitor.report(
            age, self.params.values['state_timeout'], values['rejected_states'],
            self.guard.refused, counts['clamped'],
            not self.internal_setpoint and self.setpoint is None, self.error)
        st = diag.status('controller_node: control', (diag.OK, diag.WARN)[level], msg, values)
        self.diag_pub.publish(diag.diagnostic_array(self.get_clock().now().to_msg(), [st]))


def main(args=None):
    """Run controller_node until SIGINT/SIGTERM or shutdown; return the exit code."""
    return run_node(ControllerNode, 'controller_node', args, own_signals=True)


if __name__ == '__main__':
    raise SystemExit(main())
