r"""Study-specific signal figures that :mod:`swg_actuator.analysis` does not provide.

Only one is needed: the natural frequency and damping ratio of a *decaying*
oscillation (free vibration of the mesh mode).  ``analysis`` estimates the
frequency of sustained signals (:func:`~swg_actuator.analysis.sine.estimate_frequency`)
but has no decay fit, and the damped frequency alone is not the natural
frequency: for a mode :math:`\lambda = -\sigma \pm j\omega_d`

.. math:: \omega_n = |\lambda| = \sqrt{\omega_d^2 + \sigma^2},
          \qquad \zeta = \sigma / \omega_n .
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import least_squares

from swg_actuator.analysis.sine import estimate_frequency

__all__ = ['DampedOscillation', 'fit_damped_oscillation']


@dataclass(frozen=True)
class DampedOscillation:
    r"""Fit of :math:`y = c + A e^{-\sigma t}\sin(\omega_d t + \varphi)`.

    Attributes
    ----------
    natural_frequency_hz : float
        :math:`\omega_n/2\pi` (Hz).
    damped_frequency_hz : float
        :math:`\omega_d/2\pi` (Hz).
    damping_ratio : float
        :math:`\zeta = \sigma/\omega_n` (1).
    decay_rate : float
        :math:`\sigma` (1/s).
    amplitude : float
        Initial amplitude A (unit of y).
    residual_rms : float
        RMS fit residual (unit of y).
    """

    natural_frequency_hz: float
    damped_frequency_hz: float
    damping_ratio: float
    decay_rate: float
    amplitude: float
    residual_rms: float


def fit_damped_oscillation(t, y):
    r"""Fit one exponentially decaying sinusoid plus offset (nonlinear least squares).

    The start frequency comes from :func:`~swg_actuator.analysis.sine.estimate_frequency`
    on the record; the start decay rate from the ratio of the RMS of the two halves,
    :math:`\sigma_0 = \ln(r_1/r_2)/(T/2)`.  Then ``scipy.optimize.least_squares`` fits
    (c, A, σ, ω_d, φ).

    Parameters
    ----------
    t, y : array_like
        Samples (s, any unit); time is taken relative to ``t[0]``.

    Returns
    -------
    DampedOscillation
        All NaN if the record is too short or has no oscillation.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    nan = DampedOscillation(*([float('nan')] * 6))
    if t.size < 16 or np.ptp(y) == 0.0:
        return nan
    tt = t - t[0]
    f0 = estimate_frequency(tt, y - np.mean(y))
    if not np.isfinite(f0) or f0 <= 0:
        return nan
    half = tt.size // 2
    y0 = y - y[-max(1, tt.size // 10):].mean()
    r1 = float(np.sqrt(np.mean(y0[:half] ** 2)))
    r2 = float(np.sqrt(np.mean(y0[half:] ** 2)))
    span = tt[-1]
    sigma0 = math.log(r1 / r2) / (0.5 * span) if r1 > 0 and r2 > 0 and r1 > r2 else 0.0
    w0 = 2.0 * math.pi * f0

    def model(p):
        c, a, s, w, ph = p
        return c + a * np.exp(-s * tt) * np.sin(w * tt + ph)

    def resid(p):
        return model(p) - y

    # Start phase/amplitude from a linear fit of the first cycles at (w0, sigma0).
    env = np.exp(-sigma0 * tt)
    design = np.column_stack([np.ones_like(tt), env * np.sin(w0 * tt), env * np.cos(w0 * tt)])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    a0 = math.hypot(coef[1], coef[2])
    ph0 = math.atan2(coef[2], coef[1])
    sol = least_squares(resid, [coef[0], a0, sigma0, w0, ph0], method='lm',
                        x_scale=[max(abs(coef[0]), a0, 1e-12), max(a0, 1e-12),
                                 max(sigma0, 1.0), w0, 1.0])
    c, a, s, w, ph = sol.x
    w = abs(w)
    wn = math.hypot(w, s)
    return DampedOscillation(
        natural_frequency_hz=wn / (2.0 * math.pi), damped_frequency_hz=w / (2.0 * math.pi),
        damping_ratio=s / wn if wn > 0 else float('nan'), decay_rate=float(s),
        amplitude=float(abs(a)), residual_rms=float(np.sqrt(np.mean(sol.fun ** 2))))
