"""Torque ratings: episode counting, levels, the fault latch, order rules, catalog presets."""

import pytest

from swg_actuator.model.catalog import CATALOG_PRESETS
from swg_actuator.model.parameters import preset, validate
from swg_actuator.model.ratings import (
    check_ratings, ERROR, OK, RATING_PARAMETERS, RatingMonitor, ratings_from_values,
    TorqueRatings, WARN)
from swg_actuator.model.simulator import GearSimulator
from swg_actuator.schema import ParameterError

R = TorqueRatings(rated=10.0, repeated_peak=30.0, momentary_peak=50.0, ratcheting=100.0)


def _feed(monitor, torques, dt=1e-3):
    for t in torques:
        monitor.update(t, dt)
    return monitor.counts()


def test_an_episode_above_a_level_counts_once_however_long():
    m = RatingMonitor(R)
    c = _feed(m, [5.0] + [35.0] * 50 + [5.0] + [-35.0] * 3 + [0.0])
    assert c['repeated_peak_exceedances'] == 2          # two episodes, both signs count
    assert c['periods_above_rated'] == 53               # periods, not episodes
    assert c['time_above_rated_s'] == pytest.approx(53e-3)
    assert c['momentary_peak_events'] == 0 and c['ratcheting_events'] == 0
    assert c['peak_gear_torque_Nm'] == 35.0
    assert m.level == WARN


def test_levels_ok_warn_error():
    m = RatingMonitor(R)
    _feed(m, [12.0, 29.9, 0.0])
    assert m.level == OK and m.counts()['periods_above_rated'] == 2
    _feed(m, [30.1])
    assert m.level == WARN
    _feed(m, [50.1, 0.0])
    assert m.level == ERROR and m.counts()['momentary_peak_events'] == 1
    m2 = RatingMonitor(R)
    _feed(m2, [101.0])      # one jump crosses every level at once
    c = m2.counts()
    assert (c['repeated_peak_exceedances'], c['momentary_peak_events'],
            c['ratcheting_events']) == (1, 1, 1)
    assert m2.level == ERROR and not m2.faulted     # no fault unless asked for


def test_ratcheting_fault_latches_until_reset():
    m = RatingMonitor(R, ratcheting_fault=True)
    _feed(m, [99.0, 0.0])
    assert not m.faulted
    _feed(m, [100.5, 0.0, 0.0])
    assert m.faulted and m.level == ERROR and 'ratcheting fault' in m.message()
    m.reset()
    assert not m.faulted and m.level == OK and m.counts()['ratcheting_events'] == 0


def test_unrated_levels_are_not_watched():
    m = RatingMonitor(TorqueRatings())
    _feed(m, [1e5, float('nan'), -1e5])
    c = m.counts()
    assert m.level == OK and m.message() == 'no torque ratings set'
    assert c['periods_above_rated'] == c['repeated_peak_exceedances'] == 0
    partial = RatingMonitor(TorqueRatings(momentary_peak=50.0))
    _feed(partial, [60.0])
    assert partial.level == ERROR and partial.counts()['repeated_peak_exceedances'] == 0


def test_ratings_out_of_order_are_refused_in_one_line():
    base = preset('article_nominal')
    with pytest.raises(ParameterError) as exc:
        validate({'gear.rated_torque': 50.0, 'gear.repeated_peak_torque': 20.0})
    msg = str(exc.value)
    assert msg.startswith('gear.repeated_peak_torque = 20.0 refused') and '\n' not in msg
    # A lowered lower level is named when it alone changed.
    rated = dict(base, **{'gear.rated_torque': 10.0, 'gear.repeated_peak_torque': 20.0})
    with pytest.raises(ParameterError, match=r'^gear.rated_torque = 25.0 refused: must not'):
        check_ratings(dict(rated, **{'gear.rated_torque': 25.0}), changed=('gear.rated_torque',))
    # 0 (not rated) levels are skipped by the order rule.
    check_ratings(dict(base, **{'gear.rated_torque': 10.0, 'gear.ratcheting_torque': 20.0}))


@pytest.mark.parametrize('name', sorted(CATALOG_PRESETS))
def test_catalog_presets_carry_ordered_ratings_and_the_drive_limit_is_the_repeated_peak(name):
    values = validate(CATALOG_PRESETS[name])
    levels = [values[n] for n in RATING_PARAMETERS]
    assert all(v > 0.0 for v in levels) and levels == sorted(levels)
    assert values['motor.torque_limit'] * values['gear.ratio'] == pytest.approx(
        values['gear.repeated_peak_torque'])


def test_a_simulated_overload_is_counted():
    # csf_25_100 (T_R 67, T_A 157, T_M 284 N·m) with a load ramped 0 -> 200 N·m over 1 s and
    # held 0.3 s, balanced by the motor (T_m = T_l/i, limit raised for the test): the mesh
    # torque follows the load quasi-statically, so it is above T_R from 0.335 s on (965
    # periods) and crosses T_A once.
    values = dict(CATALOG_PRESETS['csf_25_100'], **{'motor.torque_limit': 3.0})
    sim = GearSimulator(values)
    m = RatingMonitor(ratings_from_values(sim.values))
    for k in range(1300):
        load = 200.0 * min((k + 1) * 1e-3, 1.0)
        sim.step(load / 100.0, load, 1e-3)
        m.update(sim.gear_torque, 1e-3)
    c = m.counts()
    assert c['periods_above_rated'] == pytest.approx(965, abs=5)
    assert c['repeated_peak_exceedances'] == 1 and c['momentary_peak_events'] == 0
    assert c['peak_gear_torque_Nm'] == pytest.approx(200.0, rel=0.02)
    assert m.level == WARN


def test_rating_bank_counts_exactly_what_per_joint_monitors_count():
    """The vectorized front only skips periods no monitor would count."""
    import numpy as np
    from swg_actuator.model.ratings import RatingBank
    ratings = [TorqueRatings(10, 30, 50, 100), TorqueRatings(0, 0, 0, 0),
               TorqueRatings(5, 8, 20, 40)]
    bank = RatingBank([RatingMonitor(r) for r in ratings])
    alone = [RatingMonitor(r) for r in ratings]
    rng = np.random.default_rng(7)
    for _ in range(3000):
        torques = rng.normal(0.0, 12.0, size=3)
        bank.update(torques, 1e-3)
        for m, t in zip(alone, torques):
            m.update(float(t), 1e-3)
    bank.sync()
    for m, ref in zip(bank.monitors, alone):
        assert m.counts() == ref.counts()
    assert bank.level == max(m.level for m in alone)
