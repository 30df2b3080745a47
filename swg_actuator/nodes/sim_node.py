"""sim_node: the strain-wave gear actuator integrated in real time (or in lockstep).

Wiring only: the physics is :class:`~swg_actuator.model.simulator.GearSimulator`.

Topics (relative names)::

    pub  joint_states     sensor_msgs/JointState  [input_joint, output_joint]:
                          position [θ_m, θ_o] rad, velocity [ω_m, ω_o] rad/s,
                          effort [T_m applied (motor shaft), T_g (output)] N·m
    pub  gear_torque      geometry_msgs/WrenchStamped  torque.z = T_g
    pub  motor_torque     geometry_msgs/WrenchStamped  torque.z = T_m applied
    pub  gear_deflection  geometry_msgs/Vector3Stamped x = θ_m/i − θ_o, y = Δe, z = side
    pub  /diagnostics     diagnostic_msgs/DiagnosticArray
    pub  /clock           rosgraph_msgs/Clock  (clock_mode sim only)
    sub  joint_commands   sensor_msgs/JointState  effort of input_joint = T_m command
    sub  load_torque      geometry_msgs/WrenchStamped  torque.z = T_l
    sub  load_torque_plain  std_msgs/Float64  T_l
    srv  reset            std_srvs/Trigger  gear back to its initial state

Timing.  State k carries the stamp t_k = t_0 + k/rate.  The loop runs in its own
thread (see :mod:`swg_actuator.nodes.polling` for why not in the executor): it
sleeps to the absolute deadline of step k+1, takes the newest motor command,
integrates and publishes.  The number of steps owed is computed from the time since
t_0, so a late wake-up is caught up (held command, counted as overruns) and the
simulated time never drifts.  ``clock_mode: sim`` paces the same way on the steady
clock scaled by ``time_scale`` and publishes /clock.  With ``lockstep`` the step
from t_k to t_k+1 is taken only once the command stamped t_k has arrived (the batch
timing of :mod:`swg_actuator.scenario`), so results do not depend on machine load.
With ``use_sim_time`` in ``clock_mode: wall`` a timer on the node clock drives the
loop instead, so an external /clock sets the pace.
"""

import math
import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from swg_actuator.model import parameters as gear_parameters
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.model.simulator import GearSimulator
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import SIM_NODE_SCHEMA
from swg_actuator.nodes.polling import LoopThread, PolledSubscription, precise_sleep_until
from swg_actuator.nodes.raw_message import JointStateView, parse_joint_state, RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node
from swg_actuator.schema import ParameterError

__all__ = ['SimNode', 'main']

