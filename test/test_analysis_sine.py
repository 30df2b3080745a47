"""Sine analysis: lag, gain, THD, flattening on noisy irregular samples; backlash DF check."""

import numpy as np
import pytest

from swg_actuator.analysis.sine import (amplitude_ratio_db, estimate_frequency, fit_sine,
                                        max_harmonics, phase_difference, wrap_deg,
                                        zero_crossing_flattening)


def irregular_times(rng, duration, rate):
    """1/rate nominal spacing with ±40 % jitter and 2 % of samples dropped."""
    n = int(duration * rate)
    t = (np.arange(n) + rng.uniform(-0.4, 0.4, n)) / rate
    return np.sort(t[rng.uniform(size=n) > 0.02])


@pytest.mark.parametrize('lag_deg,gain_db', [(12.345, -1.5), (-3.0, 2.0), (170.0, -20.0)])
def test_phase_and_gain_within_tolerance(lag_deg, gain_db):
    rng = np.random.default_rng(1)
    f, a = 1.7, 0.3
    t_ref = irregular_times(rng, 6.0, 1000.0)
    t_out = irregular_times(rng, 6.0, 1000.0)
    w = 2 * np.pi * f
    g = 10 ** (gain_db / 20)
    ref = 0.05 + a * np.sin(w * t_ref) + rng.normal(0, 0.01 * a, t_ref.size)
    # output with 2nd/3rd harmonics and 1 % noise, lagging by lag_deg
    out = (g * a * np.sin(w * t_out - np.radians(lag_deg))
           + 0.05 * g * a * np.sin(2 * w * t_out + 0.3) + 0.02 * g * a * np.sin(3 * w * t_out)
           + rng.normal(0, 0.01 * g * a, t_out.size))
    fr = fit_sine(t_ref, ref, f)
    fo = fit_sine(t_out, out, f, harmonics=5)
    assert abs(wrap_deg(phase_difference(fr, fo) - lag_deg)) < 0.1      # deg
    assert abs(amplitude_ratio_db(fr, fo) - gain_db) < 0.05              # dB
    assert fo.thd == pytest.approx(np.hypot(0.05, 0.02), abs=2e-3)


def test_frequency_estimate_on_irregular_samples():
    rng = np.random.default_rng(2)
    t = irregular_times(rng, 5.0, 500.0)
    y = np.sin(2 * np.pi * 3.21 * t + 1.0) + rng.normal(0, 0.05, t.size)
    assert estimate_frequency(t, y) == pytest.approx(3.21, rel=1e-4)


def test_thd_of_known_harmonics_and_nyquist_cap():
    t = np.arange(0, 2.0, 1e-3)
    amps = [1.0, 0.1, 0.05, 0.02]
    y = sum(a * np.sin(2 * np.pi * 5.0 * (k + 1) * t + 0.1 * k) for k, a in enumerate(amps))
    fit = fit_sine(t, y, 5.0, harmonics=6)
    assert fit.thd == pytest.approx(np.sqrt(0.1 ** 2 + 0.05 ** 2 + 0.02 ** 2), rel=1e-9)
    assert fit.amplitudes[4:] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert max_harmonics(t, 200.0, 10) == 2   # 0.9 · 500 Hz Nyquist / 200 Hz


def test_zero_crossing_flattening_sine_vs_dead_zone():
    t = np.arange(0, 4.0, 1e-4)
    x = np.sin(2 * np.pi * 1.0 * t)
    fit = fit_sine(t, x, 1.0, 5)
    assert abs(zero_crossing_flattening(t, x, fit)) < 1e-9
    # dead zone of half-width 0.2 (sin⁻¹ 0.2 ≈ 3.2 % of a period) is flat within ±2 %
    d = np.sign(x) * np.maximum(np.abs(x) - 0.2, 0.0)
    fd = fit_sine(t, d, 1.0, 5)
    assert zero_crossing_flattening(t, d, fd, window_fraction=0.02) == pytest.approx(1.0,
                                                                                     abs=1e-6)


def backlash(x, half_width):
    """Play element: output follows input with a gap of ±half_width (starts centred)."""
    y = np.empty_like(x)
    yk = x[0]
    for i, xi in enumerate(x):
        yk = min(max(yk, xi - half_width), xi + half_width)
        y[i] = yk
    return y


def backlash_describing_function(amplitude, half_width):
    r"""Analytic DF of backlash (slope 1, gap 2b), δ = b/A (Gelb & Vander Velde).

    Re N = ½ + [asin(1−2δ) + 2(1−2δ)√(δ(1−δ))]/π,  Im N = −4δ(1−δ)/π.
    """
    d = half_width / amplitude
    re = 0.5 + (np.arcsin(1 - 2 * d) + 2 * (1 - 2 * d) * np.sqrt(d * (1 - d))) / np.pi
    im = -4.0 * d * (1 - d) / np.pi
    return complex(re, im)


@pytest.mark.parametrize('ratio', [0.1, 0.4, 0.8])
def test_backlash_first_harmonic_matches_describing_function(ratio):
    f, a = 1.0, 1.0
    t = np.arange(0, 2.0, 5e-5)
    x = a * np.sin(2 * np.pi * f * t)
    y = backlash(x, ratio * a)
    sel = t >= 1.0   # skip the first period (initial gap position)
    fx = fit_sine(t[sel], x[sel], f)
    fy = fit_sine(t[sel], y[sel], f)
    n = backlash_describing_function(a, ratio * a)
    assert fy.amplitude / fx.amplitude == pytest.approx(abs(n), rel=1e-4)
    assert phase_difference(fx, fy) == pytest.approx(-np.degrees(np.angle(n)), abs=0.01)
