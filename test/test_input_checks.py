"""What the controller receives: joints by name only, malformed and non-finite refused, bounds."""

import math
from types import SimpleNamespace

import pytest

from swg_actuator.control.input_checks import JointLookup, read_state, SetpointGuard


def _msg(names, position, velocity=()):
    return SimpleNamespace(name=tuple(names), position=tuple(position),
                           velocity=tuple(velocity))


def test_lookup_by_name_in_any_order_never_by_position():
    look = JointLookup(['input_joint', 'output_joint'])
    assert look.indices(('output_joint', 'x', 'input_joint')) == (2, 0)
    assert look.indices(('input_joint',)) is None
    assert look.unknown == ('input_joint',)
    assert look.indices(('a', 'b')) is None and look.unknown == ('a', 'b')
    assert look.indices(('input_joint', 'output_joint')) == (0, 1)


def test_read_state_reasons():
    look = JointLookup(['m', 'o'])
    assert read_state(_msg(['o', 'm'], [1.0, 2.0], [3.0, 4.0]), look) == ((2.0, 4.0, 1.0, 3.0), '')
    assert read_state(_msg(['a', 'b'], [1.0, 2.0], [3.0, 4.0]), look) == (None, 'unknown_joint')
    assert read_state(_msg(['m', 'o'], [1.0, 2.0], [3.0]), look) == (None, 'malformed')
    assert read_state(_msg(['m', 'o'], [1.0], [3.0, 4.0]), look) == (None, 'malformed')
    assert read_state(_msg(['m', 'o'], [1.0, math.inf], [3.0, 4.0]), look) == (None, 'not_finite')


def test_setpoint_guard_refuses_counts_and_clamps():
    g = SetpointGuard('out', -0.5, 0.5, 2.0)
    cases = [(_msg(['out'], [math.nan]), None), (_msg(['out'], [-math.inf]), None),
             (_msg(['out'], []), None), (_msg(['out'], [0.1], [math.nan]), None),
             (_msg(['out', 'x'], [0.1], [0.0, 0.0]), None),        # position too short
             (_msg(['other'], [0.3]), None),
             (_msg(['out'], [0.25], [1.5]), (0.25, 1.5)),
             (_msg(['x', 'out'], [9.0, 0.25]), (0.25, 0.0)),       # no velocities: 0
             (_msg(['out'], [1e30], [1.0]), (0.5, 0.0)),           # clamped, at rest
             (_msg(['out'], [-1e30]), (-0.5, 0.0)),
             (_msg(['out'], [0.0], [-1e9]), (0.0, -2.0))]
    for msg, expected in cases:
        assert g.accept(msg) == expected, msg
    g.refuse('undecodable')
    assert g.counts == {'accepted': 5, 'clamped': 3, 'undecodable': 1, 'unknown_joint': 1,
                        'malformed': 2, 'not_finite': 3}
    assert g.refused == 7
    assert g.lookup.unknown == ('other',)


def test_setpoint_guard_bounds_change_live_and_are_checked():
    g = SetpointGuard('out', -1.0, 1.0, 1.0)
    g.set_bounds(0.0, 2.0, 5.0)
    assert g.bound(-1.0, 0.3) == (0.0, 0.0)
    with pytest.raises(ValueError, match='need min < max'):
        g.set_bounds(1.0, 1.0, 5.0)
