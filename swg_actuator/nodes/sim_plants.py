"""What sim_node simulates and how it is wired to topics: one gear, or a robot of joints.

sim_node's loop (pacing, catch-up, lockstep, /clock) is the same for both; a plant
owns the simulator, its command subscription, its state publishers and its part of
/diagnostics.

:class:`GearPlant` is the single-gear layout (no ``robot_description``)::

    pub  joint_states     [input_joint, output_joint]: [θ_m, θ_o], [ω_m, ω_o], [T_m, T_g]
    pub  gear_torque      geometry_msgs/WrenchStamped torque.z = T_g
    pub  motor_torque     geometry_msgs/WrenchStamped torque.z = T_m applied
    pub  gear_deflection  geometry_msgs/Vector3Stamped x = θ_m/i − θ_o, y = Δe, z = side
    sub  joint_commands   effort of input_joint = motor torque T_m (N·m)

:class:`RobotPlant` is the robot layout (a URDF ``<ros2_control>`` tag)::

    pub  <joint_states_topic>  JointState by URDF name: θ_o, ω_o, T_g (the robot joints)
    pub  motor_states          JointState by URDF name: θ_m, ω_m, T_m applied
    sub  <joint_commands_topic> JointState by name: position / velocity / effort at the
                               joint, through each joint's servo drive

Both plants watch the gear torque against the catalog ratings
(:class:`~swg_actuator.model.ratings.RatingMonitor`, one per joint): the counts and the
level go into the ``sim_node: gear`` diagnostic (:meth:`GearPlant.gear_level`).  With
``gear.ratcheting_fault`` a ratcheting event latches the plant's safe state until
``~/reset``: the single gear gets motor torque 0, the robot's drives all hold (torque and
velocity commands 0, positions held) and new commands are ignored.

The state topics of both layouts are volatile (as joint_state_broadcaster's), so
``ros2 topic echo --once`` prints the current state, and deep enough that a reliable
recorder that stalls for a moment loses nothing (:data:`STATE_QOS`).
"""

import math
import time

import numpy as np

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from swg_actuator.model.ratings import RatingBank, RatingMonitor, ratings_from_values
from swg_actuator.robot.simulator import RobotSimulator
from swg_actuator.model.joints import O_EFFORT, O_MOTOR_POSITION, O_MOTOR_TORQUE, O_POSITION
from swg_actuator.model.simulator import GearSimulator
from swg_actuator.jit_warm import COMPILE_NOTICE_S
from swg_actuator.nodes.polling import PolledSubscription, SubscriberCheck
from swg_actuator.nodes.raw_message import joint_state_message, JointStateLayout, RawMessage
from swg_actuator.robot.commands import CommandRouter

__all__ = ['GearPlant', 'RobotPlant', 'COMMAND_QOS', 'STATE_QOS', 'SIDES']

SIDES = {-1: 'negative flank', 0: 'in backlash gap', 1: 'positive flank'}
#: Commands: reliable, 100 deep (0.1 s at 1 kHz): Python readers on a loaded machine
#: stall for 10–25 ms now and then (measured), and lockstep cannot afford a loss.
COMMAND_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: State topics (both layouts): volatile, like joint_state_broadcaster's (a late
#: subscriber, e.g. ``ros2 topic echo --once``, gets the current state, no history),
#: reliable, and 1000 deep (1 s at 1 kHz) rather than its 10: a reliable writer drops
#: samples a reader has not acknowledged once they leave its history, and a recorder on
#: a loaded machine stalls for tens of milliseconds.  Keep-last never blocks the writer.
#: Not transient-local: with 5 s of history on four topics every recorder that joined
#: got a 20 000-message burst, and fell seconds behind replaying it.
STATE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def load_kernels(node, call) -> None:
    """Make a plant's first kernel calls, ``call()``; log it if that was a compile."""
    t0 = time.perf_counter()
    call()
    took = time.perf_counter() - t0
    if took > COMPILE_NOTICE_S:
        node.get_logger().info(
            f'compiled the kernels in {took:.1f} s (a first start of this kernel version; '
            'cached for the next; python -m swg_actuator.jit_warm compiles them ahead)')


