"""Schemas of the nodes' runtime parameters (rates, clock mode, timeouts, joint names).

The physics (:data:`~swg_actuator.model.parameters.GEAR_SCHEMA`), the control law and
the setpoint (:mod:`swg_actuator.control.parameters`) have their own schemas; these
are the knobs of the ROS wiring around them.  No ROS import, so the README table
can be generated from them like the others.
"""

import dataclasses

from swg_actuator.control.parameters import SETPOINT_SCHEMA
from swg_actuator.schema import ParamSpec, Schema

__all__ = ['SIM_NODE_SCHEMA', 'CONTROLLER_NODE_SCHEMA', 'CONTROLLER_SETPOINT_SCHEMA',
           'SETPOINT_NODE_SCHEMA', 'CLOCK_MODES', 'prefixed']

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
              'manager uses); 0 = normal scheduling; if not permitted the node warns and '
              'runs with normal scheduling', minimum=0, maximum=99, read_only=True),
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
    ParamSpec('diagnostics_rate', 2.0, 'Hz',
              'Rate of /diagnostics (plus one message at every level change)',
              minimum=0.1, maximum=100.0),
) + _LOOP_THREAD + _JOINT_NAMES)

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


#: controller_node's own copy of the setpoint parameters, for ``setpoint_source: internal``.
CONTROLLER_SETPOINT_SCHEMA = prefixed(SETPOINT_SCHEMA, 'setpoint', exclude=('rate',))
