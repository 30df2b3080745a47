"""--vary parsing and expansion: values, multiples, ranges, words, products, clear errors."""

import numpy as np
import pytest

from swg_actuator.model.parameters import ARCMIN
from swg_actuator.study.variants import (expand, parse_assignment, parse_vary, VariantError)


def test_multiples_refer_to_the_base_value():
    vs = expand([parse_vary('gear.mesh_damping=0.5x,1x,5x')], {'gear.mesh_damping': 4.0})
    assert [v.gear['gear.mesh_damping'] for v in vs] == [2.0, 4.0, 20.0]


def test_range_is_start_stop_count_inclusive():
    vs = expand([parse_vary('gear.backlash=0:0.005:6')])
    got = [v.gear['gear.backlash'] for v in vs]
    assert np.allclose(got, np.linspace(0.0, 0.005, 6))


def test_damping_scales_the_three_viscous_terms_together():
    (v,) = expand([parse_vary('damping=5')])
    assert v.gear['gear.mesh_damping'] == pytest.approx(25.0)
    assert v.gear['motor.viscous_friction'] == pytest.approx(0.05)
    assert v.gear['output.viscous_friction'] == pytest.approx(0.05)
    assert v.label == {'damping': 5.0}


def test_product_of_words_and_numbers():
    vs = expand([parse_vary('lubricant=grease_a,grease_b'),
                 parse_vary('temperature=-40,20,70')])
    assert len(vs) == 6
    assert [(v.gear['lubricant'], v.gear['temperature']) for v in vs][:3] == [
        ('grease_a', -40.0), ('grease_a', 20.0), ('grease_a', 70.0)]


def test_controller_and_test_parameters_can_be_varied():
    vs = expand([parse_vary('controller.velocity.ki=0,1500'), parse_vary('test.frequency=1,2')])
    assert [v.controller['velocity.ki'] for v in vs] == [0.0, 0.0, 1500.0, 1500.0]
    assert [v.test['frequency'] for v in vs] == [1.0, 2.0, 1.0, 2.0]


def test_backlash_multiple_of_nominal():
    vs = expand([parse_vary('gear.backlash=0x,1x,2x')])
    assert [v.gear['gear.backlash'] / ARCMIN for v in vs] == pytest.approx([0.0, 8.0, 16.0])


@pytest.mark.parametrize('spec, fragment', [
    ('gear.backlash', 'NAME=VALUES'),
    ('gear.nonsense=1,2', 'unknown parameter'),
    ('gear.backlash=0:1', 'START:STOP:COUNT'),
    ('gear.backlash=0:0.01:1', 'COUNT must be'),
    ('gear.backlash=a,b', 'not a number'),
    ('controller.nope=1', 'unknown controller parameter'),
    ('gear.backlash=', 'no values'),
])
def test_malformed_specifications_are_refused_with_a_reason(spec, fragment):
    with pytest.raises(VariantError, match=fragment):
        parse_vary(spec)


@pytest.mark.parametrize('spec, fragment', [
    ('gear.backlash=0.2', 'out of range'),
    ('gear.stiffness=0,1e4', 'out of range'),
    ('lubricant=grease_a,olive_oil', 'must be one of'),
    ('temperature=-100', 'out of range'),
])
def test_values_outside_the_schema_are_refused_before_any_run(spec, fragment):
    with pytest.raises(VariantError, match=fragment):
        expand([parse_vary(spec)])


def test_varying_damping_and_one_of_its_terms_is_refused():
    with pytest.raises(VariantError, match='do not vary both'):
        expand([parse_vary('damping=1,2'), parse_vary('gear.mesh_damping=1,2')])


def test_assignment_is_typed_by_the_schema():
    assert parse_assignment('lubricant=grease_b') == ('lubricant', 'grease_b')
    assert parse_assignment('gear.backlash=0') == ('gear.backlash', 0.0)
    with pytest.raises(VariantError):
        parse_assignment('gear.backlash=2x')