class GearPlant:
    """One gear driven by motor-torque commands: the single-gear layout (module docstring)."""

    #: What the plant does without commands (for logs and /diagnostics).
    safe_state = 'motor torque 0'

    def __init__(self, node, values, runtime):
        self.sim = GearSimulator(values, dt=1.0 / runtime['rate'])
        self.ratings = RatingMonitor(ratings_from_values(self.sim.values))
        self.input_joint = runtime['input_joint']
        output_joint = runtime['output_joint']
        self.configure(runtime)
        self.command = 0.0
        self.state_pub = node.create_publisher(JointState, 'joint_states', STATE_QOS)
        self.gear_pub = node.create_publisher(WrenchStamped, 'gear_torque', STATE_QOS)
        self.motor_pub = node.create_publisher(WrenchStamped, 'motor_torque', STATE_QOS)
        self.defl_pub = node.create_publisher(Vector3Stamped, 'gear_deflection',
                                              STATE_QOS)
        # The torque and deflection topics are for whoever asks (a recorder, a plot), as
        # the robot's motor_states: written only while subscribed (SubscriberCheck).
        every = 0.1 * runtime['rate']
        self._listened = tuple(SubscriberCheck(p, every=every)
                               for p in (self.gear_pub, self.motor_pub, self.defl_pub))
        self.commands = PolledSubscription(node, JointState, 'joint_commands', COMMAND_QOS,
                                           decode=JointStateLayout())

        # Serialized once, stamp and values patched per period (RawMessage).
        def stamped(msg, frame, *setters):
            msg.header.frame_id = frame
            return RawMessage(msg, stamp=lambda m: m.header.stamp, setters=setters)
        self.js_raw = joint_state_message((self.input_joint, output_joint))
        torque_z = (lambda m, v: setattr(m.wrench.torque, 'z', v))
        self.gear_raw = stamped(WrenchStamped(), output_joint, torque_z)
        self.motor_raw = stamped(WrenchStamped(), self.input_joint, torque_z)
        self.defl_raw = stamped(Vector3Stamped(), output_joint,
                                *(lambda m, v, a=a: setattr(m.vector, a, v) for a in 'xyz'))
        # Load the compiled kernels now (first calls take ~0.1–1 s), not in the first
        # periods, which would otherwise all be overruns.
        load_kernels(node, lambda: (
            GearSimulator(self.sim.values, dt=self.sim.dt).step(0.0, 0.0, self.sim.dt),
            self.sim.deflection()))

    def configure(self, runtime) -> None:
        """Take the live runtime values (command bound) and the gear's current ratings."""
        self.max_command = runtime['max_motor_command']
        v = self.sim.values
        self.ratings.configure(ratings_from_values(v), v['gear.ratcheting_fault'])

    def problems(self) -> bool:
        """Return True if the commands show a fault beyond their age (never, one gear)."""
        return False

    def problem_text(self) -> str:
        """Return what :meth:`problems` found, for the diagnostics message."""
        return ''

    def describe(self) -> str:
        """Return the start-up log line's description of the plant."""
        v = self.sim.values
        return f'gear.ratio {self.sim.ratio:g}, backlash {v["gear.backlash"]:.4g} rad'

    def command_value(self, msg):
        """Return the motor torque of ``msg`` (a JointStateView), or None if unusable."""
        names = msg.name
        if names:
            idx = names.index(self.input_joint) if self.input_joint in names else -1
        else:
            idx = 0   # an unnamed single-joint command is taken as the motor's
        if idx < 0 or idx >= len(msg.effort) or not math.isfinite(msg.effort[idx]) \
                or abs(msg.effort[idx]) > self.max_command:
            return None   # never integrated: a NaN would poison the state for good
        return float(msg.effort[idx])

    def accept(self, value) -> None:
        """Hold ``value`` (from :meth:`command_value`) as the motor torque command."""
        self.command = value

    def timeout(self) -> None:
        """No command for too long: motor torque 0 until commands return."""
        self.command = 0.0

    def step(self, dt, load) -> None:
        """Advance one period with the held command (0 while a ratcheting fault holds)."""
        self.sim.step(0.0 if self.ratings.faulted else self.command, load, dt)
        self.ratings.update(self.sim.gear_torque, dt)

    def publish(self, sec, nsec, full=True) -> None:
        """Publish the state (``full``: the torque and deflection topics too)."""
        sim = self.sim
        theta_m, theta_o = sim.motor_angle, sim.output_angle
        tm, tg = sim.applied_motor_torque, sim.gear_torque
        self.state_pub.publish(self.js_raw.pack(sec, nsec, theta_m, theta_o,
                                                sim.motor_velocity, sim.output_velocity,
                                                tm, tg))
        if not full:
            return
        gear, motor, defl = self._listened
        if gear():
            self.gear_pub.publish(self.gear_raw.pack(sec, nsec, tg))
        if motor():
            self.motor_pub.publish(self.motor_raw.pack(sec, nsec, tm))
        if defl():
            _, de, side = sim.deflection()
            self.defl_pub.publish(self.defl_raw.pack(sec, nsec, theta_m / sim.ratio - theta_o,
                                                     de, float(side)))

    def stats(self):
        """Return (substeps, located events, unlocated events) so far."""
        return tuple(self.sim.stats[:3])

    def gear_status(self, values):
        """Return (message, values) of the ``sim_node: gear`` diagnostic."""
        _, de, side = self.sim.deflection()
        msg = SIDES[int(side)]
        if self.ratings.ratings.any:
            msg += '; ' + self.ratings.message()
        return msg, {
            'contact': SIDES[int(side)], 'contact_side': int(side),
            'elastic_deflection_rad': de, 'gear_torque_Nm': self.sim.gear_torque,
            'temperature_C': values['temperature'], 'lubricant': values['lubricant'],
            'gear_temperature_C': self.sim.gear_temperature,
            'loss_power_W': self.sim.loss_power, **self.ratings.counts()}

    def gear_level(self) -> int:
        """Return the ``sim_node: gear`` level: 0 OK, 1 WARN, 2 ERROR (torque ratings)."""
        return self.ratings.level

    def command_counts(self):
        """Return the plant's command diagnostics values."""
        return {'motor_command_Nm': self.command,
                'applied_motor_torque_Nm': self.sim.applied_motor_torque}

    def reset(self) -> None:
        """Return the gear to its initial state; clear the rating counts and a fault."""
        self.sim.reset()
        self.ratings.reset()


