"""The fast batch integrator matches the event-located reference in closed loop.

Specification (max |θ_o − θ_o,ref| over every control period, rad):

=====================  ==========================================  =========
gear                   scenario                                    tolerance
=====================  ==========================================  =========
article_nominal        2 s sine 0.05 rad 2 Hz, backlash impacts    1e-6
article_nominal        2 s step 0.05 rad                           1e-6
article_literal        1 s sine 0.05 rad 2 Hz (stiff, J_i/6400,    1e-6
                       its own controller preset)
catalog_piecewise      1 s sine (K1/K2/K3, Coulomb/Stribeck,       1e-6
                       Dahl hysteresis, ripple, TE)
=====================  ==========================================  =========

The reference (:mod:`swg_actuator.reference`) runs the same
zero-order-hold controller timing with scipy DOP853 at rtol 1e-11.  The
controller is the batch kernel's own law, so both see the same commands as
long as the states agree.  Each gear runs with its controller preset
(:data:`CONTROLLER_PRESETS`): with the nominal motor-side gains the literal
gear's velocity loop chatters at the torque limit, a chaotic run in which
round-off differences grow to 0.17 rad and no two integrators agree.
Also: the mesh damper never pulls separating teeth together along a
closed-loop run with impacts.
"""

import numpy as np
import pytest

from swg_actuator.control.parameters import CONTROLLER_PRESETS
from swg_actuator.model.parameters import preset
from swg_actuator.reference import simulate_reference
from swg_actuator.scenario import COLUMNS, Scenario, simulate, simulate_many


def _sine(duration, frequency=2.0, gear='article_nominal'):
    return Scenario(duration=duration, dt=1e-3,
                    setpoint={'waveform': 'sine', 'amplitude': 0.05, 'frequency': frequency,
                              'start_delay': 0.1},
                    controller=dict(CONTROLLER_PRESETS[gear]))


CASES = [
    ('article_nominal', _sine(2.0), 1e-6),
    ('article_nominal', Scenario(duration=2.0, dt=1e-3,
                                 setpoint={'waveform': 'step', 'amplitude': 0.05,
                                           'start_delay': 0.1}), 1e-6),
    ('article_literal', _sine(1.0, gear='article_literal'), 1e-6),
    ('catalog_piecewise', _sine(1.0), 1e-6),
]


@pytest.mark.parametrize('name,scenario,tol', CASES,
                         ids=[f'{c[0]}-{c[1].setpoint["waveform"]}' for c in CASES])
def test_fast_integrator_matches_reference(name, scenario, tol):
    values = preset(name)
    fast = simulate(values, scenario)
    ref = simulate_reference(values, scenario)
    assert fast.data.shape == ref.data.shape
    # The run must exercise the backlash: teeth change flank or leave contact.
    assert ref.stats['events'] >= 10
    assert np.ptp(ref.output_angle) > 0.05
    # Not pinned at the torque limit: a chattering run tests chaos, not accuracy.
    assert np.abs(ref.motor_torque).max() < values['motor.torque_limit']
    err = np.abs(fast.output_angle - ref.output_angle).max()
    assert err <= tol, f'{name}: max |θ_o error| = {err:.3g} rad > {tol:g}'
    # Motor angle (output-referred) to the same tolerance.
    ratio = values['gear.ratio']
    err_i = np.abs(fast.motor_angle - ref.motor_angle).max() / abs(ratio)
    assert err_i <= tol, f'{name}: max |θ_i error| = {err_i:.3g} rad'


def test_damper_never_pulls_along_a_closed_loop_run():
    tr = simulate(preset('article_nominal', **{'gear.mesh_damping': 50.0}), _sine(2.0, 5.0))
    side = tr.contact
    assert (side == 0).any() and (side == 1).any() and (side == -1).any()
    assert (tr.gear_torque[side > 0] >= 0.0).all()
    assert (tr.gear_torque[side < 0] <= 0.0).all()
    assert (tr.gear_torque[side == 0] == 0.0).all()


def test_simulate_many_equals_serial_runs():
    base = preset('article_nominal')
    variants = [dict(base, **{'gear.backlash': b}) for b in (0.0, 1e-3, 4e-3)]
    sc = _sine(0.3)
    many = simulate_many(variants, sc)
    for v, tr in zip(variants, many):
        one = simulate(v, sc)
        np.testing.assert_array_equal(tr.data, one.data)
        assert tr.data.shape[1] == len(COLUMNS)


def test_batch_kernel_equals_stepping_the_simulator():
    # scenario._run inlines dynamics.advance into its own cached machine code;
    # numba's cache does not notice when dynamics.py changes, so a stale
    # __pycache__ would make batch runs disagree with GearSimulator.  Both
    # must give the same numbers for the same zero-order-hold loop.
    from swg_actuator.control import law
    from swg_actuator.control.parameters import (
        CONTROLLER_SCHEMA, gains_vector, SETPOINT_SCHEMA, setpoint_vector)
    from swg_actuator.control.signals import signal_value
    from swg_actuator.model.simulator import GearSimulator

    values = preset('article_nominal')
    sc = _sine(0.3, 5.0)
    tr = simulate(values, sc)
    sim = GearSimulator(values)
    gains = gains_vector(CONTROLLER_SCHEMA.validate(
        {'gear_ratio': values['gear.ratio'], 'torque_limit': values['motor.torque_limit']}))
    sig = setpoint_vector(SETPOINT_SCHEMA.validate(sc.setpoint))
    ctrl = law.new_controller_state()
    for k in range(len(tr.t)):
        assert sim.output_angle == tr.output_angle[k], k
        assert sim.motor_angle == tr.motor_angle[k], k
        ref, vref = signal_value(sig, k * sc.dt)
        fb, fbv = law.feedback(gains, sim.motor_angle, sim.motor_velocity,
                               sim.output_angle, sim.output_velocity)
        sim.step(law.controller_update(ctrl, gains, ref, vref, fb, fbv, sc.dt), 0.0, sc.dt)
