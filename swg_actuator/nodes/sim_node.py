"""sim_node: strain-wave gear actuators integrated in real time (or in lockstep).

Wiring only.  The plant is one gear or every joint of a ``robot_description``
(:mod:`swg_actuator.nodes.sim_plants`, which lists each layout's topics); pacing is
:class:`~swg_actuator.loop.step_clock.StepClock`, command supervision
:class:`~swg_actuator.loop.supervision.CommandWatch`.  Common to both layouts::

    pub  /diagnostics       diagnostic_msgs/DiagnosticArray
    pub  /clock             rosgraph_msgs/Clock  (clock_mode sim only)
    sub  load_torque        geometry_msgs/WrenchStamped  torque.z = T_l (single gear)
    sub  load_torque_plain  std_msgs/Float64  T_l (single gear)
    srv  ~/reset            std_srvs/Trigger  back to the initial state

The loop runs in its own thread (:mod:`swg_actuator.nodes.polling` says why not in
the executor): it sleeps to the deadline of step k+1, takes the newest commands,
integrates every period owed and publishes.  ``clock_mode: sim`` paces on the
steady clock scaled by ``time_scale`` and publishes /clock; with ``lockstep`` step
k+1 waits for the answer to state k (single gear: the command stamped t_k; robot:
the first command after state k, every ``command_every``-th state), so results do
not depend on machine load.  With ``use_sim_time`` in ``clock_mode: wall`` a timer
on the node clock drives the loop, so an external /clock sets the pace.
"""

import math
import threading
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from swg_actuator.control.drive import DRIVE_SCHEMA
from swg_actuator.loop.live_parameters import LiveParameters
from swg_actuator.loop.step_clock import StepClock
from swg_actuator.loop.supervision import CommandWatch, LoopMonitor
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import (check_sim_runtime, joint_schemas,
                                                SIM_NODE_SCHEMA, SIM_RUNTIME_SCHEMA)
from swg_actuator.nodes.polling import LoopThread, precise_sleep_until
from swg_actuator.nodes.raw_message import RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node
from swg_actuator.nodes.sim_plants import COMMAND_QOS, GearPlant, RobotPlant
from swg_actuator.robot.spec import with_joint_values
from swg_actuator.schema import ParameterError, Schema

__all__ = ['SimNode', 'main']

#: How long stop() waits for reliable readers to acknowledge the last states (s).
_ACK_TIMEOUT_S = 4.0
_LEVELS = (diag.OK, diag.WARN)
_GEAR_LEVELS = (diag.OK, diag.WARN, diag.ERROR)   # model.ratings OK, WARN, ERROR


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _load_robot(description: str):
    from swg_actuator.robot.description import load_robot_description, RobotDescriptionError
    try:
        return load_robot_description(description)
    except RobotDescriptionError as exc:
        # Refused like a bad parameter: one line, exit code 2 (run_node).
        raise ParameterError(f'robot_description refused: {exc}') from None


