"""Segments of one regime: parameter events flattened, gaps found, the record cut."""

from types import SimpleNamespace as NS

import numpy as np
import pytest

from swg_actuator.analysis.segments import (log_to_stamp, parameter_changes, split_segments,
                                            stamp_gaps, value_at)


def _p(name, value):
    return NS(name=name, value=NS(type=3, double_value=value))


def _ev(node, new=(), changed=(), deleted=()):
    return NS(node=node, new_parameters=[_p(*x) for x in new],
              changed_parameters=[_p(*x) for x in changed],
              deleted_parameters=[NS(name=n) for n in deleted])


def test_declarations_are_no_boundary_changes_and_redeclarations_are():
    ch = parameter_changes([(1, _ev('/sim', new=[('gear.ratio', 80.0)])),
                            (2, _ev('/ctl', new=[('kp', 1.0)])),
                            (3, _ev('/sim', changed=[('temperature', -40.0)])),
                            (4, _ev('/sim', deleted=['x'])),
                            (5, _ev('/sim', new=[('gear.ratio', 50.0)]))])
    assert [(c.name, c.kind, c.boundary) for c in ch] == [
        ('gear.ratio', 'new', False), ('kp', 'new', False), ('temperature', 'changed', True),
        ('x', 'deleted', True), ('gear.ratio', 'new', True)]
    assert value_at(ch, 'gear.ratio', 4)[0] == 80.0
    assert value_at(ch, 'gear.ratio')[0] == 50.0
    assert value_at(ch, 'nope') == (None, None)


def test_stamp_gaps_above_one_second_or_100_periods():
    t = np.concatenate([np.arange(0, 1, 1e-3), np.arange(1.5, 2, 1e-3),
                        np.arange(3.2, 4, 1e-3)])
    assert stamp_gaps(t) == [(pytest.approx(1.999), pytest.approx(3.2))]
    assert stamp_gaps(t, min_gap_s=0.4) == [(pytest.approx(0.999), pytest.approx(1.5)),
                                            (pytest.approx(1.999), pytest.approx(3.2))]


def test_split_merges_one_set_of_several_parameters_and_skips_gaps():
    ch = parameter_changes([(0, _ev('/sim', changed=[('a', 1.0), ('b', 2.0)]))])
    segs = split_segments(0.0, 10.0, [(4.0, ch[0]), (4.01, ch[1]), (12.0, ch[0])],
                          [(6.0, 7.5)])
    assert [(s.t_start, s.t_end, s.cause) for s in segs] == [
        (0.0, 4.0, 'start'), (4.0, 6.0, 'sim a=1, sim b=2'), (7.5, 10.0, 'gap 1.5 s')]


def test_log_times_map_onto_the_stamp_axis_through_joint_states():
    log = np.array([100, 200, 300], dtype=np.int64) + 10 ** 18
    stamp = np.array([0.0, 1.0, 2.0])
    assert log_to_stamp(np.array([150, 300, 900]) + 10 ** 18, log, stamp).tolist() == [
        0.5, 2.0, 2.0]
