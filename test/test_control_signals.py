"""Setpoint waveforms: every value and rate against its formula; named waveform codes."""

import math

import numpy as np
import pytest

from swg_actuator.control import signals
from swg_actuator.control.signals import signal_value, signal_vector, WAVEFORM_CODE, WAVEFORMS

A, F, OFF, T0 = 0.3, 2.0, -0.1, 0.25
F1, DUR = 12.0, 1.5
TIMES = np.linspace(T0 + 1e-3, T0 + 3.0, 157)    # across the chirp's end too


def sample(waveform, times=TIMES):
    s = signal_vector(waveform, amplitude=A, frequency=F, offset=OFF, start_delay=T0,
                      chirp_end_frequency=F1, chirp_duration=DUR)
    return np.array([signal_value(s, t) for t in times])


def test_every_waveform_has_a_named_code():
    assert list(WAVEFORM_CODE) == list(WAVEFORMS)
    assert sorted(WAVEFORM_CODE.values()) == list(range(len(WAVEFORMS)))
    for name in WAVEFORMS:
        assert getattr(signals, 'W_' + name.upper()) == WAVEFORM_CODE[name], name
        assert signal_vector(name)[signals.S_KIND] == WAVEFORM_CODE[name]


@pytest.mark.parametrize('waveform', WAVEFORMS)
def test_offset_and_zero_rate_before_the_start_delay(waveform):
    before = sample(waveform, np.linspace(0.0, T0 - 1e-9, 9))
    assert np.all(before[:, 0] == OFF) and np.all(before[:, 1] == 0.0)


def test_constant_is_the_offset():
    v = sample('constant')
    assert np.all(v[:, 0] == OFF) and np.all(v[:, 1] == 0.0)


def test_step_is_offset_plus_amplitude():
    v = sample('step')
    assert np.all(v[:, 0] == OFF + A) and np.all(v[:, 1] == 0.0)


def test_square_follows_the_sign_of_the_sine():
    v = sample('square')
    sgn = np.where(np.sin(2 * math.pi * F * (TIMES - T0)) >= 0.0, 1.0, -1.0)
    assert np.array_equal(v[:, 0], OFF + A * sgn)
    assert np.all(v[:, 1] == 0.0)


def test_sine_and_its_rate():
    v = sample('sine')
    w = 2 * math.pi * F
    tau = TIMES - T0
    np.testing.assert_allclose(v[:, 0], OFF + A * np.sin(w * tau), rtol=0, atol=1e-14)
    np.testing.assert_allclose(v[:, 1], A * w * np.cos(w * tau), rtol=0, atol=1e-13)


def test_chirp_phase_and_rate_then_constant_frequency_after_the_sweep():
    v = sample('chirp')
    tau = TIMES - T0
    phase = np.where(
        tau <= DUR,
        2 * math.pi * (F * tau + (F1 - F) * tau ** 2 / (2 * DUR)),
        2 * math.pi * (F * DUR + (F1 - F) * DUR / 2) + 2 * math.pi * F1 * (tau - DUR))
    inst = 2 * math.pi * np.where(tau <= DUR, F + (F1 - F) * tau / DUR, F1)
    np.testing.assert_allclose(v[:, 0], OFF + A * np.sin(phase), rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[:, 1], A * inst * np.cos(phase), rtol=0, atol=1e-10)


@pytest.mark.parametrize('waveform', ['sine', 'chirp'])
def test_rate_is_the_derivative_of_the_value(waveform):
    # Central difference of θ_ref against ω_ref (the rate is exact, not a difference).
    h = 1e-6
    t = TIMES[(TIMES > T0 + 0.01)]
    plus, minus, mid = sample(waveform, t + h), sample(waveform, t - h), sample(waveform, t)
    np.testing.assert_allclose((plus[:, 0] - minus[:, 0]) / (2 * h), mid[:, 1],
                               rtol=0, atol=1e-5 * A * 2 * math.pi * F1)


def test_unknown_waveform_and_bad_frequency_refused():
    with pytest.raises(ValueError, match="waveform = 'triangle' refused"):
        signal_vector('triangle')
    with pytest.raises(ValueError, match='frequency'):
        signal_vector('sine', frequency=0.0)
