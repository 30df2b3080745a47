"""Schemas of the nodes' runtime parameters (rates, clock mode, timeouts, joint names).

The physics (:data:`~swg_actuator.model.parameters.GEAR_SCHEMA`), the control law and
the setpoint (:mod:`swg_actuator.control.parameters`) have their own schemas; these
are the knobs of the ROS wiring around them.  No ROS import, so the README table
can be generated from them like the others.
"""

import dataclasses
import math
from typing import Any, Mapping

from swg_actuator.control.drive import DRIVE_SCHEMA
from swg_actuator.control.parameters import SETPOINT_SCHEMA
from swg_actuator.model.parameters import GEAR_SCHEMA
from swg_actuator.schema import ParameterError, ParamSpec, Schema

__all__ = ['SIM_NODE_SCHEMA', 'CONTROLLER_NODE_SCHEMA', 'CONTROLLER_SETPOINT_SCHEMA',
           'SETPOINT_NODE_SCHEMA', 'CLOCK_MODES', 'prefixed', 'joint_schemas',
           'SIM_RUNTIME_SCHEMA', 'check_sim_runtime', 'check_controller_runtime']

#: ``wall``: integrate on the node clock (system time, or /clock with use_sim_time).
#: ``sim``: sim_node owns the time and publishes /clock itself.
CLOCK_MODES = ('wall', 'sim')

_JOINT_NAMES = (
    ParamSpec('input_joint', 'input_joint', '',
              'JointState name of the motor shaft (θ_m, ω_m, T_m)', read_only=True),
    ParamSpec('output_joint', 'output_joint', '',
              'JointState name of the gear output (θ_o, ω_o, T_g)', read_only=True),
)

#: Shared by the two nodes that run a 1 kHz loop thread.
_LOOP_THREAD = (
    ParamSpec('thread_priority', 50, '1',
              'SCHED_FIFO priority of the loop thread (as ros2_control\'s controller '
              'manager uses); the Fast DDS event thread, which takes its writers\' locks, '
              'gets one less; 0 = normal scheduling; if not permitted the node warns and '
              'runs with normal scheduling', minimum=0, maximum=99, read_only=True),
)

#: sim_node's robot mode (a URDF with a ``<ros2_control>`` tag) and its topics.
_ROBOT = (
    ParamSpec('robot_description', '', '',
              'Robot description: URDF (or xacro) XML text, or a path to a .urdf/.xacro '
              'file; every joint of its <ros2_control> tag is simulated as a strain-wave '
              'actuator with a servo drive; empty = one gear in the single-gear layout',
              read_only=True),
    ParamSpec('joint_states_topic', '', '',
              'Robot mode: topic of the joints\' sensor_msgs/JointState (θ_o, ω_o, T_g by URDF '
              'name); empty = the URDF\'s TopicBasedSystem joint_states_topic (plugin default '
              '/robot_joint_states)', read_only=True),
    ParamSpec('joint_commands_topic', '', '',
              'Robot mode: topic of the joint commands (sensor_msgs/JointState by name); '
              'empty = the URDF\'s TopicBasedSystem joint_commands_topic (plugin default '
              '/robot_joint_commands)', read_only=True),
    ParamSpec('motor_states_topic', 'motor_states', '',
              'Robot mode: topic of the motor side (θ_m, ω_m, applied T_m by joint name)',
              read_only=True),
    ParamSpec('command_every', 1, '1',
              'Robot mode, lockstep: wait for a command after every N-th state (a '
              'controller_manager running at 1/N of rate)', minimum=1, maximum=1000,
              read_only=True),
    ParamSpec('max_position_command', 1000.0, 'rad',
              'Robot mode: position commands with a larger magnitude are rejected and counted',
              minimum=0.0, maximum=1.0e6, exclusive_min=True),
    ParamSpec('max_velocity_command', 1.0e4, 'rad/s',
              'Robot mode: velocity commands with a larger magnitude are rejected and counted',
              minimum=0.0, maximum=1.0e7, exclusive_min=True),
    ParamSpec('max_effort_command', 1.0e5, 'N·m',
              'Robot mode: joint torque commands with a larger magnitude are rejected and '
              'counted (smaller ones are saturated at the motor\'s limit)', minimum=0.0,
              maximum=1.0e9, exclusive_min=True),
)

