"""Least-squares sine analysis on irregular samples: fit, frequency, lag, gain, THD.

All functions take time stamps in seconds (any origin, any spacing) and plain arrays;
phases come back in the conventions stated on each function.
"""

import numpy as np
from scipy.optimize import minimize_scalar

from .response import SineFit

__all__ = [
    'fit_sine', 'estimate_frequency', 'phase_difference', 'amplitude_ratio_db',
    'zero_crossing_flattening', 'wrap_deg', 'max_harmonics',
]


def _as_arrays(t, y):
    t = np.asarray(t, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if t.shape != y.shape:
        raise ValueError(f't and y differ in length ({t.size} vs {y.size})')
    ok = np.isfinite(t) & np.isfinite(y)
    return t[ok], y[ok]


def max_harmonics(t, frequency, requested=10):
    r"""Largest harmonic count ≤ ``requested`` whose top harmonic stays below Nyquist.

    The Nyquist limit of irregular samples is taken from the median spacing,
    :math:`f_N = 1/(2\,\mathrm{median}(\Delta t))`.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 3 or frequency <= 0:
        return 1
    f_nyq = 0.5 / float(np.median(np.diff(np.sort(t))))
    return int(max(1, min(requested, np.floor(0.9 * f_nyq / frequency))))


def fit_sine(t, y, frequency, harmonics=1):
    r"""Fit offset, fundamental and harmonics at a known frequency by linear least squares.

    Each harmonic k is written as :math:`a_k\cos k\omega t + b_k\sin k\omega t`, which is
    linear in the unknowns, so one ``lstsq`` solves the fit for any sample spacing. Then

    .. math:: A_k = \sqrt{a_k^2+b_k^2},\qquad \varphi_k = \operatorname{atan2}(a_k, b_k)

    because :math:`A\sin(x+\varphi) = A\sin\varphi\cos x + A\cos\varphi\sin x`.
    Time is centred on the window before building the regressors (better conditioning)
    and the phases are shifted back to the caller's ``t = 0`` afterwards.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), irregular spacing allowed.
    y : array_like, shape (n,)
        Samples.
    frequency : float
        Fundamental frequency f (Hz), > 0.
    harmonics : int
        Number N of harmonics in the model (1 = fundamental only).

    Returns
    -------
    SineFit

    Raises
    ------
    ValueError
        If fewer than 2N+2 finite samples are given or ``frequency`` ≤ 0.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 2.0, 2001)
    >>> fit = fit_sine(t, 0.5 + 2.0 * np.sin(2 * np.pi * 3.0 * t + 0.3), 3.0)
    >>> round(fit.amplitude, 6), round(fit.phase, 6), round(fit.offset, 6)
    (2.0, 0.3, 0.5)
    """
    t, y = _as_arrays(t, y)
    if frequency <= 0 or not np.isfinite(frequency):
        raise ValueError(f'frequency must be > 0 Hz, got {frequency}')
    n_h = int(harmonics)
    if t.size < 2 * n_h + 2:
        raise ValueError(f'need at least {2 * n_h + 2} samples for {n_h} harmonics, '
                         f'got {t.size}')
    w = 2.0 * np.pi * frequency
    t0 = 0.5 * (t[0] + t[-1])
    tc = t - t0
    cols = [np.ones_like(tc)]
    for k in range(1, n_h + 1):
        cols.append(np.cos(k * w * tc))
        cols.append(np.sin(k * w * tc))
    design = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    a = coef[1::2]
    b = coef[2::2]
    amps = np.hypot(a, b)
    k = np.arange(1, n_h + 1)
    # phase at t = 0 of the caller: sin(kω(t − t0) + φc) = sin(kωt + φc − kωt0)
    phases = np.angle(np.exp(1j * (np.arctan2(a, b) - k * w * t0)))
    return SineFit(frequency=float(frequency), offset=float(coef[0]), amplitudes=amps,
                   phases=phases, residual_rms=float(np.sqrt(np.mean(resid ** 2))),
                   n_samples=int(t.size), t_start=float(t.min()), t_end=float(t.max()))


def estimate_frequency(t, y, f_min=None, f_max=None):
    """Estimate the dominant frequency of irregularly sampled data (Hz).

    A coarse peak comes from the FFT of the data linearly resampled on a uniform grid
    (zero-padded 4×); it is then refined by minimising the residual of the single-harmonic
    least-squares fit of :func:`fit_sine` over ±1 coarse bin, which works on the original
    irregular samples and is not limited to the FFT bin width.

    Parameters
    ----------
    t, y : array_like
        Samples (s, any unit).
    f_min, f_max : float, optional
        Search band (Hz). Defaults: one period over the record, and the Nyquist frequency
        of the median spacing.

    Returns
    -------
    float
        Frequency (Hz); NaN if the data are constant or too short.
    """
    t, y = _as_arrays(t, y)
    if t.size < 8 or np.ptp(y) == 0.0:
        return float('nan')
    order = np.argsort(t)
    t, y = t[order], y[order]
    span = t[-1] - t[0]
    dt = float(np.median(np.diff(t)))
    if span <= 0 or dt <= 0:
        return float('nan')
    f_lo = 1.0 / span if f_min is None else f_min
    f_hi = 0.5 / dt if f_max is None else f_max
    n = int(min(max(span / dt, 8), 2 ** 20))
    tu = np.linspace(t[0], t[-1], n)
    yu = np.interp(tu, t, y)
    yu = (yu - yu.mean()) * np.hanning(n)
    nfft = 1 << int(np.ceil(np.log2(4 * n)))
    spec = np.abs(np.fft.rfft(yu, nfft))
    freqs = np.fft.rfftfreq(nfft, d=(tu[1] - tu[0]))
    band = (freqs >= f_lo * 0.999) & (freqs <= f_hi)
    if not np.any(band):
        return float('nan')
    idx = np.flatnonzero(band)[np.argmax(spec[band])]
    f0 = freqs[idx]
    df = freqs[1] - freqs[0]

    def cost(f):
        return fit_sine(t, y, f).residual_rms

    lo, hi = max(f0 - 1.5 * df, 0.5 * f0, 1e-9), f0 + 1.5 * df
    res = minimize_scalar(cost, bounds=(lo, hi), method='bounded',
                          options={'xatol': 1e-7 * f0})
    return float(res.x) if res.success else float(f0)


def wrap_deg(angle):
    """Wrap an angle in degrees to (−180, 180]."""
    a = (np.asarray(angle, dtype=float) + 180.0) % 360.0 - 180.0
    a = np.where(a == -180.0, 180.0, a)
    return float(a) if np.ndim(a) == 0 else a


def phase_difference(fit_ref, fit_out):
    r"""Lag of ``fit_out`` behind ``fit_ref`` in degrees, positive when the output lags.

    With :math:`y_{ref} = A\sin(\omega t + \varphi_r)` and
    :math:`y_{out} = B\sin(\omega t + \varphi_o)` (same ω, same time origin), the lag is
    :math:`\varphi_r - \varphi_o`, wrapped to (−180°, 180°].
    """
    if not np.isclose(fit_ref.frequency, fit_out.frequency, rtol=1e-9):
        raise ValueError('phase difference needs fits at the same frequency')
    return wrap_deg(np.degrees(fit_ref.phase - fit_out.phase))


def amplitude_ratio_db(fit_ref, fit_out):
    r"""Fundamental amplitude ratio :math:`20\log_{10}(B/A)` in dB."""
    if fit_ref.amplitude == 0.0:
        return float('nan')
    return float(20.0 * np.log10(fit_out.amplitude / fit_ref.amplitude))


def zero_crossing_flattening(t, y, fit, window_fraction=0.02):
    r"""Flattening of a signal where its fundamental crosses its mean (0 = sine, 1 = flat).

    Around every crossing time :math:`t_z` of the fitted fundamental
    (:math:`\omega t_z + \varphi_1 = n\pi`) a straight line is fitted to the samples with
    :math:`|t-t_z| \le w`, :math:`w` = ``window_fraction`` · period. Its slope :math:`s_n`
    is compared with the slope :math:`\hat s_n` of the same line fit applied to the
    fundamental alone at the same sample times (≈ :math:`(-1)^n A_1\omega`; fitting both
    the same way removes the chord-vs-tangent bias of the window):

    .. math:: F = 1 - \frac{1}{M}\sum_n \frac{s_n}{\hat s_n}

    A backlash dead zone holds the transmitted torque at zero while the teeth cross the
    gap, which is exactly a flat segment through zero; harmonics alone (THD) do not say
    where the distortion sits, this figure does.

    Parameters
    ----------
    t, y : array_like
        Samples (s, any unit).
    fit : SineFit
        Fit of the same samples (gives ω, φ₁, A₁).
    window_fraction : float
        Half-width of the local window as a fraction of the period.

    Returns
    -------
    float
        F; NaN if no crossing has enough samples (≥ 3) in its window.
    """
    t, y = _as_arrays(t, y)
    w = 2.0 * np.pi * fit.frequency
    if fit.amplitude == 0.0 or t.size < 3:
        return float('nan')
    half = window_fraction / fit.frequency
    n_lo = int(np.ceil((w * (t.min() + half) + fit.phase) / np.pi))
    n_hi = int(np.floor((w * (t.max() - half) + fit.phase) / np.pi))
    ratios = []
    for n in range(n_lo, n_hi + 1):
        tz = (n * np.pi - fit.phase) / w
        sel = np.abs(t - tz) <= half
        if np.count_nonzero(sel) < 3:
            continue
        tt = t[sel] - tz
        fundamental = fit.amplitude * np.sin(w * t[sel] + fit.phase)
        ratios.append(np.polyfit(tt, y[sel], 1)[0] / np.polyfit(tt, fundamental, 1)[0])
    if not ratios:
        return float('nan')
    return float(1.0 - np.mean(ratios))
