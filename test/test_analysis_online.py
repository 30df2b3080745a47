"""Online analyzer gives the offline figures on the same window; ring buffer bounds memory."""

import numpy as np
import pytest

from swg_actuator.analysis.loop import analyze_loop, classify_setpoint
from swg_actuator.analysis.online import OnlineAnalyzer, RingBuffer


def synthetic(t, f=2.0, lag_deg=25.0, gear_lag_deg=3.0, ratio=80.0):
    w = 2 * np.pi * f
    ref = 0.2 * np.sin(w * t)
    out = 0.18 * np.sin(w * t - np.radians(lag_deg))
    mot = ratio * 0.18 * np.sin(w * t - np.radians(lag_deg - gear_lag_deg))
    return ref, mot, out, 1e4 * (mot / ratio - out)


@pytest.mark.parametrize('known_frequency', [2.0, 0.0])
def test_online_equals_offline_on_same_window(known_frequency):
    rng = np.random.default_rng(5)
    t = np.arange(0, 6.0, 1e-3) + rng.uniform(0, 2e-4, 6000)
    ref, mot, out, tq = synthetic(t)
    a = OnlineAnalyzer(window_periods=4, excitation_frequency=known_frequency, ratio=80.0,
                       buffer_seconds=5.0)
    for i in range(t.size):
        a.add_setpoint(t[i], ref[i])
        a.add_state(t[i], mot[i], out[i], tq[i])
    on = a.update()
    assert on.waveform == 'sine'
    assert on.sine.phase_lag_deg == pytest.approx(25.0, abs=0.01)
    assert on.sine.gear_lag_deg == pytest.approx(3.0, abs=0.01)
    assert on.sine.periods == 4
    sel = t >= on.sine.t_start - 1e-3
    off = analyze_loop(t[sel], ref[sel], t[sel], out[sel], theta_m=mot[sel], torque=tq[sel],
                       frequency=on.sine.frequency_hz)
    assert off.sine.phase_lag_deg == pytest.approx(on.sine.phase_lag_deg, abs=1e-9)
    assert off.sine.amplitude_ratio_db == pytest.approx(on.sine.amplitude_ratio_db, abs=1e-9)


def test_ring_buffer_wraps_and_windows():
    rb = RingBuffer(100, 2)
    for i in range(250):
        rb.append(i * 0.01, i)
    assert len(rb) == 100
    w = rb.window(0.095)
    assert w[0, 1] == 240 and w[-1, 1] == 249
    assert rb.window()[0, 1] == 150


def test_classify_setpoints():
    t = np.arange(0, 4, 1e-3)
    assert classify_setpoint(t, np.full_like(t, 0.3))[0] == 'constant'
    assert classify_setpoint(t, np.where(t < 1, 0.0, 0.5))[0] == 'step'
    w, f = classify_setpoint(t, np.where(t < 0.5, 0.0, np.sin(2 * np.pi * 1.5 * (t - 0.5))))
    assert w == 'sine' and f == pytest.approx(1.5, rel=1e-4)
    chirp = np.sin(2 * np.pi * (0.5 * t + 2.0 * t ** 2))
    assert classify_setpoint(t, chirp)[0] == 'other'


def test_sparse_state_window_gives_figures_not_an_error():
    # The cold start of make demo: the setpoint has run for seconds while only a
    # handful of joint_states (spread over more than a period) have arrived.  The
    # 1 ms median spacing allows 10 harmonics, 10 samples cannot carry them.
    t_sp = np.arange(0.0, 3.0, 1e-3)
    ref, _, _, _ = synthetic(t_sp, f=1.0)
    t_js = np.concatenate([[1.6, 1.8, 2.0, 2.2, 2.4], 2.9 + 1e-3 * np.arange(5)])
    ref_js, mot, out, tq = synthetic(t_js, f=1.0, lag_deg=10.0)
    a = OnlineAnalyzer(window_periods=5, excitation_frequency=1.0, ratio=80.0)
    for ti, r in zip(t_sp, ref):
        a.add_setpoint(ti, r)
    for i in range(t_js.size):
        a.add_state(t_js[i], mot[i], out[i], tq[i])
    res = a.update()
    assert res.waveform == 'sine'
    assert res.sine.phase_lag_deg == pytest.approx(10.0, abs=1e-6)
