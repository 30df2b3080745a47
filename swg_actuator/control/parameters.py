"""Schemas of the controller law and the setpoint generator (one source of truth).

The controller defaults are tuned for the article's nominal gear with
motor-side feedback: a velocity PI loop of about 10 Hz bandwidth on the total
output-referred inertia J_i + J_o ≈ 1.69 kg·m² (K_v = J·ω_v), a position
loop of K_p = 20 1/s with velocity feed-forward, well below the 33 Hz mesh
resonance.
"""

from typing import Any, Dict, Mapping, Optional

import numpy as np

from swg_actuator.control import law
from swg_actuator.control.signals import signal_vector, WAVEFORMS
from swg_actuator.schema import ParamSpec, Schema

__all__ = ['CONTROLLER_SCHEMA', 'SETPOINT_SCHEMA', 'CONTROLLER_PRESETS', 'GEAR_FACTS',
           'controller_for_gear', 'gains_vector', 'setpoint_vector']

CONTROLLER_SCHEMA = Schema('controller_node', (
    ParamSpec('position.kp', 20.0, '1/s', 'Position-loop gain: velocity command per rad of '
              'position error', symbol='K_p', minimum=0.0, maximum=1.0e4),
    ParamSpec('position.kd', 0.0, '1', 'Position-loop derivative gain', symbol='K_d',
              minimum=0.0, maximum=100.0),
    ParamSpec('position.derivative_time_constant', 0.002, 's',
              'First-order filter time constant of the position-error derivative',
              symbol='τ_d', minimum=0.0, maximum=1.0),
    ParamSpec('position.velocity_feedforward', 1.0, '1',
              'Share of the setpoint rate fed forward to the velocity loop', symbol='k_ff',
              minimum=0.0, maximum=2.0),
    ParamSpec('velocity.kp', 100.0, 'N·m·s/rad',
              'Velocity-loop proportional gain (output torque per rad/s at the output)',
              symbol='K_v', minimum=0.0, maximum=1.0e6),
    ParamSpec('velocity.ki', 1500.0, 'N·m/rad',
              'Velocity-loop integral gain (output torque per rad of integrated velocity '
              'error)', symbol='K_i', minimum=0.0, maximum=1.0e8),
    ParamSpec('torque_limit', 7.0, 'N·m', 'Motor torque command limit', symbol='T_max',
              minimum=0.0, maximum=1.0e4, exclusive_min=True),
    ParamSpec('gear_ratio', 80.0, '1',
              'Gear ratio i the controller assumes (converts output torque to motor torque '
              'and motor angle to output angle)', symbol='i', minimum=-1000.0, maximum=1000.0,
              nonzero_magnitude_min=1.0),
    ParamSpec('feedback', 'motor', '',
              'Position/velocity feedback: motor encoder (θ_m/i) or output encoder (θ_o)',
              choices=('motor', 'output')),
    ParamSpec('rate', 1000.0, 'Hz', 'Controller update rate', minimum=10.0, maximum=5000.0),
))

SETPOINT_SCHEMA = Schema('setpoint_node', (
    ParamSpec('waveform', 'sine', '', 'Setpoint waveform', choices=WAVEFORMS),
    ParamSpec('amplitude', 0.05, 'rad', 'Waveform amplitude at the output', symbol='A',
              minimum=-10.0, maximum=10.0),
    ParamSpec('frequency', 1.0, 'Hz', 'Sine/square frequency; chirp start frequency',
              symbol='f', minimum=0.0, maximum=1000.0, exclusive_min=True),
    ParamSpec('offset', 0.0, 'rad', 'Constant added to the waveform', minimum=-1000.0,
              maximum=1000.0),
    ParamSpec('start_delay', 0.2, 's', 'Time before the waveform starts (offset until then)',
              minimum=0.0, maximum=1.0e6),
    ParamSpec('chirp_end_frequency', 20.0, 'Hz', 'Chirp end frequency', minimum=0.0,
              maximum=1000.0, exclusive_min=True),
    ParamSpec('chirp_duration', 10.0, 's', 'Chirp sweep duration', minimum=0.0,
              maximum=1.0e6, exclusive_min=True),
    ParamSpec('rate', 1000.0, 'Hz', 'Setpoint publish rate', minimum=1.0, maximum=5000.0),
))