_SIDES = {-1: 'negative flank', 0: 'in backlash gap', 1: 'positive flank'}
# Reliable, because lockstep cannot afford a lost message; 100 deep (0.1 s at
# 1 kHz), because a reliable writer drops samples a slow reader has not yet
# acknowledged once its history is full, and Python readers on a loaded machine
# stall for 10–25 ms now and then (measured).
_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
# State topics also keep 5 s for late joiners (transient local): a recorder that
# discovers sim_node a moment after it started still gets every state from the
# first one, so a bag's count can equal the published count.  Volatile readers
# (the controller, `ros2 topic echo`) match as usual and get only new samples.
_STATE_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: How long stop() waits for reliable readers to acknowledge the last states (s).
_ACK_TIMEOUT_S = 4.0


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimNode(Node):
    """ROS wiring around one :class:`GearSimulator` (see module docstring)."""

    def __init__(self):
        super().__init__('sim_node')
        self.params = SchemaParameters(self, (GEAR_SCHEMA, SIM_NODE_SCHEMA),
                                       check=self._check, apply=self._apply)
        v = self.params.values
        self.sim = GearSimulator(self.params.subset(GEAR_SCHEMA))
        # The loop thread steps the gear while parameter sets and resets arrive on
        # the executor thread.
        self.lock = threading.Lock()
        self.rate = v['rate']
        self.dt = 1.0 / self.rate
        self.sim_clock = v['clock_mode'] == 'sim'
        self.lockstep = v['lockstep']
        self._apply_runtime(v)

        # Loop book-keeping: k steps taken since t_0 (stamps), m_0 the steady time of
        # t_0 (deadlines), both set by start(); counters for diagnostics.
        self.k = 0
        self.published_states = 0      # joint_states messages sent (diagnostics, exit log)
        self.t0_ns = 0
        self.base = (time.monotonic_ns(), 0)
        self.command = 0.0
        self.command_ns = None          # steady time the last accepted command was taken
        self.timed_out = True           # no command yet: torque 0
        self.load = 0.0
        self.answered = False           # lockstep: command for state k is here
        self.waiting_since = time.monotonic()
        self.counts = dict(overruns=0, slips=0, rejected_commands=0, rejected_load=0,
                           stale_commands=0, resent_states=0, resets=0)
        self.latency_ns = 0
        self._window = (time.monotonic(), 0, 0.0)   # wall, k, substeps at window start
        self._max_late_ns = 0
        self._last_level = None

        self._build_messages(v['input_joint'], v['output_joint'])
        self.js_pub = self.create_publisher(JointState, 'joint_states', _STATE_QOS)
        self.gear_pub = self.create_publisher(WrenchStamped, 'gear_torque', _STATE_QOS)
        self.motor_pub = self.create_publisher(WrenchStamped, 'motor_torque', _STATE_QOS)
        self.defl_pub = self.create_publisher(Vector3Stamped, 'gear_deflection', _STATE_QOS)
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', _QOS)
                          if self.sim_clock else None)
        self.commands = PolledSubscription(self, JointState, 'joint_commands', _QOS,
                                           decode=parse_joint_state)
        self.create_subscription(WrenchStamped, 'load_torque',
                                 lambda m: self._on_load(m.wrench.torque.z), _QOS)
        self.create_subscription(Float64, 'load_torque_plain',
                                 lambda m: self._on_load(m.data), _QOS)
        self.create_service(Trigger, 'reset', self._on_reset)
        self.diag_timer = self.create_timer(1.0 / v['diagnostics_rate'], self._publish_diag,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._loop = None
        self.tick_timer = None
        external_clock = self.get_parameter('use_sim_time').value and not self.sim_clock
        # Load the compiled kernels now (first calls take ~0.1–1 s each), not in
        # the first periods, which would otherwise all be overruns.
        GearSimulator(self.sim.values).step(0.0, 0.0, self.dt)
        self.sim.deflection()
        self.external_clock = external_clock
        self.get_logger().info(
            f'{self.rate:g} Hz, clock_mode {v["clock_mode"]}'
            + (', lockstep' if self.lockstep else '')
            + (', driven by /clock' if external_clock else '')
            + f', gear.ratio {self.sim.ratio:g}, backlash {v["gear.backlash"]:.4g} rad')

    def start(self):
        """Start the loop: a thread, or a node-clock timer when /clock comes from outside."""
        # t_0 and m_0 are taken here, not at construction, so the first periods
        # are not a catch-up burst of states stamped in the past.
        self._anchor(0)
        self._publish_state()
        if self.external_clock:
            self.tick_timer = self.create_timer(self.dt, self._on_tick)
        else:
            self._loop = LoopThread(
                self, self._lockstep_once if self.lockstep else self._realtime_once,
                'sim_loop', self.params.values['thread_priority'])
            self._loop.start()

    def stop(self):
        """Stop the loop thread, let readers acknowledge the last states, log the count."""
        if self._loop is not None:
            self._loop.stop()
        # Reliable readers (a recorder) may still be catching up: give them the tail.
        # A recorder near saturation on 2 cores can be a few seconds behind.
        acked = self.js_pub.wait_for_all_acked(Duration(seconds=_ACK_TIMEOUT_S))
        print(f'sim_node: published {self.published_states} joint_states'
              + ('' if acked else f' (not all acknowledged by the readers within '
                                  f'{_ACK_TIMEOUT_S:g} s: the newest may be lost to them)'),
              flush=True)

    # -- parameters ---------------------------------------------------------------------
    def _check(self, changes, values):
        gear = {n: x for n, x in changes.items() if n in GEAR_SCHEMA}
        if gear:
            gear_parameters.validate(gear, base={n: values[n] for n in GEAR_SCHEMA.names()})
        merged = dict(values, **changes)
        if merged['lockstep'] and merged['clock_mode'] != 'sim':
            raise ParameterError('lockstep = True refused: needs clock_mode sim '
                                 '(sim_node must own the clock to wait for commands)')
        if merged['time_scale'] == 0.0 and not merged['lockstep']:
            raise ParameterError('time_scale = 0.0 refused: "as fast as possible" needs '
                                 'lockstep (else nothing paces the loop)')

    def _apply(self, changes):
        gear = {n: x for n, x in changes.items() if n in GEAR_SCHEMA}
        if gear:
            with self.lock:
                self.sim.set_parameters(gear)
            self.get_logger().info('gear parameters changed: ' + ', '.join(
                f'{n}={x}' for n, x in gear.items()))
        self._apply_runtime(self.params.values)
        if 'time_scale' in changes:
            self.base = (time.monotonic_ns(), self.k)   # keep simulated time continuous
        if 'diagnostics_rate' in changes:
            self.diag_timer.timer_period_ns = int(1e9 / changes['diagnostics_rate'])

    def _apply_runtime(self, v):
        self.time_scale = v['time_scale']
        self.command_timeout = v['command_timeout']
        self.max_command = v['max_motor_command']
        self.max_load = v['max_load_torque']
        self.max_behind = max(1, int(v['max_catch_up'] * self.rate))

    # -- time ---------------------------------------------------------------------------
    def _deadline_ns(self, k: int) -> int:
        """Return the steady time at which step ``k`` is due."""
        base_ns, base_k = self.base
        scale = self.time_scale if self.sim_clock else 1.0
        return base_ns + round((k - base_k) * 1e9 / (self.rate * scale))

    def _target_step(self) -> int:
        """Return the step index the clock says we should be at."""
        if self.tick_timer is not None:
            return int((self.get_clock().now().nanoseconds - self.t0_ns) * 1e-9 * self.rate)
        base_ns, base_k = self.base
        scale = self.time_scale if self.sim_clock else 1.0
        return base_k + int((time.monotonic_ns() - base_ns) * 1e-9 * scale * self.rate)

    def _anchor(self, k: int) -> None:
        """Make step ``k`` due now: deadline m_k and (wall clock) stamp t_k = now.

        Used at start and after a slip.  Re-reading the clock for the stamps too
        (rather than shifting t_0 by whole periods) keeps each state stamped
        when it is published; a slip would otherwise leave the stamps up to a
        period behind, and the offsets of successive slips add up.
        """
        self.base = (time.monotonic_ns(), k)
        if not self.sim_clock:
            self.t0_ns = self.get_clock().now().nanoseconds - round(k * 1e9 / self.rate)

    def _state_ns(self, k: int) -> int:
        return self.t0_ns + round(k * 1e9 / self.rate)

    # -- loop ---------------------------------------------------------------------------
    def _realtime_once(self):
        late = precise_sleep_until(self._deadline_ns(self.k + 1))
        self._max_late_ns = max(self._max_late_ns, late)
        self._take_commands()
        self._supervise()
        behind = self._target_step() - self.k
        if behind <= 0:
            return
        if behind > self.max_behind:
            # Too far behind (debugger, suspended process): move the time base
            # instead of integrating a burst the controller never saw.
            self.counts['slips'] += 1
            self._anchor(self.k + 1)
            behind = 1
        self.counts['overruns'] += behind - 1
        self._step_and_publish(behind)

    def _lockstep_once(self):
        if not self.answered:
            waited = time.monotonic() - self.waiting_since
            if waited > self.command_timeout:
                # A controller that joined late (or a lost sample) never saw state k:
                # send it again rather than wait forever.
                self.counts['resent_states'] += 1
                self.waiting_since = time.monotonic()
                self._publish_state()
                self._check_level()
                return
            if self.commands.wait(min(self.command_timeout - waited, 0.05) + 1e-4):
                self._take_commands()
            if not self.answered:
                self._check_level()
                return
        if self.time_scale > 0.0:
            precise_sleep_until(self._deadline_ns(self.k + 1))
            if self._target_step() - self.k > self.max_behind:
                self.base = (time.monotonic_ns(), self.k)   # stalled: do not race after
                self.counts['slips'] += 1
        self._step_and_publish(1)
        self._check_level()

    def _on_tick(self):
        """Advance on the node clock (use_sim_time with an external /clock)."""
        if self.k == 0 and self.t0_ns == 0:
            # /clock had not started at construction: t_0 is its first reading.
            self.t0_ns = self.get_clock().now().nanoseconds
            return
        self._take_commands()
        self._supervise()
        behind = self._target_step() - self.k
        if behind <= 0:
            return
        if behind > self.max_behind:
            self.counts['slips'] += 1
            self._anchor(self.k + 1)
            behind = 1
        self.counts['overruns'] += behind - 1
        self._step_and_publish(behind)

    def _step_and_publish(self, steps: int):
        torque = 0.0 if self.timed_out else self.command
        with self.lock:
            # A catch-up burst still publishes every state on joint_states, so
            # consumers (analysis, bags) see uniform 1/rate sampling; the torque and
            # deflection topics carry the newest state only.
            for i in range(steps):
                self.sim.step(torque, self.load, self.dt)
                self.k += 1
                if i < steps - 1:
                    self._publish_joint_states(*divmod(self._state_ns(self.k), 1_000_000_000))
            self.answered = False
            self.waiting_since = time.monotonic()
            self._publish_state()

    def _build_messages(self, input_joint, output_joint):
        # Serialized once, stamp and values patched per period (RawMessage): the
        # Python-to-C conversion of publish(msg) is most of the per-period cost.
        def stamped(msg, frame, *setters):
            msg.header.frame_id = frame
            return RawMessage(msg, stamp=lambda m: m.header.stamp, setters=setters)

        def seq(field):
            return (lambda m, v: setattr(m, field, v), 2)
        self.js_raw = RawMessage(JointState(name=[input_joint, output_joint]),
                                 stamp=lambda m: m.header.stamp,
                                 sequences=[seq('position'), seq('velocity'), seq('effort')])
        torque_z = (lambda m, v: setattr(m.wrench.torque, 'z', v))
        self.gear_raw = stamped(WrenchStamped(), output_joint, torque_z)
        self.motor_raw = stamped(WrenchStamped(), input_joint, torque_z)
        self.defl_raw = stamped(Vector3Stamped(), output_joint,
                                *(lambda m, v, a=a: setattr(m.vector, a, v) for a in 'xyz'))
        self.clock_raw = RawMessage(ClockMsg(), stamp=lambda m: m.clock)
        self.input_joint = input_joint

    def _publish_state(self):
        sim = self.sim
        ns = self._state_ns(self.k)
        sec, nsec = divmod(ns, 1_000_000_000)
        if self.clock_pub is not None:
            self.clock_pub.publish(self.clock_raw.pack(sec, nsec))
        tm, tg, theta_m, theta_o = self._publish_joint_states(sec, nsec)
        self.gear_pub.publish(self.gear_raw.pack(sec, nsec, tg))
        self.motor_pub.publish(self.motor_raw.pack(sec, nsec, tm))
        _, de, side = sim.deflection()
        self.defl_pub.publish(self.defl_raw.pack(sec, nsec, theta_m / sim.ratio - theta_o, de,
                                                 float(side)))

    def _publish_joint_states(self, sec, nsec):
        sim = self.sim
        tm, tg = sim.applied_motor_torque, sim.gear_torque
        theta_m, theta_o = sim.motor_angle, sim.output_angle
        self.js_pub.publish(self.js_raw.pack(sec, nsec, theta_m, theta_o, sim.motor_velocity,
                                             sim.output_velocity, tm, tg))
        self.published_states += 1
        return tm, tg, theta_m, theta_o

    # -- inputs -------------------------------------------------------------------------
    def _take_commands(self):
        for msg, info in self.commands.take_all():
            self._on_command(msg, info)

    def _on_command(self, msg: JointStateView, info):
        if msg is None:
            self.counts['rejected_commands'] += 1    # undecodable
            return
        names = msg.name
        if names:
            idx = names.index(self.input_joint) if self.input_joint in names else -1
        else:
            idx = 0   # an unnamed single-joint command is taken as the motor's
        if idx < 0 or idx >= len(msg.effort) or not math.isfinite(msg.effort[idx]) \
                or abs(msg.effort[idx]) > self.max_command:
            # Never integrated: a NaN would poison the state for good.
            self.counts['rejected_commands'] += 1
            return
        stamp_ns = msg.stamp_ns
        if self.lockstep:
            if stamp_ns != self._state_ns(self.k) or self.answered:
                self.counts['stale_commands'] += 1   # old, or a second answer to state k
                return
            self.answered = True
        self.command = float(msg.effort[idx])
        self.command_ns = time.monotonic_ns()
        if stamp_ns and not self.sim_clock:
            self.latency_ns = info['received_timestamp'] - stamp_ns
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('motor commands received: control resumed')
            self._publish_diag()

    def _on_load(self, value: float):
        if not math.isfinite(value) or abs(value) > self.max_load:
            self.counts['rejected_load'] += 1
            return
        self.load = float(value)

    def _on_reset(self, request, response):
        with self.lock:
            self.sim.reset()
        self.counts['resets'] += 1
        response.success = True
        response.message = f'gear reset to its initial state at t = {self.k * self.dt:.6f} s'
        self.get_logger().info(response.message)
        return response

    # -- supervision --------------------------------------------------------------------
    def _supervise(self):
        age_ok = (self.command_ns is not None
                  and (time.monotonic_ns() - self.command_ns) * 1e-9 <= self.command_timeout)
        if not age_ok and not self.timed_out:
            self.timed_out = True
            self.get_logger().warn(f'no motor command for {self.command_timeout:g} s: '
                                   'motor torque 0 until commands return')
            self._publish_diag()

    def _check_level(self):
        if self._command_level() != self._last_level:
            self._publish_diag()

    def _command_level(self):
        if self.lockstep:
            waiting = not self.answered and (time.monotonic() - self.waiting_since
                                             > self.command_timeout)
            return diag.WARN if waiting else diag.OK
        return diag.WARN if self.timed_out else diag.OK

    def _command_status(self):
        age = (float('inf') if self.command_ns is None
               else (time.monotonic_ns() - self.command_ns) * 1e-9)
        values = {'command_age_s': age, 'motor_command_Nm': self.command,
                  'applied_motor_torque_Nm': self.sim.applied_motor_torque,
                  'load_torque_Nm': self.load, 'command_timeout_s': self.command_timeout,
                  'loop_latency_ms': self.latency_ns * 1e-6}
        for key in ('rejected_commands', 'rejected_load', 'stale_commands', 'resent_states'):
            values[key] = self.counts[key]
        level = self._command_level()
        if self.lockstep:
            msg = (f'lockstep: waiting for the command of t = {self.k * self.dt:.6f} s'
                   if level != diag.OK else 'lockstep: commands arriving')
        elif self.timed_out:
            msg = ('no motor command yet: torque 0' if self.command_ns is None
                   else f'command timeout ({age:.3f} s old): motor torque 0')
        else:
            msg = 'commands arriving'
        return diag.status('sim_node: command', level, msg, values)

    def _publish_diag(self):
        wall, k0, sub0 = self._window
        now = time.monotonic()
        k = self.k
        steps = k - k0
        substeps = self.sim.stats[0]
        span = max(now - wall, 1e-9)
        self._window = (now, k, substeps)
        loop = {'rate_nominal_hz': self.rate, 'rate_achieved_hz': steps / span,
                'real_time_factor': steps * self.dt / span, 'sim_time_s': k * self.dt,
                'overruns': self.counts['overruns'], 'slips': self.counts['slips'],
                'max_lateness_ms': self._max_late_ns * 1e-6,
                'substeps_per_step': (substeps - sub0) / steps if steps else 0.0,
                'contact_events': int(self.sim.stats[1]),
                'unlocated_events': int(self.sim.stats[2]), 'resets': self.counts['resets'],
                'published_joint_states': self.published_states}
        self._max_late_ns = 0
        loop_level = diag.WARN if self.counts['slips'] else diag.OK
        loop_msg = (f'{loop["rate_achieved_hz"]:.1f} Hz, RTF {loop["real_time_factor"]:.3f}'
                    + (f', {self.counts["slips"]} slips' if self.counts['slips'] else ''))
        _, de, side = self.sim.deflection()
        gear = {'contact': _SIDES[int(side)], 'contact_side': int(side),
                'elastic_deflection_rad': de, 'gear_torque_Nm': self.sim.gear_torque,
                'temperature_C': self.params.values['temperature'],
                'lubricant': self.params.values['lubricant']}
        command = self._command_status()
        self._last_level = command.level
        statuses = [diag.status('sim_node: loop', loop_level, loop_msg, loop), command,
                    diag.status('sim_node: gear', diag.OK, _SIDES[int(side)], gear)]
        self.diag_pub.publish(diag.diagnostic_array(_stamp(self._state_ns(k)), statuses))


def main(args=None):
    """Run sim_node until SIGINT/SIGTERM or shutdown; return the exit code."""
    return run_node(SimNode, 'sim_node', args, own_signals=True)


if __name__ == '__main__':
    raise SystemExit(main())
