"""sim_node: strain-wave gear actuators integrated in real time (or in lockstep).

Wiring only.  The plant is one gear or every joint of a ``robot_description``
(:mod:`swg_actuator.nodes.sim_plants`, which lists each layout's topics); the loop
(pacing, lockstep, commands, stepping) is :class:`~swg_actuator.loop.sim_loop.SimLoop`.
Common to both layouts::

    pub  /diagnostics       diagnostic_msgs/DiagnosticArray
    pub  /clock             rosgraph_msgs/Clock  (clock_mode sim only)
    sub  load_torque        geometry_msgs/WrenchStamped  torque.z = T_l (single gear)
    sub  load_torque_plain  std_msgs/Float64  T_l (single gear)
    srv  ~/reset            std_srvs/Trigger  back to the initial state

The loop runs in its own thread (:mod:`swg_actuator.nodes.polling` says why not in
the executor); with ``use_sim_time`` in ``clock_mode: wall`` a timer on the node
clock drives it instead, so an external /clock sets the pace.
"""

import math
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from swg_actuator.control.drive import DRIVE_SCHEMA
from swg_actuator.loop.live_parameters import LiveParameters
from swg_actuator.loop.sim_loop import SimLoop
from swg_actuator.loop.step_clock import StepClock
from swg_actuator.loop.supervision import CommandWatch, LoopMonitor
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.node_parameters import (check_sim_runtime, joint_schemas,
                                                SIM_NODE_SCHEMA, SIM_RUNTIME_SCHEMA)
from swg_actuator.nodes.loop_thread import LoopThread
from swg_actuator.nodes.raw_message import RawMessage
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node, wait_acknowledged
from swg_actuator.nodes.sim_plants import COMMAND_QOS, GearPlant, RobotPlant
from swg_actuator.schema import ParameterError, Schema
from swg_actuator.stamps import ns_to_text

__all__ = ['SimNode', 'main']

_LEVELS = (diag.OK, diag.WARN, diag.ERROR)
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
        # The physics values are checked once (self._check) and held by the simulator.
        self.params = SchemaParameters(self, physics + (SIM_RUNTIME_SCHEMA,),
                                       check=self._check, apply=self._apply, held=physics)
        v = self.params.values
        self.rate = v['rate']
        self.dt = 1.0 / self.rate
        if self.robot is None:
            self.plant = GearPlant(self, self.params.checked[None], v)
        else:
            self.robot = self.physics.robot_with(self.params.checked)   # start-up overrides
            self.physics = LiveParameters(self.robot)
            self.plant = RobotPlant(self, self.robot, v)
        self.sim = self.plant.sim
        self.sim_clock = v['clock_mode'] == 'sim'
        self.clock = StepClock(self.rate, self.sim_clock,
                               wall_ns=lambda: self.get_clock().now().nanoseconds)
        self.watch = CommandWatch(v['command_timeout'], v['lockstep'],
                                  resend=self.robot is None)
        self.monitor = LoopMonitor(self.rate)
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', COMMAND_QOS)
                          if self.sim_clock else None)
        clock_raw = RawMessage(ClockMsg(), stamp=lambda m: m.clock)
        self.loop = SimLoop(
            self.plant, self.clock, self.watch, self.monitor, self.dt,
            stamped_answers=self.robot is None,
            command_every=v['command_every'] if self.robot is not None else 1,
            publish_clock=(None if self.clock_pub is None else
                           lambda sec, nsec: self.clock_pub.publish(clock_raw.pack(sec, nsec))),
            report=self._publish_diag, log=self._log)
        self.lock = self.loop.lock
        self._apply_runtime(v)
        self.counts = dict(rejected_load=0, resets=0)

        self.diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(WrenchStamped, 'load_torque',
                                 lambda m: self._on_load(m.wrench.torque.z), COMMAND_QOS)
        self.create_subscription(Float64, 'load_torque_plain',
                                 lambda m: self._on_load(m.data), COMMAND_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.diag_timer = self.create_timer(1.0 / v['diagnostics_rate'], self._publish_diag,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._thread = None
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
        self.loop.start()
        if self.external_clock:
            self.create_timer(self.dt, lambda: self.loop.tick_once(
                self.get_clock().now().nanoseconds))
        else:
            self._thread = LoopThread(
                self, self.loop.lockstep_once if self.watch.lockstep else self.loop.realtime_once,
                'sim_loop', self.params.values['thread_priority'])
            self._thread.start()

    def stop(self):
        """Stop the loop thread, let readers acknowledge the last states, log the count."""
        if self._thread is not None:
            self._thread.stop()
        # Reliable readers (a recorder) may still be catching up: give them the tail.
        unacked = wait_acknowledged(self.plant.state_pub)
        loop = self.loop
        print(f'sim_node: published {loop.published} joint_states, stamps '
              f'{ns_to_text(loop.clock.state_ns(0))}..{ns_to_text(loop.clock.state_ns(loop.k))}'
              + unacked,
              flush=True)

    def _log(self, level, text):
        # One call line per severity: rclpy keys a log call's context on its caller's
        # line and raises ValueError when one line logs at two severities (a loop-killing
        # 'info' after a 'warn' here, once commands came back after a timeout).
        if level == 'warn':
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    # -- parameters ---------------------------------------------------------------------
    def _check(self, changes, values):
        merged = dict(values, **changes)
        # The checked physics sets, which _apply hands to the simulator (params.checked).
        checked = self.physics.check(getattr(self, 'sim', None), changes, 1.0 / merged['rate'])
        check_sim_runtime(merged)
        return checked

    def _apply(self, changes):
        with self.lock:
            changed = self.physics.apply(self.sim, self.params.checked)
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
        self.loop.time_scale = v['time_scale']
        self.loop.lead_ns = round(v['publish_lead'] * 1e9)
        self.watch.timeout = v['command_timeout']
        self.max_load = v['max_load_torque']
        self.clock.configure(v['time_scale'], v['max_catch_up'])
        if hasattr(self, 'plant'):
            self.plant.configure(v)

    # -- inputs -------------------------------------------------------------------------
    def _on_load(self, value: float):
        if not math.isfinite(value) or abs(value) > self.max_load:
            self.counts['rejected_load'] += 1
            return
        self.loop.load = float(value)

    def _on_reset(self, request, response):
        with self.lock:
            self.plant.reset()
        self.counts['resets'] += 1
        response.success = True
        response.message = f'reset to the initial state at t = {self.k * self.dt:.6f} s'
        self.get_logger().info(response.message)
        return response

    def _publish_diag(self):
        now_ns = time.monotonic_ns()
        due = not (self.watch.lockstep or self.external_clock) and self.loop.time_scale > 0
        loop_level, loop_msg, loop = self.monitor.report(now_ns * 1e-9, self.k, self.clock,
                                                         self.plant.stats(), due)
        loop.update(resets=self.counts['resets'], published_joint_states=self.loop.published)
        watch = self.watch
        values = {'command_age_s': watch.age(now_ns), 'load_torque_Nm': self.loop.load,
                  'command_timeout_s': watch.timeout,
                  'loop_latency_ms': self.loop.latency_ns * 1e-6,
                  'command_delivery_max_ms': self.loop.take_delivery_max() * 1e-6,
                  'rejected_load': self.counts['rejected_load'], **watch.counts,
                  **self.plant.command_counts()}
        level = _LEVELS[self.loop.command_level()]
        msg = watch.message(now_ns, self.k * self.dt, self.plant.safe_state)
        msg += self.plant.problem_text()
        self.loop.last_level = self.loop.command_level()
        gear_msg, gear = self.plant.gear_status(self.sim.values)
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
