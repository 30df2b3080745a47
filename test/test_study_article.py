"""The article's Tables 1–3 as numbers: the trends the article states must come out of the model.

One computation of all tables (about 15 s on one core) is shared by the tests.
"""

import numpy as np
import pytest

from swg_actuator.model.parameters import preset
from swg_actuator.study.article import (BACKLASH_LEVELS, DAMPING_LEVELS, run_article, SINE,
                                        STATIC)
from swg_actuator.study.runner import run_variants
from swg_actuator.study.variants import expand, parse_vary


@pytest.fixture(scope='module')
def study():
    return run_article(workers=1)


def _col(study, table, name):
    return study.tables[table].column(name)


def test_phase_lag_grows_monotonically_with_damping():
    sweep = run_variants(expand([parse_vary('damping=0.25,0.5,1,2,5')]), SINE, workers=1,
                         keep_trace=False)
    lags = np.array(sweep.column('phase_lag_deg'))
    assert np.all(np.diff(lags) > 0.1), lags


def test_table1_high_damping_lags_more_and_settles_slower(study):
    lag = _col(study, 'damping', 'phase lag')
    settle = _col(study, 'damping', 'settling 2 % P–P')
    k1, k5 = DAMPING_LEVELS.index(1.0), DAMPING_LEVELS.index(5.0)
    assert lag[k5] > lag[k1] + 10.0
    assert settle[k5] > 2.0 * settle[k1]


def test_table1_low_damping_overshoots_more(study):
    os_pp = _col(study, 'damping', 'overshoot P–P')
    k05, k1, k5 = (DAMPING_LEVELS.index(x) for x in (0.5, 1.0, 5.0))
    assert os_pp[k05] > os_pp[k1] + 2.0
    assert os_pp[k5] < 0.5  # "None"


def test_table1_open_loop_amplitude_drops_with_damping(study):
    amp = _col(study, 'damping', 'open-loop')
    assert np.all(np.diff(amp) < -3.0), amp


def test_table2_static_error_grows_with_backlash_as_beta_plus_compliance(study):
    err = np.array(_col(study, 'backlash', 'static error'))
    assert np.all(np.diff(err) > 0.0)
    beta = np.array(BACKLASH_LEVELS) * preset('article_nominal')['gear.backlash'] / 2.0
    expected = beta + STATIC.load_torque / preset('article_nominal')['gear.stiffness']
    assert err == pytest.approx(expected, rel=0.03)


def test_table2_zero_crossing_distortion_grows_with_backlash(study):
    flat = np.array(_col(study, 'backlash', 'torque zero-crossing'))
    thd = np.array(_col(study, 'backlash', 'THD output'))
    assert flat[0] < 0.05
    assert np.all(np.diff(flat) > 0.1)
    assert np.all(np.diff(thd) > 0.0)


def test_table2_limit_cycle_at_double_backlash_and_none_without(study):
    lc = _col(study, 'backlash', 'limit cycle')
    amp = _col(study, 'backlash', 'limit-cycle amplitude')
    k0, k2 = BACKLASH_LEVELS.index(0.0), BACKLASH_LEVELS.index(2.0)
    assert lc[k0] == 'no' and lc[k2] == 'yes'
    assert amp[k2] > 1e-3  # a clearly visible cycle, rad at the output


def test_stiffness_four_times_doubles_the_simulated_natural_frequency(study):
    ratio = _col(study, 'stiffness', 'ratio to 1×')
    assert ratio[1] == pytest.approx(2.0, abs=0.02)
    sim = np.array(_col(study, 'stiffness', 'natural frequency, simulated'))
    formula = np.array(_col(study, 'stiffness', 'formula'))
    assert sim == pytest.approx(formula, rel=0.01)


def _grease(study, name, temp):
    t = study.tables['grease']
    for row in t.rows:
        if row[0] == name and row[1] == temp:
            return row[t.header.index('phase lag (deg)')]
    raise KeyError((name, temp))


def test_table3_grease_a_cold_lags_over_15_deg_grease_b_under_5(study):
    assert _grease(study, 'Grease A', -40.0) > 15.0
    assert _grease(study, 'Grease B', -40.0) < 5.0


def test_table3_grease_b_cold_stays_near_its_room_temperature_value(study):
    assert abs(_grease(study, 'Grease B', -40.0) - _grease(study, 'Grease B', 20.0)) < 1.0


def test_table3_greases_agree_at_room_and_high_temperature(study):
    for temp in (20.0, 70.0):
        assert abs(_grease(study, 'Grease A', temp) - _grease(study, 'Grease B', temp)) < 0.3


def test_tables_state_their_test_condition(study):
    md = study.to_markdown()
    for title in ('Table 1', 'Table 2', 'Table 3'):
        assert title in md
    assert md.count('closed loop') >= 4 and 'output-side feedback' in md


def test_bode_curves_come_from_the_tables_chirp_runs(study):
    # The stiffness table's chirp runs carry their transfer estimate: the Bode curves
    # are those runs (equal to a fresh chirp_bode of the same gear), not new ones.
    from swg_actuator.study.article import CHIRP, STIFFNESS_LEVELS
    from swg_actuator.study.bode import chirp_bode
    assert [c.label for c in study.bode] == [f'K ×{k:g}' for k in STIFFNESS_LEVELS]
    base = preset('article_nominal')
    fresh = chirp_bode(dict(base, **{'gear.stiffness': base['gear.stiffness'] * 4.0}), CHIRP)
    assert np.array_equal(study.bode[1].response, fresh.response)
    assert np.array_equal(study.bode[1].linear.response, fresh.linear.response)


def test_plotting_the_study_simulates_nothing(study, tmp_path, monkeypatch):
    from swg_actuator import scenario
    from swg_actuator.study import bode, figures, plots

    def refuse(*a, **k):
        raise AssertionError('plotting ran a simulation')
    for mod in (scenario, figures, bode):
        monkeypatch.setattr(mod, 'simulate', refuse)
    paths = plots.article_figures(study, str(tmp_path))
    assert str(tmp_path / 'bode_stiffness.png') in paths
    assert all((tmp_path / p).stat().st_size > 0 for p in paths)