SIM_NODE_SCHEMA = Schema('sim_node runtime', (
    ParamSpec('rate', 1000.0, 'Hz',
              'Integration and publish rate; one gear step of 1/rate per period',
              minimum=100.0, maximum=5000.0, read_only=True),
    ParamSpec('clock_mode', 'wall', '',
              'wall: run in real time on the node clock; sim: sim_node owns the time and '
              'publishes /clock (run the other nodes with use_sim_time:=true)',
              choices=CLOCK_MODES, read_only=True),
    ParamSpec('lockstep', False, '',
              'With clock_mode sim: take step k+1 only after the command stamped with '
              'state k has arrived (deterministic closed loop whatever the load)',
              read_only=True),
    ParamSpec('time_scale', 1.0, '1',
              'With clock_mode sim: simulated seconds per wall second; 0 = as fast as '
              'the loop allows (lockstep only)', minimum=0.0, maximum=100.0),
    ParamSpec('command_timeout', 0.1, 's',
              'Age (steady clock) after which the last motor command is dropped: torque 0, '
              'diagnostics WARN; in lockstep the last state is re-sent instead',
              minimum=0.001, maximum=60.0),
    ParamSpec('max_motor_command', 1000.0, 'N·m',
              'Commands with |T_m| above this are rejected as absurd and counted (commands '
              'up to it are saturated at motor.torque_limit)', minimum=0.0, maximum=1.0e6,
              exclusive_min=True),
    ParamSpec('max_load_torque', 1.0e5, 'N·m',
              'Load torques with |T_l| above this are rejected and counted',
              minimum=0.0, maximum=1.0e9, exclusive_min=True),
    ParamSpec('max_catch_up', 0.1, 's',
              'Largest backlog integrated after a stall; beyond it the loop re-synchronises '
              'to the clock and counts a slip instead of racing', minimum=0.001, maximum=10.0),
    ParamSpec('publish_lead', 3.0e-4, 's',
              'Real time: wake this long before each deadline to take the commands and '
              'integrate, then publish the state at the deadline itself, so that its '
              'publish time does not vary with the integration time; commands arriving '
              'within the last publish_lead of a period apply from the next period on '
              '(0: wake at the deadline, integrate, then publish); below 1/rate',
              minimum=0.0, maximum=5.0e-3),
    ParamSpec('diagnostics_rate', 2.0, 'Hz',
              'Rate of /diagnostics (plus one message at every level change)',
              minimum=0.1, maximum=100.0),
) + _LOOP_THREAD + _JOINT_NAMES + _ROBOT)

#: SIM_NODE_SCHEMA less robot_description, which sim_node declares first (it picks the
#: layout, and with it the physics parameters to declare).
SIM_RUNTIME_SCHEMA = Schema('sim_node runtime', tuple(
    s for s in SIM_NODE_SCHEMA if s.name != 'robot_description'))

#: Every setpoint setpoint_node can publish lies within ±(|offset| + |amplitude|) and
#: moves at most 2π·A·f: the controller's default bounds, so they bind only on foreign
#: or garbage setpoints until a user narrows them to the axis' range.
_SETPOINT_REACH = SETPOINT_SCHEMA['offset'].maximum + SETPOINT_SCHEMA['amplitude'].maximum
_SETPOINT_SPEED = 100.0 * math.ceil(2.0 * math.pi * SETPOINT_SCHEMA['amplitude'].maximum
                                    * SETPOINT_SCHEMA['frequency'].maximum / 100.0)


