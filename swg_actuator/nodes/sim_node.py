"""sim_node: strain-wave gear actuators integrated in real time (or in lockstep).

Wiring only: the physics is :class:`~swg_actuator.model.simulator.GearSimulator` (one
gear) or :class:`~swg_actuator.model.robot_simulator.RobotSimulator` (every joint of a
``robot_description``), wired to topics by :mod:`swg_actuator.nodes.sim_plants`, which
also documents the robot layout.

Topics of the single-gear layout (relative names)::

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
    srv  ~/reset          std_srvs/Trigger  gear back to its initial state

Timing.  State k carries the stamp t_k = t_0 + k/rate.  The loop runs in its own
thread (see :mod:`swg_actuator.nodes.polling` for why not in the executor): it
sleeps to the absolute deadline of step k+1, takes the newest motor command,
integrates and publishes.  The number of steps owed is computed from the time since
t_0, so a late wake-up is caught up (held command, counted as overruns) and the
simulated time never drifts.  ``clock_mode: sim`` paces the same way on the steady
clock scaled by ``time_scale`` and publishes /clock.  With ``lockstep`` the step
from t_k to t_k+1 is taken only once the command stamped t_k has arrived (the batch
timing of :mod:`swg_actuator.scenario`), so results do not depend on machine load.
In the robot layout no command carries a stamp (ros2_control stamps with its own
clock): the step is taken after the first command received after state k, waiting
only after every ``command_every``-th state.
With ``use_sim_time`` in ``clock_mode: wall`` a timer on the node clock drives the
loop instead, so an external /clock sets the pace.
"""

import dataclasses
import math
import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.duration import Duration

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from swg_actuator.model import parameters as gear_parameters
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import (joint_schemas, SIM_NODE_SCHEMA,
                                                SIM_RUNTIME_SCHEMA)
from swg_actuator.nodes.polling import LoopThread, precise_sleep_until
from swg_actuator.nodes.raw_message import JointStateView, RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node
from swg_actuator.loop.step_clock import StepClock
from swg_actuator.nodes.sim_plants import COMMAND_QOS, GearPlant, RobotPlant
from swg_actuator.robot.spec import validate_joint
from swg_actuator.schema import ParameterError, Schema

__all__ = ['SimNode', 'main']

_QOS = COMMAND_QOS


