"""Lubricant model: Walther law anchors, monotonic viscosity, calibration identity."""

import math

import numpy as np
import pytest

from swg_actuator.model import lubricant as lub
from swg_actuator.model.parameters import GEAR_SCHEMA, output_referred, preset


@pytest.mark.parametrize('name', sorted(lub.GREASES))
def test_walther_law_reproduces_its_anchor_points(name):
    for temp, eta in lub.GREASES[name].anchors:
        assert lub.viscosity(name, temp) == pytest.approx(eta, rel=1e-9)


@pytest.mark.parametrize('name', sorted(lub.GREASES))
def test_viscosity_decreases_monotonically_with_temperature(name):
    temps = np.linspace(-60.0, 150.0, 211)
    eta = np.array([lub.viscosity(name, t) for t in temps])
    assert np.all(np.diff(eta) < 0.0)
    assert np.all(eta > 0.0)


def test_walther_form_is_linear_in_loglog_viscosity_vs_log_temperature():
    # ASTM D341: log10(log10(ν + 0.7)) is a straight line in log10(T_K); check a third point.
    g = lub.GREASES['grease_a']
    a, b = g.walther_coefficients()
    for temp in (-20.0, 40.0, 100.0):
        nu = lub.viscosity('grease_a', temp) / g.density
        lhs = math.log10(math.log10(nu + 0.7))
        assert lhs == pytest.approx(a - b * math.log10(temp + lub.CELSIUS_TO_KELVIN), abs=1e-12)


def test_article_viscosities_at_minus_40():
    assert lub.viscosity('grease_a', -40.0) == pytest.approx(1100.0, rel=1e-9)
    assert lub.viscosity('grease_b', -40.0) == pytest.approx(300.0, rel=1e-9)


def test_calibration_identity_grease_a_is_five_at_minus_40():
    w = lub.calibrated_damping_share()
    assert lub.damping_multiplier('grease_a', -40.0, w) == pytest.approx(5.0, abs=1e-12)
    # The schema default is the calibrated share rounded to 4 digits: still 5.00.
    w_schema = GEAR_SCHEMA['damping.lubricant_share'].default
    assert lub.damping_multiplier('grease_a', -40.0, w_schema) == pytest.approx(5.0, abs=5e-3)


def test_grease_b_multiplier_is_predicted_near_1_2():
    w = lub.calibrated_damping_share()
    m_b = lub.damping_multiplier('grease_b', -40.0, w)
    assert m_b == pytest.approx(1.2, abs=0.02)


def test_multiplier_is_one_at_reference_temperature_and_for_none():
    w = lub.calibrated_damping_share()
    for name in lub.GREASES:
        assert lub.damping_multiplier(name, 20.0, w) == pytest.approx(1.0, abs=1e-12)
    assert lub.damping_multiplier('none', -40.0, w) == 1.0


def test_multiplier_scales_all_three_damping_terms():
    cold = output_referred(preset('article_nominal', temperature=-40.0))
    warm = output_referred(preset('article_nominal'))
    for key in ('C', 'f_i', 'f_o'):
        assert cold[key] / warm[key] == pytest.approx(cold['damping_multiplier'], rel=1e-12)
    assert cold['damping_multiplier'] == pytest.approx(5.0, abs=5e-3)
