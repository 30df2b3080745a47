"""Servo-loop analysis of a setpoint/joint_states record: detect the waveform, compute figures.

One implementation shared by the offline tool (``analyze_bag``, whole record) and the
online analyzer (sliding window), so both report the same numbers on the same data.
"""

import numpy as np

from .limit_cycle import detect_limit_cycle
from .response import LoopResponse, SineResponse
from .sine import (amplitude_ratio_db, estimate_frequency, fit_sine, max_harmonics,
                   phase_difference, zero_crossing_flattening)
from .step import find_steps, step_metrics

__all__ = ['classify_setpoint', 'analyze_loop', 'sine_figures', 'active_part', 'window_cut']

# A sampled sine never repeats a value from one sample to the next, a step/square setpoint
# does almost always: this fraction of "unchanged" samples separates the two.
_FLAT_FRACTION = 0.9
# R² a single-harmonic fit must reach to call the setpoint sinusoidal (a chirp fails it).
_SINE_R2 = 0.99


def active_part(t, sp):
    """Drop a leading constant stretch (start_delay of setpoint_node) from the setpoint."""
    rng = float(np.ptp(sp)) if sp.size else 0.0
    if rng == 0.0:
        return t, sp
    moved = np.flatnonzero(np.abs(sp - sp[0]) > 1e-6 * rng)
    start = max(int(moved[0]) - 1, 0) if moved.size else 0
    return t[start:], sp[start:]


def classify_setpoint(t, setpoint, frequency=None):
    """Tell a constant, step (incl. square), sinusoidal or other setpoint apart.

    Parameters
    ----------
    t, setpoint : array_like
        Setpoint samples (s, rad).
    frequency : float, optional
        Known excitation frequency (Hz); estimated when omitted or ≤ 0.

    Returns
    -------
    tuple of (str, float)
        Waveform name (``'constant'``, ``'step'``, ``'sine'``, ``'other'``) and the
        frequency (Hz) for ``'sine'`` (NaN otherwise).
    """
    t = np.asarray(t, dtype=float)
    sp = np.asarray(setpoint, dtype=float)
    nan = float('nan')
    if sp.size < 2:
        return 'constant', nan
    rng = float(np.ptp(sp))
    if rng <= 1e-12 * max(1.0, float(np.max(np.abs(sp)))):
        return 'constant', nan
    d = np.abs(np.diff(sp))
    if np.any(d > 0.05 * rng) and np.mean(d <= 1e-9 * rng) > _FLAT_FRACTION:
        return 'step', nan
    ta, sa = active_part(t, sp)
    f = frequency if frequency and frequency > 0 else estimate_frequency(ta, sa)
    if not np.isfinite(f) or sa.size < 8:
        return 'other', nan
    fit = fit_sine(ta, sa, f)
    var = float(np.var(sa))
    r2 = 1.0 - fit.residual_rms ** 2 / var if var > 0 else 0.0
    return ('sine', float(f)) if r2 >= _SINE_R2 else ('other', nan)