#: How long /diagnostics report the loop WARN after a slip (s).
_SLIP_WARN_S = 5.0
#: How long stop() waits for reliable readers to acknowledge the last states (s).
_ACK_TIMEOUT_S = 4.0


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimNode(Node):
    """ROS wiring around one plant: a gear or a robot (see module docstring)."""

    def __init__(self):
        super().__init__('sim_node')
        # robot_description decides the layout, so it is read before the rest is declared.
        self.robot = None
        description = self._declared_robot_description()
        if description:
            from swg_actuator.robot.description import (load_robot_description,
                                                        RobotDescriptionError)
            try:
                self.robot = load_robot_description(description)
            except RobotDescriptionError as exc:
                # Refused like a bad parameter: one line, exit code 2 (run_node).
                raise ParameterError(f'robot_description refused: {exc}') from None
        physics = ((GEAR_SCHEMA,) if self.robot is None
                   else tuple(joint_schemas(j.name, j.values) for j in self.robot.joints))
        self.params = SchemaParameters(self, physics + (SIM_RUNTIME_SCHEMA,),
                                       check=self._check, apply=self._apply)
        v = self.params.values
        if self.robot is not None:
            self.robot = self._with_overrides(self.robot, v)
        self.plant = (GearPlant(self, self.params.subset(GEAR_SCHEMA), v) if self.robot is None
                      else RobotPlant(self, self.robot, v))
        self.sim = self.plant.sim
        # The loop thread steps the plant while parameter sets and resets arrive on
        # the executor thread.
        self.lock = threading.Lock()
        self.rate = v['rate']
        self.dt = 1.0 / self.rate
        self.sim_clock = v['clock_mode'] == 'sim'
        self.clock = StepClock(self.rate, self.sim_clock,
                               wall_ns=lambda: self.get_clock().now().nanoseconds)
        self.lockstep = v['lockstep']
        self.command_every = v['command_every'] if self.robot is not None else 1
        self._apply_runtime(v)

        # Loop book-keeping: k steps taken since t_0 (stamps), m_0 the steady time of
        # t_0 (deadlines), both set by start(); counters for diagnostics.
        self.published_states = 0      # state messages sent (diagnostics, exit log)
        self.command_ns = None          # steady time the last accepted command was taken
        self.timed_out = True           # no command yet: torque 0 (robot: hold position)
        self.load = 0.0
        self.answered = False           # lockstep: command for state k is here
        self.waiting_since = time.monotonic()
        self.counts = dict(rejected_commands=0, rejected_load=0, stale_commands=0,
                           resent_states=0, resets=0, held_steps=0)
        self.latency_ns = 0
        self._window = (time.monotonic(), 0, 0.0)   # wall, k, substeps at window start
        self._max_late_ns = 0
        self._last_level = None
        self._slips_seen = (0, -math.inf)   # slip count at the last report, when it grew

        self.commands = self.plant.commands
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', _QOS)
                          if self.sim_clock else None)
        self.clock_raw = RawMessage(ClockMsg(), stamp=lambda m: m.clock)
        self.create_subscription(WrenchStamped, 'load_torque',
                                 lambda m: self._on_load(m.wrench.torque.z), _QOS)
        self.create_subscription(Float64, 'load_torque_plain',
                                 lambda m: self._on_load(m.data), _QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.diag_timer = self.create_timer(1.0 / v['diagnostics_rate'], self._publish_diag,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

        self._loop = None
        self.tick_timer = None
        self.external_clock = self.get_parameter('use_sim_time').value and not self.sim_clock
        self.get_logger().info(
            f'{self.rate:g} Hz, clock_mode {v["clock_mode"]}'
            + (', lockstep' if self.lockstep else '')
            + (', driven by /clock' if self.external_clock else '')
            + f', {self.plant.describe()}')

    @staticmethod
    def _with_overrides(robot, values):
        """Return ``robot`` with the start-up values of its ``<joint>.*`` parameters."""
        joints = []
        for j in robot.joints:
            own = {n[len(j.name) + 1:]: x for n, x in values.items()
                   if n.startswith(j.name + '.')}
            joints.append(dataclasses.replace(j, values=validate_joint(own, joint=j.name)))
        return dataclasses.replace(robot, joints=tuple(joints))

    def _declared_robot_description(self) -> str:
        spec = SIM_NODE_SCHEMA['robot_description']
        one = SchemaParameters(self, (Schema('sim_node layout', (spec,)),))
        return one.values['robot_description']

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
        acked = self.plant.state_pub.wait_for_all_acked(Duration(seconds=_ACK_TIMEOUT_S))
        print(f'sim_node: published {self.published_states} joint_states'
              + ('' if acked else f' (not all acknowledged by the readers within '
                                  f'{_ACK_TIMEOUT_S:g} s: the newest may be lost to them)'),
              flush=True)

    # -- parameters ---------------------------------------------------------------------
    def _physics_changes(self, changes):
        """Group accepted names by joint: {joint index or None: {gear/drive name: value}}."""
        groups = {}
        for name, value in changes.items():
            if self.robot is None:
                if name in GEAR_SCHEMA:
                    groups.setdefault(None, {})[name] = value
                continue
            joint, _, rest = name.partition('.')
            if rest and joint in self.robot.names:
                groups.setdefault(self.robot.index(joint), {})[rest] = value
        return groups

    def _check(self, changes, values):
        for joint, group in self._physics_changes(changes).items():
            if joint is None:
                gear_parameters.validate(group, base={n: values[n] for n in GEAR_SCHEMA.names()})
            elif hasattr(self, 'sim'):
                self.sim.check_parameters(joint, group)
        merged = dict(values, **changes)
        if merged['lockstep'] and merged['clock_mode'] != 'sim':
            raise ParameterError('lockstep = True refused: needs clock_mode sim '
                                 '(sim_node must own the clock to wait for commands)')
        if merged['time_scale'] == 0.0 and not merged['lockstep']:
            raise ParameterError('time_scale = 0.0 refused: "as fast as possible" needs '
                                 'lockstep (else nothing paces the loop)')

    def _apply(self, changes):
        groups = self._physics_changes(changes)
        for joint, group in groups.items():
            with self.lock:
                if joint is None:
                    self.sim.set_parameters(group)
                else:
                    self.sim.set_parameters(joint, group)
        if groups:
            # Throttled: a storm of sets must not turn into a storm of log lines.
            self.get_logger().info('physics parameters changed: ' + ', '.join(
                f'{n}={x}' for n, x in changes.items()), throttle_duration_sec=1.0)
        self._apply_runtime(self.params.values)
        if 'time_scale' in changes:
            self.clock.rebase(time.monotonic_ns())   # keep simulated time continuous
        if 'diagnostics_rate' in changes:
            self.diag_timer.timer_period_ns = int(1e9 / changes['diagnostics_rate'])

    def _apply_runtime(self, v):
        self.time_scale = v['time_scale']
        self.command_timeout = v['command_timeout']
        self.max_load = v['max_load_torque']
        self.clock.configure(v['time_scale'], v['max_catch_up'])
        if hasattr(self, 'plant'):
            if self.robot is None:
                self.plant.max_command = v['max_motor_command']
            else:
                self.plant.router.bounds.update(position=v['max_position_command'],
                                                velocity=v['max_velocity_command'],
                                                effort=v['max_effort_command'])

    # -- time ---------------------------------------------------------------------------
    @property
    def k(self) -> int:
        """Index of the newest state."""
        return self.clock.k

    def _anchor(self, k: int) -> None:
        """Make step ``k`` due now, stamped now (see :class:`StepClock`)."""
        self.clock.anchor(k, time.monotonic_ns())

    def _state_ns(self, k: int) -> int:
        return self.clock.state_ns(k)

    # -- loop ---------------------------------------------------------------------------
    def _realtime_once(self):
        late = precise_sleep_until(self.clock.deadline_ns(self.k + 1))
        self._max_late_ns = max(self._max_late_ns, late)
        self._catch_up()

    def _catch_up(self):
        """Take the commands, then integrate every period the clock says is owed."""
        self._take_commands()
        self._supervise()
        if self.tick_timer is not None:
            target = self.clock.target_from_stamp(self.get_clock().now().nanoseconds)
        else:
            target = self.clock.target_step(time.monotonic_ns())
        # Too far behind (debugger, suspended process), the clock moves its time base
        # instead of owing a burst the controller never saw.
        steps = self.clock.owed(target, time.monotonic_ns())
        if steps:
            self._step_and_publish(steps)

    def _must_wait(self) -> bool:
        """Return whether state k needs an answer before step k+1 (lockstep)."""
        return self.k % self.command_every == 0

    def _lockstep_once(self):
        if not self.answered and self._must_wait():
            waited = time.monotonic() - self.waiting_since
            if waited > self.command_timeout:
                if self.robot is not None:
                    # ros2_control may skip a write (its threshold): step with the
                    # held command rather than wait for ever.
                    self.counts['held_steps'] += 1
                    self.answered = True
                else:
                    # A controller that joined late (or a lost sample) never saw state
                    # k: send it again rather than wait forever.
                    self.counts['resent_states'] += 1
                    self.waiting_since = time.monotonic()
                    self._publish_state()
                    self._check_level()
                    return
            if not self.answered:
                if self.commands.wait(min(self.command_timeout - waited, 0.05) + 1e-4):
                    self._take_commands()
                if not self.answered:
                    self._check_level()
                    return
        if self.time_scale > 0.0:
            precise_sleep_until(self.clock.deadline_ns(self.k + 1))
            self.clock.stalled(time.monotonic_ns())   # stalled: do not race after
        self._take_commands()
        self._step_and_publish(1)
        self._check_level()

    def _on_tick(self):
        """Advance on the node clock (use_sim_time with an external /clock)."""
        if self.k == 0 and self.clock.t0_ns == 0:
            # /clock had not started at construction: t_0 is its first reading.
            self.clock.t0_ns = self.get_clock().now().nanoseconds
            return
        self._catch_up()

    def _step_and_publish(self, steps: int):
        with self.lock:
            # A catch-up burst still publishes every state on the state topic, so
            # consumers (analysis, bags) see uniform 1/rate sampling; the other
            # topics carry the newest state only.
            for i in range(steps):
                self.plant.step(self.dt, self.load)
                self.clock.k += 1
                if i < steps - 1:
                    self.plant.publish(*divmod(self._state_ns(self.k), 1_000_000_000),
                                       full=False)
                    self.published_states += 1
            self.answered = False
            self.waiting_since = time.monotonic()
            self._publish_state()

    def _publish_state(self):
        sec, nsec = divmod(self._state_ns(self.k), 1_000_000_000)
        if self.clock_pub is not None:
            self.clock_pub.publish(self.clock_raw.pack(sec, nsec))
        self.plant.publish(sec, nsec)
        self.published_states += 1

    # -- inputs -------------------------------------------------------------------------
    def _take_commands(self):
        for msg, info in self.commands.take_all():
            self._on_command(msg, info)

    def _on_command(self, msg: JointStateView, info):
        value = None if msg is None else self.plant.command_value(msg)
        if value is None:
            # Undecodable, or nothing usable in it: never integrated.
            self.counts['rejected_commands'] += 1
            return
        stamp_ns = msg.stamp_ns
        if self.lockstep:
            if self.answered:
                self.counts['stale_commands'] += 1   # a second answer to state k
                return
            if self.robot is None and stamp_ns != self._state_ns(self.k):
                self.counts['stale_commands'] += 1   # answers another state
                return
            self.answered = True
        with self.lock:
            self.plant.accept(value)
        self.command_ns = time.monotonic_ns()
        if stamp_ns and not self.sim_clock:
            self.latency_ns = info['received_timestamp'] - stamp_ns
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info('commands received: control resumed')
            self._publish_diag()

    def _on_load(self, value: float):
        if not math.isfinite(value) or abs(value) > self.max_load:
            self.counts['rejected_load'] += 1
            return
        self.load = float(value)

    def _on_reset(self, request, response):
        with self.lock:
            self.plant.reset()
        self.counts['resets'] += 1
        response.success = True
        response.message = f'reset to the initial state at t = {self.k * self.dt:.6f} s'
        self.get_logger().info(response.message)
        return response

    # -- supervision --------------------------------------------------------------------
    def _supervise(self):
        age_ok = (self.command_ns is not None
                  and (time.monotonic_ns() - self.command_ns) * 1e-9 <= self.command_timeout)
        if not age_ok and not self.timed_out:
            self.timed_out = True
            with self.lock:
                self.plant.timeout()
            self.get_logger().warn(
                f'no command for {self.command_timeout:g} s: '
                + ('motor torque 0' if self.robot is None else
                   'torque and velocity commands 0, positions held')
                + ' until commands return')
            self._publish_diag()

    def _check_level(self):
        if self._command_level() != self._last_level:
            self._publish_diag()

    def _command_level(self):
        if self.lockstep:
            waiting = not self.answered and (time.monotonic() - self.waiting_since
                                             > self.command_timeout)
            return diag.WARN if waiting else diag.OK
        if self.robot is not None:
            # A robot at rest under ros2_control gets no commands (its write() skips
            # them below the threshold): holding is normal, not a fault.
            return diag.WARN if self.plant.router.counts['unknown_joints'] else diag.OK
        return diag.WARN if self.timed_out else diag.OK

    def _command_status(self):
        age = (float('inf') if self.command_ns is None
               else (time.monotonic_ns() - self.command_ns) * 1e-9)
        values = {'command_age_s': age, 'load_torque_Nm': self.load,
                  'command_timeout_s': self.command_timeout,
                  'loop_latency_ms': self.latency_ns * 1e-6}
        values.update(self.plant.command_counts())
        for key in ('rejected_commands', 'rejected_load', 'stale_commands', 'resent_states',
                    'held_steps'):
            values[key] = self.counts[key]
        level = self._command_level()
        if self.lockstep:
            msg = (f'lockstep: waiting for the command of t = {self.k * self.dt:.6f} s'
                   if level != diag.OK else 'lockstep: commands arriving')
        elif self.timed_out:
            msg = ('no command yet' if self.command_ns is None
                   else f'command timeout ({age:.3f} s old)')
            msg += ': motor torque 0' if self.robot is None else ': holding'
        else:
            msg = 'commands arriving'
        if self.robot is not None and self.plant.router.unknown_names:
            msg += '; unknown joints: ' + ', '.join(self.plant.router.unknown_names)
        return diag.status('sim_node: command', level, msg, values)

    def _publish_diag(self):
        wall, k0, sub0 = self._window
        now = time.monotonic()
        k = self.k
        steps = k - k0
        substeps, events, unlocated = self.plant.stats()
        span = max(now - wall, 1e-9)
        self._window = (now, k, substeps)
        loop = {'rate_nominal_hz': self.rate, 'rate_achieved_hz': steps / span,
                'real_time_factor': steps * self.dt / span, 'sim_time_s': k * self.dt,
                'overruns': self.clock.overruns, 'slips': self.clock.slips,
                'max_lateness_ms': self._max_late_ns * 1e-6,
                'substeps_per_step': (substeps - sub0) / steps if steps else 0.0,
                'contact_events': int(events), 'unlocated_events': int(unlocated),
                'resets': self.counts['resets'],
                'published_joint_states': self.published_states}
        self._max_late_ns = 0
        # A slip is a fault of the moment (a stall, a start-up on a busy machine): WARN
        # while one is recent, and the count stays in the values.
        if self.clock.slips > self._slips_seen[0]:
            self._slips_seen = (self.clock.slips, now)
        since = now - self._slips_seen[1]
        loop_level = diag.WARN if since < _SLIP_WARN_S else diag.OK
        loop_msg = (f'{loop["rate_achieved_hz"]:.1f} Hz, RTF {loop["real_time_factor"]:.3f}'
                    + (f', {self.clock.slips} slips (last {since:.1f} s ago)'
                       if self.clock.slips else ''))
        gear_msg, gear = self.plant.gear_status(self.params.values)
        command = self._command_status()
        self._last_level = command.level
        statuses = [diag.status('sim_node: loop', loop_level, loop_msg, loop), command,
                    diag.status('sim_node: gear', diag.OK, gear_msg, gear)]
        self.diag_pub.publish(diag.diagnostic_array(_stamp(self._state_ns(k)), statuses))


def main(args=None):
    """Run sim_node until SIGINT/SIGTERM or shutdown; return the exit code."""
    return run_node(SimNode, 'sim_node', args, own_signals=True)


if __name__ == '__main__':
    raise SystemExit(main())
