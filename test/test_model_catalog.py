"""Catalog gear presets: torsion angles as the catalog prints them, validation, lookup."""

import math

import numpy as np
import pytest

from swg_actuator.model import dynamics as dyn
from swg_actuator.model.catalog import (CATALOG_PRESETS, preset_values, PUBLISHED_TORSION,
                                        torsion_angle)
from swg_actuator.model.parameters import PRESETS, to_vector, validate

ARCMIN = math.pi / 10800.0


@pytest.mark.parametrize('name', sorted(CATALOG_PRESETS))
def test_torsion_angles_at_t1_and_t2_match_the_catalog_within_5_percent(name):
    v = validate(CATALOG_PRESETS[name])
    # Closed form of the catalog law: θ1 = T1/K1, θ2 = θ1 + (T2 − T1)/K2.
    theta1 = v['gear.limit_torque_t1'] / v['gear.stiffness_k1']
    theta2 = theta1 + (v['gear.limit_torque_t2'] - v['gear.limit_torque_t1']) / \
        v['gear.stiffness_k2']
    pub1, pub2 = PUBLISHED_TORSION[name]
    assert theta1 == pytest.approx(pub1, rel=0.05)
    assert theta2 == pytest.approx(pub2, rel=0.05)
    assert torsion_angle(v, v['gear.limit_torque_t2']) == pytest.approx(theta2, rel=1e-12)


@pytest.mark.parametrize('name', sorted(CATALOG_PRESETS))
def test_the_kernel_spring_gives_the_catalog_torque_at_the_catalog_angle(name):
    """The simulator's mesh torque at rest, deflected by φ(T), is T on every segment."""
    v = validate(CATALOG_PRESETS[name])
    p = to_vector(v)
    for torque in (0.5 * v['gear.limit_torque_t1'], v['gear.limit_torque_t2'],
                   1.5 * v['gear.limit_torque_t2'], -v['gear.limit_torque_t1']):
        x = np.zeros(dyn.N_STATE)
        x[dyn.X_TI] = torsion_angle(v, torque)  # zero backlash: Δe = θ_i − θ_o
        assert dyn.mesh_torque(x, p) == pytest.approx(torque, rel=1e-9)


def test_size_32_reproduces_the_vendor_worked_example():
    # Harmonic Drive's worked torsion example (T1 29 N·m, K1 6.7e4, T2 108 N·m, K2 1.1e5):
    # T = 60 N·m gives φ = 7.15e-4 rad = 2.5 arcmin.
    v = validate(CATALOG_PRESETS['csf_32_100'])
    assert torsion_angle(v, 60.0) == pytest.approx(7.15e-4, rel=0.01)
    assert torsion_angle(v, 60.0) / ARCMIN == pytest.approx(2.5, abs=0.05)


def test_presets_validate_and_differ_from_the_defaults():
    from swg_actuator.model.parameters import GEAR_SCHEMA
    defaults = GEAR_SCHEMA.defaults()
    for name, entries in CATALOG_PRESETS.items():
        full = validate(entries)
        assert all(entries[k] != defaults[k] for k in entries), name
        assert full['gear.limit_torque_t2'] > full['gear.limit_torque_t1']
        assert full['gear.stiffness_k1'] < full['gear.stiffness_k2'] < full['gear.stiffness']


def test_sizes_are_ordered_by_stiffness_torque_and_inertia():
    names = ['csf_14_100', 'csf_25_100', 'csf_32_100']
    for key in ('gear.stiffness_k1', 'gear.stiffness', 'motor.torque_limit', 'motor.inertia',
                'output.inertia'):
        values = [CATALOG_PRESETS[n][key] for n in names]
        assert values == sorted(values) and len(set(values)) == 3, key


def test_preset_values_serves_model_and_catalog_presets_as_copies():
    assert preset_values('article_literal') == PRESETS['article_literal']
    got = preset_values('csf_25_100')
    got['gear.ratio'] = 1.0
    assert CATALOG_PRESETS['csf_25_100']['gear.ratio'] == 100.0


def test_unknown_preset_lists_every_known_one():
    with pytest.raises(KeyError) as info:
        preset_values('csf_40_100')
    message = info.value.args[0]
    for name in list(PRESETS) + list(CATALOG_PRESETS):
        assert name in message