def sine_figures(t_sp, sp, t_js, theta_o, frequency, theta_m=None, torque=None, ratio=None,
                 harmonics=10):
    """Phase lag, gain, across-gear lag, THD and flattening for a sinusoidal setpoint.

    The window is the overlap of setpoint and joint_states trimmed to a whole number of
    periods (ending at the latest common sample), so unmodelled content averages out.

    Parameters
    ----------
    t_sp, sp : array_like
        Setpoint stamps (s) and θ_ref (rad).
    t_js, theta_o : array_like
        joint_states stamps (s) and output angle θ_o (rad).
    frequency : float
        Excitation frequency (Hz).
    theta_m : array_like, optional
        Motor shaft angle θ_m (rad) at ``t_js``; θ_m/``ratio`` gives the across-gear lag.
    torque : array_like, optional
        Transmitted gear torque T_g (Nm) at ``t_js`` for THD and flattening.
    ratio : float, optional
        Gear ratio i (signed), θ_i = θ_m / i, of the gear that was recorded; there is no
        default gear: without it (None or 0) the across-gear lag is not computed.
    harmonics : int
        Harmonics in the output/torque fits (capped below Nyquist).

    Returns
    -------
    SineResponse or None
        None if the window holds less than one period or fewer than 8 samples of either
        stream (e.g. the two streams do not overlap in time).
    """
    t_sp, sp = np.asarray(t_sp, float), np.asarray(sp, float)
    t_js, theta_o = np.asarray(t_js, float), np.asarray(theta_o, float)
    if t_sp.size < 8 or t_js.size < 8 or not (frequency > 0 and np.isfinite(frequency)):
        return None
    t0 = max(t_sp.min(), t_js.min())
    t1 = min(t_sp.max(), t_js.max())
    n_per = np.floor((t1 - t0) * frequency + 1e-9)
    if n_per < 1:
        return None
    t0 = t1 - n_per / frequency
    s_sp = (t_sp >= t0) & (t_sp <= t1)
    s_js = (t_js >= t0) & (t_js <= t1)
    if np.count_nonzero(s_sp) < 8 or np.count_nonzero(s_js) < 8:
        return None
    # Below Nyquist, and no more harmonics than the samples can determine
    # (2 per harmonic, plus offset and fundamental): a sparse window (a stream
    # just starting, a gap) gets fewer harmonics, not an error.
    n_h = min(max_harmonics(t_js[s_js], frequency, harmonics),
              (np.count_nonzero(s_js) - 2) // 2)
    f_ref = fit_sine(t_sp[s_sp], sp[s_sp], frequency)
    f_out = fit_sine(t_js[s_js], theta_o[s_js], frequency, n_h)
    gear_lag = None
    if theta_m is not None and ratio is not None and ratio != 0:
        f_in = fit_sine(t_js[s_js], np.asarray(theta_m, float)[s_js] / ratio, frequency)
        gear_lag = phase_difference(f_in, f_out)
    thd_tq = flat_tq = None
    if torque is not None:
        tq = np.asarray(torque, float)[s_js]
        f_tq = fit_sine(t_js[s_js], tq, frequency, n_h)
        thd_tq = f_tq.thd
        flat_tq = zero_crossing_flattening(t_js[s_js], tq, f_tq)
    return SineResponse(
        frequency_hz=float(frequency), phase_lag_deg=phase_difference(f_ref, f_out),
        amplitude_ratio_db=amplitude_ratio_db(f_ref, f_out), gear_lag_deg=gear_lag,
        thd_output=f_out.thd, thd_torque=thd_tq, flattening_torque=flat_tq,
        reference_amplitude=f_ref.amplitude, output_amplitude=f_out.amplitude,
        periods=float(n_per), t_start=float(t0), t_end=float(t1),
        reference_samples=int(np.count_nonzero(s_sp)), output_samples=int(np.count_nonzero(s_js)))


def window_cut(sp_ns, js_ns, start_ns, end_ns, frequency):
    """Select the samples of a window that an analysis named by its stamps.

    analyzer_node's ``analyzer_node: analysis`` status names its last sine window by
    ``window_start_stamp`` and ``window_end_stamp`` (header stamps, ns).  Cut from a
    record by those stamps and passed to :func:`sine_figures`, the same samples give
    the same fit.  :func:`sine_figures` ends a window at the stream that ends first and
    keeps whole periods back from there, so the stream holding the end stamp is cut at
    it and the other one a tenth of a period later; both start a tenth of a period
    early.

    Parameters
    ----------
    sp_ns, js_ns : array_like of int
        Setpoint and joint_states header stamps (ns).
    start_ns, end_ns : int
        The window's first and last stamps (ns).
    frequency : float
        Excitation frequency (Hz).

    Returns
    -------
    (ndarray of bool, ndarray of bool)
        Masks of ``sp_ns`` and ``js_ns``.

    Examples
    --------
    A 20 MHz window (margin 5 ns) from 10 to 25 ns; joint_states holds the end stamp:

    >>> sp, js = window_cut([0, 10, 20, 30], [5, 15, 25, 35], 10, 25, 2e7)
    >>> sp.tolist(), js.tolist()
    ([False, True, True, True], [True, True, True, False])
    """
    sp_ns, js_ns = np.asarray(sp_ns, np.int64), np.asarray(js_ns, np.int64)
    margin = round(0.1e9 / frequency)
    lo = int(start_ns) - margin

    def cut(ns):
        end = int(end_ns) if np.any(ns == end_ns) else int(end_ns) + margin
        return (ns >= lo) & (ns <= end)
    return cut(sp_ns), cut(js_ns)


def analyze_loop(t_sp, sp, t_js, theta_o, theta_m=None, torque=None, ratio=None,
                 frequency=None, harmonics=10):
    """Analyse a record: detect the setpoint waveform and compute the matching figures.

    Parameters
    ----------
    t_sp, sp, t_js, theta_o, theta_m, torque, ratio, harmonics
        As in :func:`sine_figures`.
    frequency : float, optional
        Known excitation frequency (Hz); estimated from the setpoint when None or ≤ 0.

    Returns
    -------
    LoopResponse
        ``sine`` for a sinusoidal setpoint; ``steps`` (one per jump) and ``limit_cycle``
        (last constant stretch) for steps; ``limit_cycle`` alone for a constant setpoint.
    """
    t_sp, sp = np.asarray(t_sp, float), np.asarray(sp, float)
    t_js, theta_o = np.asarray(t_js, float), np.asarray(theta_o, float)
    if t_sp.size < 2 or t_js.size < 2:
        return LoopResponse(waveform='none')
    waveform, f = classify_setpoint(t_sp, sp, frequency)
    if waveform == 'sine':
        ta, sa = active_part(t_sp, sp)
        return LoopResponse(waveform='sine', sine=sine_figures(
            ta, sa, t_js, theta_o, f, theta_m=theta_m, torque=torque, ratio=ratio,
            harmonics=harmonics))
    if waveform == 'step':
        jumps = find_steps(t_sp, sp)
        steps = []
        bounds = [j[0] for j in jumps] + [float(t_js.max()) + 1.0]
        for (tj, _, after), t_next in zip(jumps, bounds[1:]):
            sel = (t_js >= tj) & (t_js < t_next)
            try:
                steps.append(step_metrics(t_js[sel], theta_o[sel], t_step=tj, target=after))
            except ValueError:
                continue  # too short a stretch or no motion: no figures for that jump
        last = jumps[-1] if jumps else None
        lc = None
        if last is not None:
            sel = t_js >= last[0]
            lc = detect_limit_cycle(t_js[sel], theta_o[sel], reference=last[2])
        return LoopResponse(waveform='step', steps=steps, limit_cycle=lc)
    if waveform == 'constant':
        return LoopResponse(waveform='constant',
                            limit_cycle=detect_limit_cycle(t_js, theta_o, reference=sp[-1]))
    return LoopResponse(waveform=waveform)