def check_sim_runtime(values: Mapping[str, Any]) -> None:
    """Raise ParameterError for sim_node runtime values that cannot go together."""
    if values['lockstep'] and values['clock_mode'] != 'sim':
        raise ParameterError('lockstep = True refused: needs clock_mode sim '
                             '(sim_node must own the clock to wait for commands)')
    if values['publish_lead'] * values['rate'] >= 1.0:
        raise ParameterError(f'publish_lead = {values["publish_lead"]!r} refused: must be '
                             f'shorter than the period 1/rate = {1.0 / values["rate"]:g} s')
    if values['time_scale'] == 0.0 and not values['lockstep']:
        raise ParameterError('time_scale = 0.0 refused: "as fast as possible" needs '
                             'lockstep (else nothing paces the loop)')


def check_controller_runtime(changes: Mapping[str, Any], values: Mapping[str, Any]) -> None:
    """Raise ParameterError unless setpoint_min < setpoint_max after ``changes``."""
    merged = dict(values, **changes)
    if not merged['setpoint_min'] < merged['setpoint_max']:
        name = 'setpoint_min' if 'setpoint_min' in changes else 'setpoint_max'
        raise ParameterError(f'{name} = {merged[name]!r} refused: need setpoint_min < '
                             f'setpoint_max (now {merged["setpoint_min"]!r} and '
                             f'{merged["setpoint_max"]!r} rad)')


CONTROLLER_NODE_SCHEMA = Schema('controller_node runtime', (
    ParamSpec('trigger', 'joint_states', '',
              'joint_states: one update per received state (dt = 1/rate); timer: update at '
              'rate on the node clock with the latest state',
              choices=('joint_states', 'timer'), read_only=True),
    ParamSpec('setpoint_source', 'topic', '',
              'topic: latest message on setpoint; internal: evaluate the setpoint.* '
              'parameters at the answered state\'s time since the first state '
              '(bit-identical lockstep runs)', choices=('topic', 'internal'),
              read_only=True),
    ParamSpec('state_timeout', 0.1, 's',
              'Age (steady clock) of joint_states after which the timer trigger stops '
              'commanding and diagnostics WARN', minimum=0.001, maximum=60.0),
    ParamSpec('diagnostics_rate', 2.0, 'Hz', 'Rate of /diagnostics',
              minimum=0.1, maximum=100.0),
    ParamSpec('setpoint_min', -_SETPOINT_REACH, 'rad',
              'Lowest output-position setpoint θ_ref; one below is clamped to it (velocity '
              'feed-forward 0) and counted; default: the lowest setpoint_node can produce',
              minimum=-1.0e6, maximum=1.0e6),
    ParamSpec('setpoint_max', _SETPOINT_REACH, 'rad',
              'Highest output-position setpoint θ_ref (above setpoint_min); one above is '
              'clamped to it and counted', minimum=-1.0e6, maximum=1.0e6),
    ParamSpec('setpoint_max_velocity', _SETPOINT_SPEED, 'rad/s',
              'Bound of the velocity feed-forward |ω_ref|; larger values are clamped and '
              'counted; default: the fastest sine setpoint_node can produce',
              minimum=0.0, maximum=1.0e7, exclusive_min=True),
) + _LOOP_THREAD + _JOINT_NAMES)

SETPOINT_NODE_SCHEMA = Schema('setpoint_node runtime', (
    ParamSpec('output_joint', 'output_joint', '',
              'JointState name of the gear output the setpoint is for', read_only=True),
))


def prefixed(schema: Schema, prefix: str, exclude=()) -> Schema:
    """Return ``schema`` with every name prefixed by ``prefix + '.'``.

    Examples
    --------
    >>> s = prefixed(SETPOINT_SCHEMA, 'setpoint', exclude=('rate',))
    >>> s.names()[:2]
    ('setpoint.waveform', 'setpoint.amplitude')
    """
    specs = tuple(dataclasses.replace(s, name=f'{prefix}.{s.name}')
                  for s in schema if s.name not in exclude)
    return Schema(f'{schema.title} ({prefix}.*)', specs)


