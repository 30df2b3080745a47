"""analysis.loop on synthetic records: waveform detection, figures against their formulas."""

import math

import numpy as np
import pytest

from swg_actuator.analysis.loop import (active_part, analyze_loop, classify_setpoint,
                                        sine_figures)

F = 2.0                      # Hz
W = 2 * math.pi * F
A = 0.05                     # rad
T = np.arange(0.0, 3.0, 1e-3)


def test_active_part_drops_the_leading_constant_stretch():
    sp = np.where(T < 0.5, 0.1, 0.1 + A * np.sin(W * (T - 0.5)))
    ta, sa = active_part(T, sp)
    assert ta[0] == pytest.approx(0.5, abs=1.5e-3) and sa.size == T.size - round(ta[0] / 1e-3)
    assert active_part(T, np.zeros_like(T))[0] is T


@pytest.mark.parametrize('setpoint, expected', [
    (np.full_like(T, 0.3), 'constant'),
    (np.where(T < 1.0, 0.0, 0.2), 'step'),
    (0.2 * np.sign(np.sin(W * T)), 'step'),
    (A * np.sin(W * T), 'sine'),
    (A * np.sin(2 * math.pi * (0.5 * T + 5.0 * T ** 2)), 'other'),   # a chirp
])
def test_classify_setpoint(setpoint, expected):
    kind, f = classify_setpoint(T, setpoint)
    assert kind == expected
    assert (f == pytest.approx(F, rel=1e-3)) if kind == 'sine' else math.isnan(f)


def test_sine_figures_match_the_synthetic_lag_gain_and_gear_lag():
    lag, gear_lag, gain, ratio = 12.0, 3.0, 0.8, -80.0
    sp = A * np.sin(W * T)
    out = gain * A * np.sin(W * T - math.radians(lag))
    # θ_m/i leads the output by the gear lag
    theta_m = ratio * gain * A * np.sin(W * T - math.radians(lag - gear_lag))
    r = sine_figures(T, sp, T, out, F, theta_m=theta_m, ratio=ratio)
    assert r.phase_lag_deg == pytest.approx(lag, abs=1e-9)
    assert r.amplitude_ratio_db == pytest.approx(20 * math.log10(gain), abs=1e-9)
    assert r.gear_lag_deg == pytest.approx(gear_lag, abs=1e-9)
    assert r.thd_output == pytest.approx(0.0, abs=1e-9)
    assert r.periods == math.floor(T[-1] * F) and r.t_end == T[-1]
    # the window's samples, counted: whole periods back from the last common sample
    inside = np.count_nonzero(T >= T[-1] - r.periods / F)
    assert r.reference_samples == r.output_samples == inside
    half = sine_figures(T, sp, T[::2], out[::2], F)       # ends at the sparse stream's end
    start = T[::2][-1] - half.periods / F
    assert (half.reference_samples, half.output_samples) == (
        np.count_nonzero((T >= start) & (T <= T[::2][-1])), np.count_nonzero(T[::2] >= start))


def test_sine_figures_thd_of_a_third_harmonic():
    sp = A * np.sin(W * T)
    out = A * (np.sin(W * T) + 0.1 * np.sin(3 * W * T))
    torque = 10.0 * (np.sin(W * T) + 0.05 * np.sin(5 * W * T + 0.3))
    r = sine_figures(T, sp, T, out, F, torque=torque)
    assert r.thd_output == pytest.approx(0.1, rel=1e-6)
    assert r.thd_torque == pytest.approx(0.05, rel=1e-6)


def test_no_ratio_no_gear_lag_and_no_overlap_no_figures():
    sp = A * np.sin(W * T)
    assert sine_figures(T, sp, T, sp, F, theta_m=80 * sp).gear_lag_deg is None
    assert sine_figures(T, sp, T + 10.0, sp, F) is None            # streams never overlap
    assert sine_figures(T[:5], sp[:5], T, sp, F) is None            # too few samples
    assert sine_figures(T, sp, T, sp, 0.0) is None                  # no frequency


def test_analyze_loop_steps_a_first_order_response():
    # One step 0 -> 0.1 rad at 0.5 s, output y = 0.1·(1 − exp(−(t − 0.5)/τ)):
    # rise 10–90 % = τ·ln 9, no overshoot, settling 2 % = τ·ln 50.
    tau, t_step, h = 0.05, 0.5, 0.1
    sp = np.where(T < t_step, 0.0, h)
    y = np.where(T < t_step, 0.0, h * (1.0 - np.exp(-(T - t_step) / tau)))
    res = analyze_loop(T, sp, T, y)
    assert res.waveform == 'step' and len(res.steps) == 1
    s = res.steps[0]
    assert s.rise_time == pytest.approx(tau * math.log(9.0), abs=2e-3)
    assert s.settling_time == pytest.approx(tau * math.log(50.0), abs=2e-3)
    assert s.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert res.limit_cycle is not None and not res.limit_cycle.detected


def test_analyze_loop_sine_equals_sine_figures_on_the_active_part():
    sp = np.where(T < 0.4, 0.0, A * np.sin(W * (T - 0.4)))
    out = np.where(T < 0.4, 0.0, 0.9 * A * np.sin(W * (T - 0.4) - 0.2))
    res = analyze_loop(T, sp, T, out)
    assert res.waveform == 'sine'
    assert res.sine.phase_lag_deg == pytest.approx(math.degrees(0.2), abs=1e-6)
    assert res.sine.periods == math.floor((T[-1] - 0.4) * F + 1e-9)


def test_analyze_loop_constant_and_empty_records():
    assert analyze_loop(T, np.zeros_like(T), T, np.zeros_like(T)).waveform == 'constant'
    assert analyze_loop(T[:1], T[:1], T, T).waveform == 'none'
