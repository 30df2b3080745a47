"""The gear's physical parameters: schema, presets, and the packed solver vector.

Conventions (output-referred two-inertia model of the article)::

    J_i θ̈_i = T_i − T_g − f_i θ̇_i − c_i θ_i − T_fric,i(θ̇_i)
    J_o θ̈_o = T_g − T_l − f_o θ̇_o − c_o θ_o − T_fric,o(θ̇_o)

The motor-side quantities a user reads off a data sheet are the parameters
(``motor.*``, at the motor shaft); the solver works with their output-referred
equivalents, reflected by energy and power conservation with the signed ratio
``i = θ_m/θ_o``::

    θ_i = θ_m / i     J_i = J_m·i²     f_i = f_m·i²     c_i = c_m·i²
    T_i = T_m·i       T_c,i = T_c,m·|i|

Interpretation of the article's nominal numbers (see README): the article
writes J_i = J_m/i² and T_i = T_m/i, both inverted.  Its listed
``J_i = 2.2e-4 kg·m²`` and ``f_i = 0.01 N·m·s/rad`` are read as *motor-side*
values J_m and f_m (2.2 kg·cm² is a 400–750 W servo rotor plus wave
generator), giving J_i = 1.408 kg·m² at the output and a locked-rotor mesh
resonance near 33 Hz.  The preset ``article_literal`` takes the listed
J_i and f_i as output-referred instead (mesh mode at 6.7e3 rad/s).
"""

import math
from typing import Any, Dict, Mapping

import numpy as np

from swg_actuator.model import dynamics as dyn
from swg_actuator.model.lubricant import (
    calibrated_damping_share, damping_multiplier, GREASES)
from swg_actuator.schema import ParamSpec, Schema

__all__ = ['GEAR_SCHEMA', 'PRESETS', 'ARCMIN', 'preset', 'to_vector',
           'output_referred', 'natural_frequency']

ARCMIN = math.pi / (180.0 * 60.0)

#: Lubricant share of damping, calibrated on the article's Grease A case.
_DAMPING_SHARE = float(f'{calibrated_damping_share():.4g}')

