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


def test_grease_b_multiplier_follows_from_its_assumed_room_temperature_viscosity():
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


# -- catalog calibration of the no-load running torque ------------------------------------

def test_catalog_efficiency_model_reproduces_every_published_point_within_5_percent():
    from swg_actuator.model.catalog import PUBLISHED_EFFICIENCY
    assert len(PUBLISHED_EFFICIENCY) == 24
    worst = max(abs(lub.catalog_efficiency(t, n) / eta - 1.0)
                for t, n, eta in PUBLISHED_EFFICIENCY)
    assert worst < 0.05
    assert worst < 0.02        # measured 1.7 %: the 2/3 law carries speed and temperature


def test_stored_calibration_is_the_fit_of_the_published_points():
    # The constants in lubricant.py are not hand-tuned: refitting the cited points gives them.
    from swg_actuator.model.catalog import PUBLISHED_EFFICIENCY
    eta_m, share, ratio, worst = lub.fit_catalog_efficiency(PUBLISHED_EFFICIENCY)
    assert eta_m == pytest.approx(lub.CATALOG_MESH_EFFICIENCY, abs=2e-4)
    assert share == pytest.approx(lub.CATALOG_NO_LOAD_SHARE, rel=1e-3)
    assert lub.viscosity('hd_grease', -10.0) / lub.viscosity('hd_grease', 20.0) == (
        pytest.approx(ratio, rel=1e-3))
    # The assumed absolute viscosity hardly matters: only ratios enter.
    for nu in (30.0, 200.0):
        assert lub.fit_catalog_efficiency(PUBLISHED_EFFICIENCY, nu_20=nu)[3] == pytest.approx(
            worst, abs=1e-3)


def test_no_load_torque_follows_palmgren_in_speed_and_viscosity():
    t20 = lub.no_load_torque(0.2, 'hd_grease', 20.0, 2000.0)
    assert t20 == pytest.approx(0.2, rel=1e-12)
    assert lub.no_load_torque(0.2, 'hd_grease', 20.0, 4000.0) == pytest.approx(
        0.2 * 2.0 ** (2.0 / 3.0), rel=1e-12)
    r = lub.viscosity('hd_grease', 0.0) / lub.viscosity('hd_grease', 20.0)
    assert lub.no_load_torque(0.2, 'hd_grease', 0.0, 2000.0) == pytest.approx(
        0.2 * r ** (2.0 / 3.0), rel=1e-12)
    assert lub.no_load_torque(0.2, 'none', -40.0, -2000.0) == pytest.approx(0.2)


@pytest.mark.parametrize('eta_20, expected', [(50.0, 1.5), (100.0, 1.2), (150.0, 1.1)])
def test_grease_b_multiplier_is_set_by_the_assumed_20c_viscosity(eta_20, expected):
    # Grease B's 1.2x at -40 °C is no prediction: it follows from the assumed 100 mPa·s at
    # 20 °C (the article gives only the -40 °C viscosity).
    w = lub.calibrated_damping_share()
    eta_40 = lub.viscosity('grease_b', -40.0)
    assert (1.0 - w) + w * eta_40 / eta_20 == pytest.approx(expected, abs=0.06)