def joint_schemas(joint: str, values: Mapping[str, Any]) -> Schema:
    """Return one robot joint's gear and drive parameters, ``<joint>.gear.stiffness`` etc.

    The defaults are the joint's own values (from its preset and URDF ``<param>``s),
    so ``ros2 param get /sim_node joint_1.gear.stiffness`` shows what is simulated.

    Examples
    --------
    >>> s = joint_schemas('elbow', {'gear.stiffness': 2.5e4})
    >>> s['elbow.gear.stiffness'].default, s['elbow.gear.backlash'].name
    (25000.0, 'elbow.gear.backlash')
    """
    specs = tuple(dataclasses.replace(s, name=f'{joint}.{s.name}',
                                      default=values.get(s.name, s.default))
                  for schema in (GEAR_SCHEMA, DRIVE_SCHEMA) for s in schema)
    return Schema(f'joint {joint}', specs)


#: controller_node's own copy of the setpoint parameters, for ``setpoint_source: internal``.
CONTROLLER_SETPOINT_SCHEMA = prefixed(SETPOINT_SCHEMA, 'setpoint', exclude=('rate',))


# -- analyzer_node ------------------------------------------------------------------------
def _analyzer_schema() -> Schema:
    from swg_actuator.analysis.online import DEFAULT_WINDOW_PERIODS
    from swg_actuator.bag.recording import DEFAULT_RECORDED_TOPICS
    return Schema('analyzer_node', (
        ParamSpec('record', True, '', 'Record the topics to an MCAP bag (rosbag2 layout)',
                  read_only=True),
        ParamSpec('bag_path', '', '',
                  "Bag directory; '' = ./swg_bags/rosbag2_<timestamp>", read_only=True),
        ParamSpec('max_bag_duration', 600.0, 's',
                  'Start a new storage file of the bag after this much recorded time '
                  "(rosbag2's --max-bag-duration); 0 = one file.  An open MCAP file keeps "
                  'its chunk index in memory until it is finished (≈ 9 MiB/h), so this '
                  "bounds the recorder's memory", minimum=0.0, maximum=86400.0,
                  read_only=True),
        ParamSpec('max_bag_size', 0, 'B',
                  "Start a new storage file once the open one holds this many bytes "
                  "(rosbag2's --max-bag-size); 0 = no size limit", minimum=0,
                  maximum=2**40, read_only=True),
        ParamSpec('topics', DEFAULT_RECORDED_TOPICS, '',
                  'Topics to record; relative names resolve in the node namespace; the '
                  "loop's own topics are typed up front, others from the graph",
                  read_only=True),
        ParamSpec('excitation_frequency', 0.0, 'Hz',
                  'Excitation frequency f; 0 = take frequency from setpoint_node when its '
                  'waveform is sine, else estimate it from the setpoint',
                  minimum=0.0, maximum=500.0),
        ParamSpec('window_periods', DEFAULT_WINDOW_PERIODS, '1',
                  'Online analysis window in excitation periods', minimum=1.0, maximum=100.0),
        ParamSpec('publish_rate', 2.0, 'Hz',
                  'Rate (steady clock) of analysis/phase_lag and /diagnostics',
                  minimum=0.1, maximum=50.0),
        ParamSpec('ratio', 0.0, '1',
                  'Gear ratio i for the across-gear lag θ_m/i vs θ_o; 0 = read gear.ratio '
                  'from sim_node (its one owner; only at start-up)', symbol='i',
                  minimum=-1000.0, maximum=1000.0),
    ) + _JOINT_NAMES)


#: analyzer_node's parameters (recorder and online analysis).
ANALYZER_NODE_SCHEMA = _analyzer_schema()
__all__ += ['ANALYZER_NODE_SCHEMA']
