"""Result objects of the response analysis: sine fits, step figures, limit cycles, latency.

Each result is a small frozen dataclass with ``as_dict()`` (JSON-ready, numbers only)
and, where a picture helps, ``plot(ax)`` so analysis and plotting stay close.
"""

from dataclasses import dataclass, field, fields
import math
from typing import List, Optional

import numpy as np

__all__ = [
    'SineFit', 'SineResponse', 'StepResponse', 'LimitCycleResponse', 'LatencyStats',
    'LoopResponse',
]


def _clean(value):
    """Turn numpy scalars/arrays and NaN into plain JSON-friendly Python values."""
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return None if not math.isfinite(value) else value
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return [_clean(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, 'as_dict'):
        return value.as_dict()
    return value


class _AsDict:
    """Mixin: ``as_dict()`` over the dataclass fields not marked ``metadata={'trace': True}``."""

    def as_dict(self):
        """Return the figures as a plain dict (traces used only for plotting are left out)."""
        return {f.name: _clean(getattr(self, f.name)) for f in fields(self)
                if not f.metadata.get('trace')}


def _trace():
    return field(default=None, repr=False, compare=False, metadata={'trace': True})


@dataclass(frozen=True)
class SineFit(_AsDict):
    r"""Least-squares fit of a sine and its harmonics to (possibly irregular) samples.

    The model is

    .. math:: y(t) = c_0 + \sum_{k=1}^{N} A_k \sin(k\omega t + \varphi_k),
              \quad \omega = 2\pi f

    with ``t`` in the caller's time base (s); phases therefore refer to ``t = 0``.

    Attributes
    ----------
    frequency : float
        Fundamental frequency f (Hz).
    offset : float
        Mean value :math:`c_0` (unit of y).
    amplitudes : ndarray, shape (N,)
        :math:`A_k` for k = 1..N (unit of y).
    phases : ndarray, shape (N,)
        :math:`\varphi_k` (rad).
    residual_rms : float
        RMS of the fit residual (unit of y).
    n_samples : int
        Number of samples used.
    t_start, t_end : float
        Time span of the samples (s).
    """

    frequency: float
    offset: float
    amplitudes: np.ndarray
    phases: np.ndarray
    residual_rms: float
    n_samples: int
    t_start: float
    t_end: float

    @property
    def amplitude(self):
        """Amplitude :math:`A_1` of the fundamental (unit of y)."""
        return float(self.amplitudes[0])

    @property
    def phase(self):
        r"""Phase :math:`\varphi_1` of the fundamental (rad)."""
        return float(self.phases[0])

    @property
    def thd(self):
        r"""Total harmonic distortion :math:`\sqrt{\sum_{k\ge2} A_k^2}/A_1` (ratio, not %)."""
        if self.amplitudes.size < 2 or self.amplitudes[0] == 0.0:
            return float('nan') if self.amplitudes[0] == 0.0 else 0.0
        return float(np.sqrt(np.sum(self.amplitudes[1:] ** 2)) / self.amplitudes[0])

    @property
    def periods(self):
        """Number of fundamental periods covered by the samples."""
        return (self.t_end - self.t_start) * self.frequency

    def evaluate(self, t, harmonics=None):
        """Evaluate the fitted model at times ``t`` (s), optionally only the first harmonics."""
        t = np.asarray(t, dtype=float)
        n = self.amplitudes.size if harmonics is None else min(harmonics, self.amplitudes.size)
        w = 2.0 * np.pi * self.frequency
        y = np.full_like(t, self.offset)
        for k in range(n):
            y += self.amplitudes[k] * np.sin((k + 1) * w * t + self.phases[k])
        return y

    def plot(self, ax, t=None, y=None, label='signal'):
        """Draw the samples (if given) and the fitted curve on a matplotlib axis."""
        tt = np.linspace(self.t_start, self.t_end, 2000) if t is None else np.asarray(t)
        if t is not None and y is not None:
            ax.plot(t, y, '.', ms=2, label=label)
        ax.plot(tt, self.evaluate(tt), '-', label=f'fit {self.frequency:.4g} Hz')
        ax.set_xlabel('t (s)')
        ax.legend()
        return ax


@dataclass(frozen=True)
class SineResponse(_AsDict):
    r"""Sinusoidal-excitation figures of the servo loop over one analysis window.

    Attributes
    ----------
    frequency_hz : float
        Excitation frequency (Hz).
    phase_lag_deg : float
        Setpoint → output phase lag (deg), positive when the output lags, in (−180, 180].
    amplitude_ratio_db : float
        :math:`20\log_{10}(A_o/A_{ref})` (dB).
    gear_lag_deg : float or None
        Across-gear lag of θ_o behind θ_m/i (deg), None without motor angle.
    thd_output : float
        THD of θ_o from harmonics 2..N (ratio).
    thd_torque : float or None
        THD of the transmitted torque T_g (ratio).
    flattening_torque : float or None
        Zero-crossing flattening of T_g (0 = sine, 1 = flat through zero), see
        :func:`swg_actuator.analysis.sine.zero_crossing_flattening`.
    reference_amplitude, output_amplitude : float
        Fundamental amplitudes of θ_ref and θ_o (rad).
    periods : float
        Number of excitation periods in the window.
    t_start, t_end : float
        Window (s, stamp time base).
    reference_samples, output_samples : int
        Setpoint and joint_states samples inside the window: two fits over one window
        agree to rounding only when these agree too (a recorder may hold samples that
        reached it after an online analysis ran).
    """

    frequency_hz: float
    phase_lag_deg: float
    amplitude_ratio_db: float
    gear_lag_deg: Optional[float]
    thd_output: float
    thd_torque: Optional[float]
    flattening_torque: Optional[float]
    reference_amplitude: float
    output_amplitude: float
    periods: float
    t_start: float
    t_end: float
    reference_samples: int = 0
    output_samples: int = 0


@dataclass(frozen=True)
class StepResponse(_AsDict):
    r"""Classical step-response figures (times relative to the step instant).

    Attributes
    ----------
    t_step : float
        Step instant (s).
    initial, target, final : float
        Output before the step, commanded value, and steady value (mean of the tail).
    rise_time : float
        10 %→90 % rise time of (final − initial) (s); NaN if not reached.
    overshoot_pct : float
        :math:`100\,(y_{peak}-y_{final})/(y_{final}-y_{initial})` (%), ≥ 0.
    settling_time : float
        Time after which |y − final| stays within ``band``·|final − initial| (s); NaN if
        it never settles inside the record.
    steady_state_error : float
        target − final (unit of y).
    band : float
        Settling band (fraction, 0.02 = 2 %).
    """

    t_step: float
    initial: float
    target: float
    final: float
    rise_time: float
    overshoot_pct: float
    settling_time: float
    steady_state_error: float
    band: float
    t: np.ndarray = _trace()
    y: np.ndarray = _trace()

    @property
    def settled(self):
        """True if the output settled inside the band before the record ended."""
        return math.isfinite(self.settling_time)

    def plot(self, ax):
        """Plot the step trace with the settling band and the figures in the legend."""
        if self.t is not None:
            ax.plot(self.t - self.t_step, self.y, label='output')
        span = abs(self.final - self.initial) * self.band
        ax.axhline(self.target, color='k', lw=0.8, ls='--', label='target')
        ax.axhspan(self.final - span, self.final + span, color='g', alpha=0.15,
                   label=f'{100 * self.band:.0f} % band')
        ax.set_xlabel('t − t_step (s)')
        ax.set_title(f'rise {self.rise_time * 1e3:.1f} ms, OS {self.overshoot_pct:.1f} %, '
                     f'settle {self.settling_time * 1e3:.1f} ms')
        ax.legend()
        return ax


@dataclass(frozen=True)
class LimitCycleResponse(_AsDict):
    """Sustained oscillation found while the setpoint is constant.

    Attributes
    ----------
    detected : bool
        True if a periodic, non-decaying oscillation above ``min_amplitude`` was found.
    amplitude : float
        Fundamental amplitude of the oscillation (unit of y, rad for θ_o).
    frequency : float
        Oscillation frequency (Hz); NaN when nothing periodic was found.
    cycles : float
        Number of cycles observed.
    sustain_ratio : float
        Amplitude in the second half of the record over the first half (1 = sustained).
    coherence : float
        Fraction of the signal variance explained by the fitted oscillation.
    """

    detected: bool
    amplitude: float
    frequency: float
    cycles: float
    sustain_ratio: float
    coherence: float


@dataclass(frozen=True)
class LatencyStats(_AsDict):
    """Statistics of time-stamp differences (ms).

    Attributes
    ----------
    n : int
        Number of pairs.
    mean_ms, std_ms, min_ms, p50_ms, p95_ms, p99_ms, max_ms : float
        Statistics of the differences (ms).
    """

    n: int
    mean_ms: float
    std_ms: float
    min_ms: float
    p50_ms: float
    p95_ms: float
    p99_ms: float
    max_ms: float


@dataclass(frozen=True)
class LoopResponse(_AsDict):
    """All figures of one analysis of a setpoint/joint_states record.

    Attributes
    ----------
    waveform : str
        Detected setpoint waveform: ``'sine'``, ``'step'``, ``'constant'`` or ``'other'``.
    sine : SineResponse or None
        Present for a sinusoidal setpoint.
    steps : list of StepResponse
        One per setpoint jump (empty otherwise).
    limit_cycle : LimitCycleResponse or None
        Oscillation check on the last constant-setpoint stretch (step or constant).
    """

    waveform: str
    sine: Optional[SineResponse] = None
    steps: List[StepResponse] = field(default_factory=list)
    limit_cycle: Optional[LimitCycleResponse] = None
