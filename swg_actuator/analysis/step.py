"""Step-response figures: 10–90 % rise time, overshoot, 2 % settling, steady-state error.

Definitions follow the classical control texts and are stated on :func:`step_metrics`.
"""

import numpy as np

from .response import StepResponse

__all__ = ['step_metrics', 'find_steps']


def _crossing_time(t, z, level, start=0):
    """First time at or after index ``start`` where ``z`` reaches ``level`` (linear interp)."""
    above = np.flatnonzero(z[start:] >= level)
    if above.size == 0:
        return float('nan')
    i = start + above[0]
    if i == 0 or z[i] == level:
        return float(t[i])
    z0, z1 = z[i - 1], z[i]
    return float(t[i - 1] + (level - z0) * (t[i] - t[i - 1]) / (z1 - z0))


def step_metrics(t, y, t_step=None, initial=None, target=None, band=0.02,
                 tail_fraction=0.1):
    r"""Classical figures of one step response.

    With :math:`y_0` the output before the step and :math:`y_\infty` the final value
    (mean of the last ``tail_fraction`` of the record), :math:`z = (y-y_0)/(y_\infty-y_0)`:

    * rise time :math:`t_{90} - t_{10}`, the first times z reaches 0.1 and 0.9
      (linear interpolation between samples);
    * overshoot :math:`100\,\max(0, \max z - 1)` in %;
    * settling time: the last instant with :math:`|z-1| > b` (b = ``band``), interpolated
      to the band edge, relative to the step; NaN if the tail itself is outside the band;
    * steady-state error :math:`y_{target} - y_\infty`.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Output samples (s, unit of y); only samples at or after ``t_step`` are used.
    t_step : float, optional
        Step instant (s); default ``t[0]``.
    initial : float, optional
        Output before the step; default the first sample at/after ``t_step``.
    target : float, optional
        Commanded final value; default the measured final value.
    band : float
        Settling band as a fraction of the step height (0.02 = 2 %).
    tail_fraction : float
        Fraction of the record averaged for the final value.

    Returns
    -------
    StepResponse

    Raises
    ------
    ValueError
        With fewer than 5 samples after the step or a zero step height.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 20, 200001)
    >>> r = step_metrics(t, 1 - np.exp(-t))
    >>> round(r.rise_time, 4), round(r.overshoot_pct, 3)
    (2.1972, 0.0)
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    t_step = float(t[0]) if t_step is None else float(t_step)
    sel = t >= t_step
    t, y = t[sel], y[sel]
    if t.size < 5:
        raise ValueError('need at least 5 samples after the step')
    y0 = float(y[0]) if initial is None else float(initial)
    n_tail = max(1, int(round(tail_fraction * t.size)))
    y_inf = float(np.mean(y[-n_tail:]))
    height = y_inf - y0
    if height == 0.0:
        raise ValueError('step height is zero')
    target = y_inf if target is None else float(target)
    z = (y - y0) / height
    t10 = _crossing_time(t, z, 0.1)
    t90 = _crossing_time(t, z, 0.9)
    overshoot = max(0.0, float(np.max(z)) - 1.0) * 100.0
    outside = np.flatnonzero(np.abs(z - 1.0) > band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] >= t.size - n_tail:
        settling = float('nan')
    else:
        i = outside[-1]
        # interpolate where |z − 1| comes back to the band edge between samples i, i+1
        e0, e1 = abs(z[i] - 1.0), abs(z[i + 1] - 1.0)
        frac = (e0 - band) / (e0 - e1) if e0 != e1 else 0.0
        settling = float(t[i] + frac * (t[i + 1] - t[i]) - t_step)
    return StepResponse(t_step=t_step, initial=y0, target=target, final=y_inf,
                        rise_time=t90 - t10, overshoot_pct=overshoot,
                        settling_time=settling, steady_state_error=target - y_inf,
                        band=band, t=t, y=y)


def find_steps(t, setpoint, rel_threshold=0.05):
    """Locate jumps of a piecewise-constant setpoint.

    A jump is a sample-to-sample change larger than ``rel_threshold`` times the
    setpoint's full range.

    Parameters
    ----------
    t, setpoint : array_like
        Setpoint samples (s, rad).
    rel_threshold : float
        Jump threshold relative to ``ptp(setpoint)``.

    Returns
    -------
    list of tuple
        ``(t_jump, value_before, value_after)`` per jump, in time order.
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(setpoint, dtype=float)
    rng = float(np.ptp(s)) if s.size else 0.0
    if rng == 0.0:
        return []
    d = np.diff(s)
    idx = np.flatnonzero(np.abs(d) > rel_threshold * rng)
    return [(float(t[i + 1]), float(s[i]), float(s[i + 1])) for i in idx]
