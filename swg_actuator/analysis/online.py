"""Streaming analyzer: feed samples one at a time, get the offline figures over a sliding window.

There is one implementation of the figures (:mod:`swg_actuator.analysis.loop`); this
object only keeps ring buffers of the last samples and runs it over the last
``window_periods`` excitation periods.
"""

import numpy as np

from .loop import analyze_loop, classify_setpoint

__all__ = ['RingBuffer', 'OnlineAnalyzer', 'DEFAULT_WINDOW_PERIODS']

#: Sliding-window length in excitation periods (analyzer_node's ``window_periods``).
DEFAULT_WINDOW_PERIODS = 5.0


class RingBuffer:
    """Fixed-capacity ring of float rows (time first), O(1) append, bounded memory.

    Parameters
    ----------
    capacity : int
        Number of rows kept; the oldest are overwritten.
    width : int
        Columns per row (column 0 is the time stamp in s, non-decreasing).
    """

    def __init__(self, capacity, width):
        self._data = np.full((int(capacity), int(width)), np.nan)
        self._n = 0          # rows ever written

    def __len__(self):
        return min(self._n, self._data.shape[0])

    def append(self, *row):
        """Append one row ``(t, v1, ...)``."""
        self._data[self._n % self._data.shape[0]] = row
        self._n += 1

    def window(self, seconds=None):
        """Rows with ``t ≥ t_last − seconds`` (all rows if None), oldest first (a copy)."""
        cap = self._data.shape[0]
        n = len(self)
        if n == 0:
            return self._data[:0].copy()
        start = (self._n - n) % cap
        if start + n <= cap:
            rows = self._data[start:start + n].copy()
        else:
            rows = np.concatenate([self._data[start:], self._data[:(start + n) % cap]])
        if seconds is not None:
            rows = rows[np.searchsorted(rows[:, 0], rows[-1, 0] - seconds, side='left'):]
        return rows


class OnlineAnalyzer:
    """Sliding-window servo-loop analyzer fed from ``setpoint`` and ``joint_states``.

    Parameters
    ----------
    window_periods : float
        Window length in excitation periods for a sinusoidal setpoint.
    excitation_frequency : float
        Known excitation frequency (Hz); 0 = estimate it from the buffered setpoint.
    ratio : float, optional
        Gear ratio i of the analysed gear, for the across-gear lag (θ_m / i vs θ_o); the
        caller knows it (no default gear): None until known, and then no across-gear lag.
    buffer_seconds : float
        History kept for frequency estimation and non-sine waveforms (s).
    max_rate : float
        Highest expected sample rate (Hz); sizes the ring buffers.
    harmonics : int
        Harmonics used for THD.

    Examples
    --------
    >>> import numpy as np
    >>> a = OnlineAnalyzer(window_periods=4, excitation_frequency=2.0, ratio=80.0)
    >>> for t in np.arange(0.0, 3.0, 1e-3):
    ...     a.add_setpoint(t, np.sin(4 * np.pi * t))
    ...     a.add_state(t, 80 * np.sin(4 * np.pi * t - 0.1), np.sin(4 * np.pi * t - 0.1))
    >>> round(a.update().sine.phase_lag_deg, 3)
    5.73
    """

    def __init__(self, window_periods=DEFAULT_WINDOW_PERIODS, excitation_frequency=0.0, ratio=None,
                 buffer_seconds=30.0, max_rate=2000.0, harmonics=10):
        cap = int(buffer_seconds * max_rate) + 16
        self.window_periods = float(window_periods)
        self.excitation_frequency = float(excitation_frequency)
        self.ratio = None if ratio is None else float(ratio)
        self.buffer_seconds = float(buffer_seconds)
        self.harmonics = int(harmonics)
        self._sp = RingBuffer(cap, 2)
        self._js = RingBuffer(cap, 4)
        self.estimated_frequency = float('nan')
        self.last = None

    def add_setpoint(self, t, theta_ref):
        """Add one setpoint sample: stamp (s) and θ_ref (rad)."""
        self._sp.append(t, theta_ref)

    def add_state(self, t, theta_m, theta_o, torque=float('nan')):
        """Add one joint_states sample: stamp (s), θ_m (rad), θ_o (rad), T_g (Nm)."""
        self._js.append(t, theta_m, theta_o, torque)

    def frequency(self):
        """Excitation frequency in use (Hz): the configured one, else the estimate."""
        if self.excitation_frequency > 0:
            return self.excitation_frequency
        sp = self._sp.window()
        if len(sp) < 16:
            return float('nan')
        waveform, f = classify_setpoint(sp[:, 0], sp[:, 1])
        self.estimated_frequency = f if waveform == 'sine' else float('nan')
        return self.estimated_frequency

    def update(self):
        """Run the offline analysis over the current window.

        Returns
        -------
        LoopResponse or None
            None until both streams hold samples.
        """
        if len(self._sp) < 8 or len(self._js) < 8:
            return None
        f = self.frequency()
        seconds = self.window_periods / f if np.isfinite(f) and f > 0 else None
        # a little extra so that trimming to whole periods still finds window_periods
        sp = self._sp.window(None if seconds is None else seconds * 1.05)
        js = self._js.window(None if seconds is None else seconds * 1.05)
        torque = js[:, 3] if np.all(np.isfinite(js[:, 3])) else None
        self.last = analyze_loop(sp[:, 0], sp[:, 1], js[:, 0], js[:, 2], theta_m=js[:, 1],
                                 torque=torque, ratio=self.ratio,
                                 frequency=f if np.isfinite(f) else None,
                                 harmonics=self.harmonics)
        return self.last