GEAR_SCHEMA = Schema('sim_node gear physics', (
    ParamSpec('gear.ratio', 80.0, '1',
              'Signed reduction ratio i = θ_m/θ_o; negative when the output turns against '
              'the motor (circular spline fixed: i = −Z_FS/(Z_CS − Z_FS))',
              symbol='i', minimum=-1000.0, maximum=1000.0, nonzero_magnitude_min=1.0),
    ParamSpec('gear.stiffness', 1.0e4, 'N·m/rad',
              'Torsional mesh stiffness; with the piecewise model, the stiffness K3 above T2',
              symbol='K', minimum=0.0, maximum=1.0e9, exclusive_min=True),
    ParamSpec('gear.stiffness_model', 'linear', '',
              'Elastic law: linear (K) or piecewise (catalog K1/K2/K3 with limit torques '
              'T1/T2)', choices=('linear', 'piecewise')),
    ParamSpec('gear.stiffness_k1', 6.0e3, 'N·m/rad',
              'Piecewise model: stiffness for |T_g| ≤ T1', symbol='K1',
              minimum=0.0, maximum=1.0e9, exclusive_min=True),
    ParamSpec('gear.stiffness_k2', 8.0e3, 'N·m/rad',
              'Piecewise model: stiffness for T1 < |T_g| ≤ T2', symbol='K2',
              minimum=0.0, maximum=1.0e9, exclusive_min=True),
    ParamSpec('gear.limit_torque_t1', 30.0, 'N·m',
              'Piecewise model: first limit torque', symbol='T1',
              minimum=0.0, maximum=1.0e6, exclusive_min=True),
    ParamSpec('gear.limit_torque_t2', 100.0, 'N·m',
              'Piecewise model: second limit torque (must exceed T1)', symbol='T2',
              minimum=0.0, maximum=1.0e6, exclusive_min=True),
    ParamSpec('gear.mesh_damping', 5.0, 'N·m·s/rad',
              'Viscous damping of the mesh deflection at the reference temperature '
              '(not in the article; 5 gives a mesh damping ratio of about 0.05)',
              symbol='C', minimum=0.0, maximum=1.0e6),
    ParamSpec('gear.backlash', 8.0 * ARCMIN, 'rad',
              'Total backlash 2β (dead zone of half-width β); 8 arcmin in the article',
              symbol='2β', minimum=0.0, maximum=0.1),
    ParamSpec('gear.hysteresis_torque', 0.0, 'N·m',
              'Dahl hysteresis: half-height of the torque–deflection loop (0 = off)',
              symbol='T_h', minimum=0.0, maximum=1.0e5),
    ParamSpec('gear.hysteresis_stiffness', 1.0e5, 'N·m/rad',
              'Dahl hysteresis: initial slope σ of the hysteresis torque',
              symbol='σ', minimum=0.0, maximum=1.0e9, exclusive_min=True),
    ParamSpec('gear.stiffness_ripple', 0.0, '1',
              'Relative mesh-stiffness variation with the wave-generator angle, two cycles '
              'per wave-generator turn: K·(1 + r·cos 2θ_m)', symbol='r',
              minimum=0.0, maximum=0.9),
    ParamSpec('gear.transmission_error', 0.0, 'rad',
              'Amplitude of the kinematic transmission error at two cycles per '
              'wave-generator turn (output-referred)', symbol='e_TE',
              minimum=0.0, maximum=0.01),
    ParamSpec('gear.transmission_error_phase', 0.0, 'rad',
              'Phase of the kinematic transmission error', minimum=-math.pi,
              maximum=math.pi),
    ParamSpec('motor.inertia', 2.2e-4, 'kg·m²',
              'Motor rotor plus wave-generator inertia at the motor shaft (output-referred '
              'J_i = J_m·i²)', symbol='J_m', minimum=0.0, maximum=100.0, exclusive_min=True),
    ParamSpec('motor.viscous_friction', 0.01, 'N·m·s/rad',
              'Viscous friction at the motor shaft at the reference temperature '
              '(output-referred f_i = f_m·i²)', symbol='f_m', minimum=0.0, maximum=1.0e3),
    ParamSpec('motor.coulomb_friction', 0.0, 'N·m',
              'Coulomb friction at the motor shaft', symbol='T_c,m',
              minimum=0.0, maximum=1.0e3),
    ParamSpec('motor.linear_drag', 0.0, 'N·m/rad',
              'Angle-proportional drag at the motor shaft (article c_i, reflected with i²)',
              symbol='c_m', minimum=0.0, maximum=1.0e6),
    ParamSpec('motor.torque_limit', 7.0, 'N·m',
              'Peak motor torque; commands beyond it are saturated', symbol='T_max',
              minimum=0.0, maximum=1.0e4, exclusive_min=True),
    ParamSpec('output.inertia', 0.284, 'kg·m²',
              'Load inertia at the output shaft', symbol='J_o',
              minimum=0.0, maximum=1.0e5, exclusive_min=True),
    ParamSpec('output.viscous_friction', 0.01, 'N·m·s/rad',
              'Viscous friction at the output at the reference temperature',
              symbol='f_o', minimum=0.0, maximum=1.0e6),
    ParamSpec('output.coulomb_friction', 0.0, 'N·m',
              'Coulomb friction at the output', symbol='T_c,o', minimum=0.0, maximum=1.0e5),
    ParamSpec('output.linear_drag', 0.0, 'N·m/rad',
              'Angle-proportional drag at the output (article c_o)', symbol='c_o',
              minimum=0.0, maximum=1.0e7),
    ParamSpec('friction.static_ratio', 1.0, '1',
              'Stribeck: breakaway over Coulomb torque T_s/T_c (1 = no Stribeck effect)',
              minimum=1.0, maximum=10.0),
    ParamSpec('friction.stribeck_velocity', 0.05, 'rad/s',
              'Stribeck velocity, at each shaft (motor side at the motor)',
              symbol='ω_st', minimum=0.0, maximum=1.0e3, exclusive_min=True),
    ParamSpec('friction.stick_velocity', 0.01, 'rad/s',
              'Coulomb regularisation: friction is T_c·tanh(ω/ω_s); below ω_s a shaft '
              'under a torque smaller than T_c creeps instead of sticking exactly',
              symbol='ω_s', minimum=0.0, maximum=10.0, exclusive_min=True),
    ParamSpec('temperature', 20.0, '°C',
              'Gear and lubricant temperature', symbol='T', minimum=-60.0, maximum=150.0),
    ParamSpec('lubricant', 'grease_a', '',
              'Grease in the gear (sets how damping varies with temperature); none keeps the '
              'damping at its nominal value', choices=('none',) + tuple(GREASES)),
    ParamSpec('damping.lubricant_share', _DAMPING_SHARE, '1',
              'Share of the nominal damping that comes from shearing the lubricant '
              '(calibrated on the article\'s Grease A at −40 °C)', symbol='w',
              minimum=0.0, maximum=1.0),
    ParamSpec('damping.reference_temperature', 20.0, '°C',
              'Temperature at which the nominal damping values hold',
              symbol='T_ref', minimum=-60.0, maximum=150.0),
))

#: Named parameter sets (only the entries that differ from the schema defaults).
PRESETS: Dict[str, Dict[str, Any]] = {
    'article_nominal': {},
    'article_literal': {
        # The article's J_i and f_i taken as already output-referred.
        'motor.inertia': 2.2e-4 / 80.0 ** 2,
        'motor.viscous_friction': 0.01 / 80.0 ** 2,
    },
    'catalog_piecewise': {
        'gear.stiffness_model': 'piecewise',
        'motor.coulomb_friction': 0.05,
        'output.coulomb_friction': 2.0,
        'friction.static_ratio': 1.5,
        'gear.hysteresis_torque': 5.0,
        'gear.stiffness_ripple': 0.1,
        'gear.transmission_error': 1.0 * ARCMIN,
    },
}


