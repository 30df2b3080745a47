r"""Frequency responses as data: :class:`BodeData` and the chirp transfer estimate.

:func:`chirp_transfer` reduces one simulated chirp run to an empirical
H(j2πf) = Y(f)/U(f) (an H1 estimate averaged in log-spaced bands); the figures
of a chirp test (:mod:`swg_actuator.study.figures`) and the Bode curves of
:mod:`swg_actuator.study.bode` are both computed from it, so neither imports
the other.
"""

from dataclasses import dataclass, field
import math
from typing import Optional

import numpy as np

__all__ = ['BodeData', 'chirp_transfer']


@dataclass
class BodeData:
    """A frequency response: frequencies and complex gain.

    Attributes
    ----------
    frequency_hz : ndarray
        Frequencies (Hz).
    response : ndarray of complex
        H(j2πf); rad/rad closed loop, rad/(N·m) open loop.
    label : str
        Legend text.
    kind : str
        ``'closed_loop'`` or ``'open_loop'``.
    linear : BodeData, optional
        The linear analytic curve for the same parameters, for overlays.
    """

    frequency_hz: np.ndarray
    response: np.ndarray
    label: str = ''
    kind: str = 'closed_loop'
    linear: Optional['BodeData'] = field(default=None, repr=False)

    @property
    def magnitude_db(self) -> np.ndarray:
        """20·log10|H| (dB)."""
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """Unwrapped phase of H (deg), continued from the lowest frequency."""
        return np.degrees(np.unwrap(np.angle(self.response)))

    def bandwidth_hz(self) -> float:
        """First frequency where |H| falls 3 dB below its lowest-frequency value (Hz).

        Linear interpolation in log frequency; NaN if it never does.
        """
        m = self.magnitude_db
        if m.size < 2:
            return math.nan
        below = np.flatnonzero(m <= m[0] - 3.0)
        if below.size == 0:
            return math.nan
        k = below[0]
        if k == 0:
            return float(self.frequency_hz[0])
        lf = np.log10(self.frequency_hz[k - 1:k + 1])
        frac = (m[0] - 3.0 - m[k - 1]) / (m[k] - m[k - 1])
        return float(10.0 ** (lf[0] + frac * (lf[1] - lf[0])))

    def peak(self):
        """(peak magnitude above the lowest-frequency value in dB, its frequency in Hz)."""
        m = self.magnitude_db
        if m.size == 0:
            return math.nan, math.nan
        k = int(np.argmax(m))
        return float(m[k] - m[0]), float(self.frequency_hz[k])

    def plot(self, axes=None, style='o', **kw):
        """Draw magnitude and phase on two matplotlib axes (created if None).

        The linear analytic curve, if attached, is drawn as a line.
        """
        if axes is None:
            import matplotlib.pyplot as plt
            _, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
        ax_m, ax_p = axes
        ax_m.semilogx(self.frequency_hz, self.magnitude_db, style, ms=4,
                      label=self.label or 'simulation', **kw)
        ax_p.semilogx(self.frequency_hz, self.phase_deg, style, ms=4, **kw)
        if self.linear is not None:
            lin = self.linear
            ax_m.semilogx(lin.frequency_hz, lin.magnitude_db, '-', lw=1.2,
                          label=lin.label or 'linear two-mass')
            ax_p.semilogx(lin.frequency_hz, lin.phase_deg, '-', lw=1.2)
        unit = 'rad/rad' if self.kind == 'closed_loop' else 'rad/(N·m)'
        ax_m.set_ylabel(f'|H| (dB, {unit})')
        ax_p.set_ylabel('phase (deg)')
        ax_p.set_xlabel('frequency (Hz)')
        ax_m.grid(True, which='both', alpha=0.3)
        ax_p.grid(True, which='both', alpha=0.3)
        ax_m.legend()
        return axes


def chirp_transfer(traj, test, bands: int = 60) -> BodeData:
    r"""Empirical transfer function of a chirp run: :math:`H = Y(f)/U(f)`.

    U and Y are the FFTs of the input (setpoint or motor torque) and of θ_o over
    the sweep window, both detrended; the ratio is averaged in ``bands``
    log-spaced bands between the chirp's start and end frequencies (a chirp
    puts its energy there and nowhere else).

    Parameters
    ----------
    traj : Trajectory
        A simulated chirp run.
    test : TestCondition
        The chirp test that produced it.
    bands : int
        Number of log-spaced output points.
    """
    t = traj.t
    t0 = test.start_delay
    t1 = t0 + test.chirp_duration
    sel = (t >= t0) & (t <= t1)
    u = traj.setpoint[sel]
    y = traj.output_angle[sel]
    tt = t[sel]
    if tt.size < 16:
        return BodeData(np.zeros(0), np.zeros(0, complex), 'chirp', test.mode)
    # Remove offsets and linear drift (open loop: the rigid-body motion) before the FFT.
    u = u - np.polyval(np.polyfit(tt - t0, u, 1), tt - t0)
    y = y - np.polyval(np.polyfit(tt - t0, y, 1), tt - t0)
    dt = float(np.median(np.diff(tt)))
    uf = np.fft.rfft(u)
    yf = np.fft.rfft(y)
    freqs = np.fft.rfftfreq(tt.size, dt)
    f_lo = min(test.frequency, test.chirp_end_frequency)
    f_hi = max(test.frequency, test.chirp_end_frequency)
    # Stay clear of the sweep ends, where the finite window leaks.
    edges = np.logspace(np.log10(f_lo * 1.1), np.log10(f_hi * 0.9), bands + 1)
    fc, hc = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (freqs >= a) & (freqs < b)
        if not np.any(m):
            continue
        # H1 estimate over the band: Σ Y U* / Σ |U|².
        hc.append(np.sum(yf[m] * np.conj(uf[m])) / np.sum(np.abs(uf[m]) ** 2))
        fc.append(math.sqrt(a * b))
    return BodeData(np.array(fc), np.array(hc), 'simulation (chirp)', test.mode)
