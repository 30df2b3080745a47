"""Limit-cycle detection: sustained vs decaying oscillation vs noise."""

import numpy as np

from swg_actuator.analysis.limit_cycle import detect_limit_cycle


def test_sustained_cycle_detected_with_amplitude_and_frequency():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 5, 5000))
    y = 0.1 + 2e-4 * np.sin(2 * np.pi * 7.3 * t) + rng.normal(0, 2e-5, t.size)
    r = detect_limit_cycle(t, y, reference=0.1, min_amplitude=1e-5)
    assert r.detected
    assert abs(r.amplitude - 2e-4) < 5e-6
    assert abs(r.frequency - 7.3) < 0.01
    assert r.sustain_ratio > 0.95


def test_decaying_oscillation_and_noise_are_not_cycles():
    rng = np.random.default_rng(4)
    t = np.linspace(0, 5, 5000)
    decaying = 1e-3 * np.exp(-1.5 * t) * np.sin(2 * np.pi * 5 * t)
    r = detect_limit_cycle(t, decaying, min_amplitude=1e-6)
    assert not r.detected and r.sustain_ratio < 0.3
    noise = rng.normal(0, 1e-4, t.size)
    assert not detect_limit_cycle(t, noise, min_amplitude=1e-6).detected
    assert not detect_limit_cycle(t, np.zeros_like(t)).detected