class RobotPlant:
    """Every joint of a robot description, each with its drive: the robot layout.

    Parameters
    ----------
    node : rclpy.node.Node
        Owner of the topics.
    spec : RobotSpec
        The robot (from :func:`~swg_actuator.robot.description.load_robot_description`).
    runtime : mapping
        sim_node's runtime values (topics, command bounds).
    """

    #: What the plant does without commands: the drives hold, as real drives do.
    safe_state = 'torque and velocity commands 0, positions held'

    def __init__(self, node, spec, runtime):
        self.spec = spec
        self.sim = RobotSimulator(spec)
        # One vectorized front for all joints' monitors: the real-time path tests the
        # torques as an array and counts only the joints near a rating.
        self.ratings = RatingBank.for_values(self.sim.values)
        hw = spec.hardware
        states_topic = runtime['joint_states_topic'] or hw.get('joint_states_topic',
                                                               '/robot_joint_states')
        commands_topic = runtime['joint_commands_topic'] or hw.get('joint_commands_topic',
                                                                   '/robot_joint_commands')
        self.topics = (states_topic, commands_topic)
        self.router = CommandRouter(spec, {})
        self.configure(runtime)
        self.state_pub = node.create_publisher(JointState, states_topic, STATE_QOS)
        self.motor_pub = node.create_publisher(JointState, runtime['motor_states_topic'],
                                               STATE_QOS)
        # Motor-side states are for whoever asks (a recorder, a plot): written only while
        # somebody subscribes (volatile: no history is owed), rechecked every 0.1 s.
        self._motors_listened = SubscriberCheck(self.motor_pub, every=0.1 * runtime['rate'])
        self.commands = PolledSubscription(node, JointState, commands_topic, COMMAND_QOS,
                                           decode=JointStateLayout())
        self.js_raw = joint_state_message(spec.names)
        self.motor_raw = joint_state_message(spec.names)
        # The messages are filled straight from the simulator's output array, whose
        # column blocks [θ_o, ω_o, T_g] and [θ_m, ω_m, T_m] are contiguous (joint_states'
        # position, velocity, effort arrays in order): no per-value work per period.
        out = self.sim.outputs()
        self._pack_states = self.js_raw.bind(_column_block(out, O_POSITION, O_EFFORT))
        self._pack_motors = self.motor_raw.bind(
            _column_block(out, O_MOTOR_POSITION, O_MOTOR_TORQUE))
        # Compile/load the kernels before the loop starts (see GearPlant).
        warm = RobotSimulator(spec)
        load_kernels(node, lambda: (warm.step(1e-3, RatingBank.for_values(warm.values)),
                                    warm.step(1e-3)))

    def configure(self, runtime) -> None:
        """Take the live runtime values (command bounds)."""
        self.router.bounds.update(position=runtime['max_position_command'],
                                  velocity=runtime['max_velocity_command'],
                                  effort=runtime['max_effort_command'])
        for monitor, v in zip(self.ratings.monitors, self.sim.values):
            monitor.configure(ratings_from_values(v), v['gear.ratcheting_fault'])
        self.ratings.refresh()

    def problems(self) -> bool:
        """Return True once commands named joints the robot does not have."""
        return bool(self.router.counts['unknown_joints'])

    def problem_text(self) -> str:
        """Return the unknown joint names seen, for the diagnostics message."""
        names = self.router.unknown_names
        return '; unknown joints: ' + ', '.join(names) if names else ''

    def describe(self) -> str:
        """Return the start-up log line's description of the plant."""
        return (f'robot {self.spec.name} from {self.spec.source}: {len(self.spec.joints)} '
                f'joints, states on {self.topics[0]}, commands on {self.topics[1]}')

    def command_value(self, msg):
        """Return the usable (joint, interface, value) triples of ``msg``, or None if none."""
        triples = self.router.route(msg)
        return triples or None

    def accept(self, triples) -> None:
        """Hold the commanded values (ignored while a ratcheting fault holds)."""
        if self.ratings.faulted:
            return
        for j, interface, value in triples:
            self.sim.set_command(j, interface, value)

    def timeout(self) -> None:
        """No command for too long: torque and velocity commands 0, positions held."""
        self.sim.U[:, 1:] = 0.0

    def step(self, dt, load) -> None:
        """Advance every joint one period.

        ``load`` (the single-gear load topic) is not applied: per-joint loads come with
        the rigid-body coupling of the output sides.
        """
        if self.ratings.faulted:
            self.timeout()
        self.sim.step(dt, self.ratings)

    def gear_level(self) -> int:
        """Return the ``sim_node: gear`` level: the worst joint's torque-rating level."""
        return self.ratings.level

    def publish(self, sec, nsec, full=True) -> None:
        """Publish the joints' states, and the motors' while they have subscribers."""
        self.sim.outputs(reuse=True)
        self.state_pub.publish(self._pack_states(sec, nsec))
        if self._motors_listened():
            self.motor_pub.publish(self._pack_motors(sec, nsec))

    def stats(self):
        """Return (substeps, located events, unlocated events) so far, all joints."""
        return tuple(self.sim.stats.sum(axis=0)[:3])

    def gear_status(self, values):
        """Return (message, values) of the ``sim_node: gear`` diagnostic, per joint."""
        out = self.sim.snapshot()      # the executor thread: not the loop's array
        per = {}
        temps = self.sim.gear_temperatures()
        self.ratings.sync()
        monitors = self.ratings.monitors
        worst = ''
        for j, name in enumerate(self.spec.names):
            per[f'{name}.gear_torque_Nm'] = float(out[j, O_EFFORT])
            per[f'{name}.position_rad'] = float(out[j, O_POSITION])
            per[f'{name}.gear_temperature_C'] = float(temps[j])
            counts = monitors[j].counts()
            for key in ('torque_rating_level', 'peak_gear_torque_Nm', 'periods_above_rated',
                        'repeated_peak_exceedances', 'momentary_peak_events',
                        'ratcheting_events', 'ratcheting_fault'):
                per[f'{name}.{key}'] = counts[key]
            if monitors[j].level and not worst:
                worst = f'; {name}: {monitors[j].message()}'
        return f'{len(self.spec.joints)} joints{worst}', per

    def command_counts(self):
        """Return the router's counts and the unknown joint names seen."""
        values = dict(self.router.counts)
        if self.router.unknown_names:
            values['unknown_joint_names'] = ', '.join(self.router.unknown_names)
        return values

    def reset(self) -> None:
        """Return every joint to its initial state, drives holding position; clear ratings."""
        self.sim.reset()
        self.ratings.reset()


def _column_block(out, first, last):
    """Return columns ``first..last`` of the Fortran-ordered ``out`` as one flat view."""
    block = out.T[first:last + 1].reshape(-1)
    if not np.shares_memory(block, out):
        raise ValueError('the output array is not column-major: its columns are not a view')
    return block
