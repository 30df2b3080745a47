"""Run the online analyzer on its own thread, fed by another thread without waiting.

analyzer_node's recorder thread must never wait for an analysis (0.7–1.0 s over a long
window under load): it only appends samples to a bounded queue; the worker thread
moves them into the :class:`~swg_actuator.analysis.online.OnlineAnalyzer` and runs
it when asked, so neither the recorder nor the executor (parameter services) is held.
"""

from collections import deque
import threading
import time
from typing import Callable, NamedTuple, Optional

from .online import OnlineAnalyzer

__all__ = ['AnalysisOutcome', 'AnalysisWorker']


class AnalysisOutcome(NamedTuple):
    """One analysis run: the result (None while waiting for data) or why it failed.

    The result's times are seconds after ``stamp0_ns``, the header stamp (ns) of the first
    sample the worker took (None before any): stamp of t = ``stamp0_ns`` + t·1e9.
    """

    result: object
    failure: str
    elapsed_s: float
    failures: int
    stamp0_ns: Optional[int] = None


class AnalysisWorker:
    """An :class:`OnlineAnalyzer` behind a queue, run on a worker thread.

    Parameters
    ----------
    analyzer : OnlineAnalyzer
        The analyzer (touched only by the worker thread once started).
    on_outcome : callable(AnalysisOutcome)
        Called on the worker thread after each run (publish from there).
    backlog : int
        Samples queued at most between two runs; older ones are dropped first (they
        would fall out of the analysis window anyway).  Bounds the memory when the
        analysis cannot keep up.

    Examples
    --------
    >>> import numpy as np
    >>> w = AnalysisWorker(OnlineAnalyzer(window_periods=4, excitation_frequency=2.0))
    >>> for k in range(3000):
    ...     t = k * 1e-3
    ...     w.add_setpoint(k * 1_000_000, np.sin(4 * np.pi * t))
    ...     w.add_state(k * 1_000_000, 80 * np.sin(4 * np.pi * t - 0.1),
    ...                 np.sin(4 * np.pi * t - 0.1))
    >>> round(w.run_once().result.sine.phase_lag_deg, 3)
    5.73
    """

    def __init__(self, analyzer: OnlineAnalyzer,
                 on_outcome: Optional[Callable[[AnalysisOutcome], None]] = None,
                 backlog: int = 120_000):
        self.analyzer = analyzer
        self._on_outcome = on_outcome or (lambda outcome: None)
        self._queue = deque(maxlen=int(backlog))
        self._settings = {}
        self._t0_ns = None
        self.failures = 0
        self._wake = threading.Event()
        self._running = False
        self._thread = None

    # -- producer side (any thread; deque.append is atomic) -------------------------------
    def add_setpoint(self, stamp_ns: int, theta_ref: float) -> None:
        """Queue a setpoint sample: header stamp (ns), θ_ref (rad)."""
        self._queue.append((stamp_ns, theta_ref))

    def add_state(self, stamp_ns: int, theta_m: float, theta_o: float,
                  torque: float = float('nan')) -> None:
        """Queue a joint_states sample: stamp (ns), θ_m, θ_o (rad), T_g (N·m)."""
        self._queue.append((stamp_ns, theta_m, theta_o, torque))

    def configure(self, **settings) -> None:
        """Change analyzer attributes (``window_periods=…``) before the next run."""
        self._settings = {**self._settings, **settings}

    def request(self) -> None:
        """Ask for one run (non-blocking; runs requested while busy merge into one)."""
        self._wake.set()

    # -- worker side ----------------------------------------------------------------------
    def _drain(self) -> None:
        a, q = self.analyzer, self._queue
        for _ in range(len(q)):
            item = q.popleft()
            if self._t0_ns is None:
                self._t0_ns = item[0]
            t = (item[0] - self._t0_ns) * 1e-9   # relative seconds: full float resolution
            if len(item) == 2:
                a.add_setpoint(t, item[1])
            else:
                a.add_state(t, *item[1:])

    def run_once(self) -> AnalysisOutcome:
        """Move the queued samples into the analyzer and run it (worker thread or tests)."""
        start = time.perf_counter()
        settings, self._settings = self._settings, {}
        for name, value in settings.items():
            setattr(self.analyzer, name, float(value))
        self._drain()
        try:
            result, failure = self.analyzer.update(), ''
        except Exception as exc:  # noqa: BLE001 - a window it cannot use is reported
            result, failure = None, f'{type(exc).__name__}: {exc}'
            self.failures += 1
        return AnalysisOutcome(result, failure, time.perf_counter() - start, self.failures,
                               self._t0_ns)

    def start(self) -> None:
        """Start the worker thread."""
        self._running = True
        self._thread = threading.Thread(target=self._run, name='analysis', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the worker to end and wait up to ``timeout`` s (a run in progress finishes)."""
        self._running = False
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        while self._running:
            self._wake.wait(0.5)
            if not self._running:
                return
            if self._wake.is_set():
                self._wake.clear()
                self._on_outcome(self.run_once())
            elif len(self._queue) > self._queue.maxlen // 2:
                self._drain()                  # no run asked for a while: keep up