#: Controller settings matching each gear preset: only the gains that differ from the
#: defaults.  The gear's facts (ratio, torque limit) are never repeated here:
#: :func:`controller_for_gear` takes them from the gear values.
#: ``article_literal``: the output-referred motor inertia is 2.2e-4 kg·m², 6400× lighter
#: than the nominal reading, so motor-side feedback with the nominal gains would drive a
#: velocity loop of Kv/J_i ≈ 4.5e5 rad/s through a 1 kHz controller (it chatters at the
#: torque limit).  Output feedback with K_v = J·ω_v for J = J_i + J_o ≈ 0.284 kg·m² and
#: ω_v ≈ 60 rad/s tracks a 0.05 rad, 1 Hz sine within 5.3e-4 rad (batch run).
CONTROLLER_PRESETS = {
    'article_nominal': {},
    'article_literal': {'feedback': 'output', 'velocity.kp': 17.0, 'velocity.ki': 300.0,
                        'position.kp': 20.0},
    'catalog_piecewise': {},
}


#: Controller parameter -> the gear parameter it must equal (the controller's copy of a
#: fact the gear owns).
GEAR_FACTS = {'gear_ratio': 'gear.ratio', 'torque_limit': 'motor.torque_limit'}


def controller_for_gear(gear: Mapping[str, Any], overrides: Optional[Mapping[str, Any]] = None
                        ) -> Dict[str, Any]:
    """Return a gear's controller parameters: its ratio and torque limit, then overrides.

    ``gear_ratio`` = ``gear.ratio`` (i) and ``torque_limit`` = ``motor.torque_limit``
    (T_max, N·m) come from the gear values (:data:`GEAR_FACTS`); ``overrides`` (for
    example ``CONTROLLER_PRESETS[name]``, or a scenario's controller settings) are
    applied after them, so an explicit ``gear_ratio`` still wins (a controller that
    assumes a wrong ratio on purpose).

    Parameters
    ----------
    gear : mapping
        Gear parameters holding ``gear.ratio`` and ``motor.torque_limit`` (a preset or a
        validated set).
    overrides : mapping, optional
        Controller parameters to set on top.

    Returns
    -------
    dict
        Every controller parameter, validated by :data:`CONTROLLER_SCHEMA`.

    Examples
    --------
    >>> c = controller_for_gear({'gear.ratio': 100.0, 'motor.torque_limit': 3.5},
    ...                         {'feedback': 'output'})
    >>> c['gear_ratio'], c['torque_limit'], c['feedback']
    (100.0, 3.5, 'output')
    """
    values = {name: gear[fact] for name, fact in GEAR_FACTS.items()}
    values.update(overrides or {})
    return CONTROLLER_SCHEMA.validate(values)


def gains_vector(values: Mapping[str, Any]) -> np.ndarray:
    """Pack validated controller parameters for :func:`law.controller_update`."""
    g = np.zeros(law.N_GAINS)
    g[law.G_KP] = values['position.kp']
    g[law.G_KD] = values['position.kd']
    g[law.G_TAU_D] = values['position.derivative_time_constant']
    g[law.G_FF] = values['position.velocity_feedforward']
    g[law.G_KV] = values['velocity.kp']
    g[law.G_KI] = values['velocity.ki']
    g[law.G_TLIM] = values['torque_limit']
    g[law.G_RATIO] = values['gear_ratio']
    g[law.G_MOTOR_FEEDBACK] = 1.0 if values['feedback'] == 'motor' else 0.0
    return g


def setpoint_vector(values: Mapping[str, Any]) -> np.ndarray:
    """Pack validated setpoint parameters for :func:`signals.signal_value`."""
    return signal_vector(values['waveform'], values['amplitude'], values['frequency'],
                         values['offset'], values['start_delay'],
                         values['chirp_end_frequency'], values['chirp_duration'])
