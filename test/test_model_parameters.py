"""Packing of the article's parameters into the output-referred solver vector.

Specification: the motor-side values reflect by energy and power with the
signed ratio i (J_i = J_m·i², f_i = f_m·i², T_c,i = T_c,m·|i|, stick and
Stribeck velocities divided by |i|).  ``article_nominal`` reads the article's
J_i = 2.2e-4 kg·m², f_i = 0.01 N·m·s/rad as motor-side, giving
J_i = 1.408 kg·m² and f_i = 64 N·m·s/rad at the output; ``article_literal``
takes them as output-referred.  β is half the total backlash.
"""

import math

import numpy as np
import pytest

from swg_actuator.model import dynamics as dyn
from swg_actuator.model.parameters import ARCMIN, natural_frequency, preset, to_vector


def test_article_nominal_is_reflected_by_energy():
    p = to_vector(preset('article_nominal'))
    assert p[dyn.P_RATIO] == 80.0
    assert p[dyn.P_JI] == pytest.approx(2.2e-4 * 80.0 ** 2, rel=1e-15)      # 1.408 kg·m²
    assert p[dyn.P_JI] == pytest.approx(1.408, rel=1e-12)
    assert p[dyn.P_FI] == pytest.approx(64.0, rel=1e-12)                    # 0.01·80²
    assert p[dyn.P_JO] == 0.284 and p[dyn.P_FO] == pytest.approx(0.01, rel=1e-12)
    assert p[dyn.P_K] == 1e4
    assert p[dyn.P_BETA] == pytest.approx(4.0 * ARCMIN, rel=1e-15)          # 2β = 8 arcmin
    assert p[dyn.P_INV_JI] * p[dyn.P_JI] == pytest.approx(1.0, rel=1e-15)


def test_article_literal_keeps_the_listed_values_output_referred():
    p = to_vector(preset('article_literal'))
    assert p[dyn.P_JI] == pytest.approx(2.2e-4, rel=1e-12)
    assert p[dyn.P_FI] == pytest.approx(0.01, rel=1e-12)
    # Input-side mode √(K/J_i) ≈ 6.7e3 rad/s, as the article's numbers give.
    assert math.sqrt(p[dyn.P_K] / p[dyn.P_JI]) == pytest.approx(6742, rel=1e-3)


def test_friction_reflection_with_negative_ratio():
    v = preset('catalog_piecewise', **{'gear.ratio': -50.0})
    p = to_vector(v)
    assert p[dyn.P_JI] == pytest.approx(v['motor.inertia'] * 2500.0, rel=1e-15)
    assert p[dyn.P_TCI] == pytest.approx(v['motor.coulomb_friction'] * 50.0, rel=1e-15)
    assert p[dyn.P_VS_I] == pytest.approx(v['friction.stick_velocity'] / 50.0, rel=1e-15)
    assert p[dyn.P_VST_I] == pytest.approx(v['friction.stribeck_velocity'] / 50.0, rel=1e-15)


def test_natural_frequency_of_the_nominal_gear():
    # √(K(J_i + J_o)/(J_i·J_o)) with J_i = 1.408, J_o = 0.284, K = 1e4.
    assert natural_frequency(preset('article_nominal')) == pytest.approx(
        math.sqrt(1e4 * (1.408 + 0.284) / (1.408 * 0.284)), rel=1e-12)


def test_substep_rule_resolves_the_mesh_mode():
    for name in ('article_nominal', 'article_literal', 'catalog_piecewise'):
        p = to_vector(preset(name))
        h = 1e-3
        n = dyn.substeps_for(np.zeros(dyn.N_STATE), p, h)
        omega_limited = math.sqrt(2.0 * p[dyn.P_K] * (p[dyn.P_INV_JI] + p[dyn.P_INV_JO]))
        assert h / n * omega_limited <= dyn.SUBSTEP_CFL * (1.0 + 1e-12)
        assert h / n * (p[dyn.P_OMEGA] + p[dyn.P_LAMBDA]) <= dyn.STABILITY_CFL * (1.0 + 1e-12)


def test_packed_layout_has_one_owner():
    # PARAM_NAMES owns the order: P_<NAME> is its index, N_PARAMS its length, and
    # no other P_* index exists.
    names = dyn.PARAM_NAMES
    assert dyn.N_PARAMS == len(names) == len(set(names))
    for k, name in enumerate(names):
        assert getattr(dyn, 'P_' + name.upper()) == k, name
    indices = {n for n in vars(dyn) if n.startswith('P_') and isinstance(getattr(dyn, n), int)}
    assert indices == {'P_' + n.upper() for n in names}


def test_to_vector_fills_every_entry_it_owns():
    # Every entry up to P_TLIM is set from the schema values: perturbing the catalog
    # preset's values one at a time (and its stiffness model) reaches each of them.
    base = preset('catalog_piecewise')
    p0 = to_vector(base)
    reached = set()
    for name, value in base.items():
        if isinstance(value, float):
            changed = dict(base, **{name: value * 1.5 + 0.25})
            reached |= set(np.flatnonzero(to_vector(changed) != p0).tolist())
    linear = to_vector(dict(base, **{'gear.stiffness_model': 'linear'}))
    reached |= set(np.flatnonzero(linear != p0).tolist())
    assert set(range(dyn.P_TLIM + 1)) <= reached
