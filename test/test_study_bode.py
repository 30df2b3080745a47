"""Simulated frequency response against the linear analytic two-mass curve; decay fit."""

import numpy as np
import pytest

from swg_actuator.study.bode import chirp_bode, linear_response, stepped_sine_bode
from swg_actuator.study.figures import evaluate, TestCondition
from swg_actuator.study.metrics import fit_damped_oscillation

LINEAR_GEAR = {'gear.backlash': 0.0}


@pytest.mark.parametrize('mode, amplitude', [('closed_loop', 0.01), ('open_loop', 0.5)])
def test_stepped_sine_matches_the_linear_curve_without_backlash(mode, amplitude):
    test = TestCondition(kind='sine', amplitude=amplitude, mode=mode)
    freqs = [0.5, 2.0, 10.0, 25.0]
    sim = stepped_sine_bode(LINEAR_GEAR, freqs, test)
    lin = linear_response(LINEAR_GEAR, freqs, mode)
    assert sim.magnitude_db == pytest.approx(lin.magnitude_db, abs=0.35)
    assert sim.phase_deg == pytest.approx(lin.phase_deg, abs=2.0)


def test_chirp_estimate_matches_the_linear_curve_in_closed_loop():
    test = TestCondition(kind='chirp', amplitude=0.01, frequency=0.5, chirp_end_frequency=40.0,
                         chirp_duration=6.0)
    c = chirp_bode(LINEAR_GEAR, test)
    lin = linear_response(LINEAR_GEAR, c.frequency_hz)
    assert c.frequency_hz.size > 30
    assert np.max(np.abs(c.magnitude_db - lin.magnitude_db)) < 0.5


def test_backlash_makes_the_response_depart_from_the_linear_curve():
    test = TestCondition(kind='sine', amplitude=0.5, mode='open_loop')
    sim = stepped_sine_bode({}, [20.0], test)
    lin = linear_response({}, [20.0], 'open_loop')
    assert abs(sim.magnitude_db[0] - lin.magnitude_db[0]) > 1.0


def test_decay_fit_recovers_natural_frequency_and_damping():
    t = np.arange(0.0, 0.4, 1e-4)
    wn, zeta = 2 * np.pi * 30.0, 0.07
    wd = wn * np.sqrt(1 - zeta ** 2)
    y = 0.3 + 1e-3 * np.exp(-zeta * wn * t) * np.sin(wd * t + 0.4)
    fit = fit_damped_oscillation(t, y)
    assert fit.natural_frequency_hz == pytest.approx(30.0, rel=1e-4)
    assert fit.damping_ratio == pytest.approx(zeta, rel=1e-3)


def test_free_vibration_natural_frequency_matches_the_two_mass_formula():
    r = evaluate({}, TestCondition(kind='free', amplitude=50.0), keep_trace=False).figures
    assert r.natural_frequency_hz == pytest.approx(r.fn_linear_hz, rel=0.01)