def preset(name: str, **overrides: Any) -> Dict[str, Any]:
    """Return the full, validated parameter set of preset ``name``.

    ``overrides`` use underscores for dots (``gear__backlash=0``) or pass a
    dict via ``preset(name, **{'gear.backlash': 0.0})``.
    """
    if name not in PRESETS:
        raise KeyError(f'unknown preset {name!r}; known: {", ".join(PRESETS)}')
    values = dict(PRESETS[name])
    values.update({k.replace('__', '.'): v for k, v in overrides.items()})
    return validate(values)


def validate(values: Mapping[str, Any], base: Mapping[str, Any] = None) -> Dict[str, Any]:
    """Validate a (partial) set against the schema and the cross-parameter rules."""
    full = GEAR_SCHEMA.validate(values, base)
    if full['gear.limit_torque_t2'] <= full['gear.limit_torque_t1']:
        from swg_actuator.schema import ParameterError
        raise ParameterError(
            f"gear.limit_torque_t2 = {full['gear.limit_torque_t2']!r} refused: must exceed "
            f"gear.limit_torque_t1 = {full['gear.limit_torque_t1']!r}")
    return full


def output_referred(values: Mapping[str, Any]) -> Dict[str, float]:
    """Output-referred solver quantities (J_i, f_i, T_i scale, damping multiplier, ...)."""
    i = values['gear.ratio']
    m = damping_multiplier(values['lubricant'], values['temperature'],
                           values['damping.lubricant_share'],
                           values['damping.reference_temperature'])
    return {
        'ratio': i,
        'damping_multiplier': m,
        'J_i': values['motor.inertia'] * i * i,
        'J_o': values['output.inertia'],
        'f_i': values['motor.viscous_friction'] * i * i * m,
        'f_o': values['output.viscous_friction'] * m,
        'C': values['gear.mesh_damping'] * m,
        'K': values['gear.stiffness'],
        'beta': 0.5 * values['gear.backlash'],
    }


def to_vector(values: Mapping[str, Any]) -> np.ndarray:
    """Pack a validated parameter set into the solver's float64 vector (output-referred)."""
    ref = output_referred(values)
    i = ref['ratio']
    p = np.zeros(dyn.N_PARAMS)
    p[dyn.P_RATIO] = i
    p[dyn.P_JI] = ref['J_i']
    p[dyn.P_JO] = ref['J_o']
    p[dyn.P_FI] = ref['f_i']
    p[dyn.P_FO] = ref['f_o']
    p[dyn.P_CI] = values['motor.linear_drag'] * i * i
    p[dyn.P_CO] = values['output.linear_drag']
    p[dyn.P_TCI] = values['motor.coulomb_friction'] * abs(i)
    p[dyn.P_TCO] = values['output.coulomb_friction']
    p[dyn.P_STATIC] = values['friction.static_ratio']
    # Velocities given at each shaft; the input shaft turns |i| times faster.
    p[dyn.P_VST_I] = values['friction.stribeck_velocity'] / abs(i)
    p[dyn.P_VST_O] = values['friction.stribeck_velocity']
    p[dyn.P_VS_I] = values['friction.stick_velocity'] / abs(i)
    p[dyn.P_VS_O] = values['friction.stick_velocity']
    p[dyn.P_K] = ref['K']
    p[dyn.P_C] = ref['C']
    p[dyn.P_BETA] = ref['beta']
    p[dyn.P_PIECEWISE] = 1.0 if values['gear.stiffness_model'] == 'piecewise' else 0.0
    p[dyn.P_K1] = values['gear.stiffness_k1']
    p[dyn.P_K2] = values['gear.stiffness_k2']
    p[dyn.P_T1] = values['gear.limit_torque_t1']
    p[dyn.P_T2] = values['gear.limit_torque_t2']
    p[dyn.P_TH] = values['gear.hysteresis_torque']
    p[dyn.P_SIGMA] = values['gear.hysteresis_stiffness']
    p[dyn.P_RIPPLE] = values['gear.stiffness_ripple']
    p[dyn.P_TE] = values['gear.transmission_error']
    p[dyn.P_TE_PHASE] = values['gear.transmission_error_phase']
    p[dyn.P_TLIM] = values['motor.torque_limit']
    return dyn.derive(p)


def natural_frequency(values: Mapping[str, Any]) -> float:
    """Two-mass mesh natural frequency ω_n = √(K(J_i + J_o)/(J_i·J_o)) in rad/s."""
    ref = output_referred(values)
    ji, jo = ref['J_i'], ref['J_o']
    return math.sqrt(ref['K'] * (ji + jo) / (ji * jo))