class SimNode(Node):
    """ROS wiring around one plant: a gear or a robot (see module docstring)."""

    #: What ``--help`` lists: the single-gear physics and the runtime parameters (in the
    #: robot layout every gear and drive parameter exists per joint, ``<joint>.gear.*``,
    #: ``<joint>.drive.*``).
    SCHEMAS = (GEAR_SCHEMA, DRIVE_SCHEMA, SIM_NODE_SCHEMA)

    def __init__(self):
        super().__init__('sim_node')
        # robot_description picks the layout, hence the physics parameters to declare.
        layout = Schema('sim_node layout', (SIM_NODE_SCHEMA['robot_description'],))
        description = SchemaParameters(self, (layout,)).values['robot_description']
        self.robot = _load_robot(description) if description else None
        self.physics = LiveParameters(self.robot)
        physics = ((GEAR_SCHEMA,) if self.robot is None
                   else tuple(joint_schemas(j.name, j.values) for j in self.robot.joints))
        self.params = SchemaParameters(self, physics + (SIM_RUNTIME_SCHEMA,),
                                       check=self._check, apply=self._apply)
        v = self.params.values
        self.rate = v['rate']
        self.dt = 1.0 / self.rate
        if self.robot is None:
            self.plant = GearPlant(self, self.params.subset(GEAR_SCHEMA), v)
        else:
            self.robot = with_joint_values(self.robot, v, dt=self.dt)   # start-up -p overrides
            self.physics = LiveParameters(self.robot)
            self.plant = RobotPlant(self, self.robot, v)
        self.sim = self.plant.sim
        # The loop thread steps the plant while parameter sets and resets arrive on
        # the executor thread.
        self.lock = threading.Lock()
        self.sim_clock = v['clock_mode'] == 'sim'
        self.clock = StepClock(self.rate, self.sim_clock,
                               wall_ns=lambda: self.get_clock().now().nanoseconds)
        self.watch = CommandWatch(v['command_timeout'], v['lockstep'],
                                  resend=self.robot is None)
        self.command_every = v['command_every'] if self.robot is not None else 1
        self.monitor = LoopMonitor(self.rate)
        self._apply_runtime(v)
        self.published_states = 0      # state messages sent (diagnostics, exit log)
        self.load = 0.0
        self.counts = dict(rejected_load=0, resets=0)
        self.latency_ns = 0
        self._last_level = None

        self.commands = self.plant.commands
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', COMMAND_QOS)
                          if self.sim_clock else None)
        self.clock_raw = RawMessage(ClockMsg(), stamp=lambda m: m.clock)
        self.create_subscription(WrenchStamped, 'load_torque',
                                 lambda m: self._on_load(m.wrench.torque.z), COMMAND_QOS)
        self.create_subscription(Float64, 'load_torque_plain',
                                 lambda m: self._on_load(m.data), COMMAND_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.diag_timer = self.create_timer(1.0 / v['diagnostics_rate'], self._publish_diag,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._loop = None
        self.tick_timer = None
        self.external_clock = self.get_parameter('use_sim_time').value and not self.sim_clock
        self.get_logger().info(
            f'{self.rate:g} Hz, clock_mode {v["clock_mode"]}'
            + (', lockstep' if self.watch.lockstep else '')
            + (', driven by /clock' if self.external_clock else '')
            + f', {self.plant.describe()}')

    @property
    def k(self) -> int:
        """Return the index of the newest state."""
        return self.clock.k

    def start(self):
        """Start the loop: a thread, or a node-clock timer when /clock comes from outside."""
        # t_0 is taken here, not at construction, so the first periods are not a
        # catch-up burst of states stamped in the past.
        self.clock.anchor(0, time.monotonic_ns())
        self._publish_state()
        self.watch.new_state(time.monotonic_ns())
        if self.external_clock:
            self.tick_timer = self.create_timer(self.dt, self._on_tick)
        else:
            self._loop = LoopThread(
                self, self._lockstep_once if self.watch.lockstep else self._realtime_once,
                'sim_loop', self.params.values['thread_priority'])
            self._loop.start()

    def stop(self):
        """Stop the loop thread, let readers acknowledge the last states, log the count."""
        if self._loop is not None:
            self._loop.stop()
        # Reliable readers (a recorder) may still be catching up: give them the tail.
        acked = self.plant.state_pub.wait_for_all_acked(Duration(seconds=_ACK_TIMEOUT_S))
        print(f'sim_node: published {self.published_states} joint_states'
              + ('' if acked else f' (not all acknowledged by the readers within '
                                  f'{_ACK_TIMEOUT_S:g} s: the newest may be lost to them)'),
              flush=True)

    # -- parameters ---------------------------------------------------------------------
    def _check(self, changes, values):
        merged = dict(values, **changes)
        self.physics.check(getattr(self, 'sim', None), changes, values, 1.0 / merged['rate'])
        check_sim_runtime(merged)

    def _apply(self, changes):
        with self.lock:
            changed = self.physics.apply(self.sim, changes)
        if changed:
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
        self.watch.timeout = v['command_timeout']
        self.max_load = v['max_load_torque']
        self.clock.configure(v['time_scale'], v['max_catch_up'])
        if hasattr(self, 'plant'):
            self.plant.configure(v)

    # -- loop ---------------------------------------------------------------------------
    def _realtime_once(self):
        self.monitor.late(precise_sleep_until(self.clock.deadline_ns(self.k + 1)))
        self._catch_up()

    def _catch_up(self):
        """Take the commands, then integrate every period the clock says is owed."""
        self._take_commands()
        self._supervise()
        now = time.monotonic_ns()
        target = (self.clock.target_from_stamp(self.get_clock().now().nanoseconds)
                  if self.tick_timer is not None else self.clock.target_step(now))
        steps = self.clock.owed(target, now)   # beyond max_catch_up: a slip, one step
        if steps:
            self._step_and_publish(steps)

    def _lockstep_once(self):
        watch = self.watch
        if not watch.answered and self.k % self.command_every == 0:
            waited = watch.waited(time.monotonic_ns())
            if waited > watch.timeout and watch.give_up(time.monotonic_ns()) == 'resend':
                # A controller that joined late (or a lost sample) never saw state k.
                self._publish_state()
                self._check_level()
                return
            if not watch.answered:
                if self.commands.wait(min(watch.timeout - waited, 0.05) + 1e-4):
                    self._take_commands()
                if not watch.answered:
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
                    self.plant.publish(*divmod(self.clock.state_ns(self.k), 1_000_000_000),
                                       full=False)
                    self.published_states += 1
            self.watch.new_state(time.monotonic_ns())
            self._publish_state()

    def _publish_state(self):
        sec, nsec = divmod(self.clock.state_ns(self.k), 1_000_000_000)
        if self.clock_pub is not None:
            self.clock_pub.publish(self.clock_raw.pack(sec, nsec))
        self.plant.publish(sec, nsec)
        self.published_states += 1

    # -- inputs -------------------------------------------------------------------------
    def _take_commands(self):
        for msg, info in self.commands.take_all():
            self._on_command(msg, info)

    def _on_command(self, msg, info):
        value = None if msg is None else self.plant.command_value(msg)
        if value is None:
            self.watch.reject()     # undecodable, or nothing usable: never integrated
            return
        stamp_ns = msg.stamp_ns
        ours = self.robot is not None or stamp_ns == self.clock.state_ns(self.k)
        if not self.watch.offer(ours):
            return
        with self.lock:
            self.plant.accept(value)
        if stamp_ns and not self.sim_clock:
            self.latency_ns = info['received_timestamp'] - stamp_ns
        if self.watch.accepted(time.monotonic_ns()):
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
        if self.watch.expired(time.monotonic_ns()):
            with self.lock:
                self.plant.timeout()
            self.get_logger().warn(f'no command for {self.watch.timeout:g} s: '
                                   f'{self.plant.safe_state} until commands return')
            self._publish_diag()

    def _command_level(self):
        return _LEVELS[self.watch.level(time.monotonic_ns(), self.plant.problems())]

    def _check_level(self):
        if self._command_level() != self._last_level:
            self._publish_diag()

    def _publish_diag(self):
        now_ns = time.monotonic_ns()
        loop_level, loop_msg, loop = self.monitor.report(now_ns * 1e-9, self.k, self.clock,
                                                         self.plant.stats())
        loop.update(resets=self.counts['resets'], published_joint_states=self.published_states)
        watch = self.watch
        values = {'command_age_s': watch.age(now_ns), 'load_torque_Nm': self.load,
                  'command_timeout_s': watch.timeout, 'loop_latency_ms': self.latency_ns * 1e-6,
                  'rejected_load': self.counts['rejected_load'], **watch.counts,
                  **self.plant.command_counts()}
        level = self._command_level()
        msg = watch.message(now_ns, self.k * self.dt, self.plant.safe_state)
        msg += self.plant.problem_text()
        self._last_level = level
        gear_msg, gear = self.plant.gear_status(self.params.values)
        statuses = [diag.status('sim_node: loop', _LEVELS[loop_level], loop_msg, loop),
                    diag.status('sim_node: command', level, msg, values),
                    diag.status('sim_node: gear', _GEAR_LEVELS[self.plant.gear_level()],
                                gear_msg, gear)]
        self.diag_pub.publish(diag.diagnostic_array(_stamp(self.clock.state_ns(self.k)),
                                                    statuses))


def main(args=None):
    """Run sim_node until SIGINT/SIGTERM or shutdown; return the exit code."""
    return run_node(SimNode, 'sim_node', args, own_signals=True)


if __name__ == '__main__':
    raise SystemExit(main())
