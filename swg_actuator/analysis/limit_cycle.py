"""Limit-cycle detection: a sustained oscillation of the output while the setpoint is constant.

Backlash inside a position loop with integral action hunts across the dead zone; this
module says whether such a cycle is present, and its amplitude and frequency.
"""

import numpy as np

from .response import LimitCycleResponse
from .sine import estimate_frequency, fit_sine

__all__ = ['detect_limit_cycle']


def detect_limit_cycle(t, y, reference=None, min_amplitude=1e-5, min_cycles=3.0,
                       skip_fraction=0.3, min_coherence=0.5, min_sustain=0.7):
    r"""Detect a sustained periodic oscillation in ``y`` (minus a constant ``reference``).

    The first ``skip_fraction`` of the record is dropped (transient of the last setpoint
    change), the rest is detrended and its dominant frequency estimated
    (:func:`~swg_actuator.analysis.sine.estimate_frequency`). A single-harmonic fit at that
    frequency gives the amplitude :math:`A` and the coherence
    :math:`1 - \sigma^2_{resid}/\sigma^2_y`; fits on the two halves give the sustain ratio
    :math:`A_{2nd}/A_{1st}` (a decaying transient has a ratio well below 1).

    A cycle is *detected* when :math:`A \ge` ``min_amplitude``, at least ``min_cycles``
    periods fit in the record, coherence ≥ ``min_coherence`` (periodic, not noise) and the
    sustain ratio ≥ ``min_sustain``.

    Parameters
    ----------
    t, y : array_like
        Output samples (s, rad).
    reference : float or array_like, optional
        Constant setpoint subtracted before the analysis.
    min_amplitude : float
        Smallest amplitude reported as a cycle (unit of y).
    min_cycles, skip_fraction, min_coherence, min_sustain : float
        Detection thresholds as described above.

    Returns
    -------
    LimitCycleResponse
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(y, dtype=float) - (0.0 if reference is None else np.asarray(reference))
    none = LimitCycleResponse(False, 0.0, float('nan'), 0.0, float('nan'), 0.0)
    if t.size < 16:
        return none
    keep = t >= t[0] + skip_fraction * (t[-1] - t[0])
    t, e = t[keep], e[keep]
    if t.size < 16 or np.ptp(e) == 0.0:
        return none
    e = e - np.polyval(np.polyfit(t - t[0], e, 1), t - t[0])
    f = estimate_frequency(t, e)
    if not np.isfinite(f) or f <= 0:
        return none
    fit = fit_sine(t, e, f)
    var = float(np.var(e))
    coherence = 1.0 - fit.residual_rms ** 2 / var if var > 0 else 0.0
    cycles = (t[-1] - t[0]) * f
    mid = 0.5 * (t[0] + t[-1])
    first, second = t < mid, t >= mid
    if np.count_nonzero(first) > 4 and np.count_nonzero(second) > 4:
        a1 = fit_sine(t[first], e[first], f).amplitude
        a2 = fit_sine(t[second], e[second], f).amplitude
        sustain = a2 / a1 if a1 > 0 else float('nan')
    else:
        sustain = float('nan')
    detected = bool(fit.amplitude >= min_amplitude and cycles >= min_cycles
                    and coherence >= min_coherence and np.isfinite(sustain)
                    and sustain >= min_sustain)
    return LimitCycleResponse(detected=detected, amplitude=fit.amplitude, frequency=f,
                              cycles=float(cycles), sustain_ratio=float(sustain),
                              coherence=float(coherence))
