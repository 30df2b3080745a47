"""Which simulator step is due when: deadlines, stamps, catch-up and slips (no ROS).

State k carries the stamp t_k = t_0 + k/rate.  Step k is due at the steady-clock
deadline m_k = m_b + (k − k_b)/(rate·s) from an anchor (m_b, k_b), with s the time
scale (1 in real time).  A loop that wakes late owes several steps: it takes
them at once (counted as overruns; :mod:`swg_actuator.loop.sim_loop` gives
each the commands that had arrived by the time it would have woken for it), so
simulated time never drifts from the clock; beyond ``max_catch_up`` seconds it
re-anchors instead (a slip) rather than integrate a burst no controller saw.  In
real time a slip also re-reads the wall clock for the stamps, so each state stays
stamped when it is published; with a simulated clock only the deadline moves:
simulated time slows down (the real-time factor shows it) and never jumps.
"""

import time

__all__ = ['StepClock', 'precise_sleep_until']


class StepClock:
    """Step index, stamps and deadlines of a fixed-rate simulator loop.

    Parameters
    ----------
    rate : float
        Steps per simulated second (Hz).
    simulated : bool
        True when the loop owns the time (``clock_mode: sim``): stamps are k/rate
        from 0, and ``time_scale`` applies.
    time_scale : float
        Simulated seconds per wall second (simulated clock only).
    max_catch_up : float
        Largest backlog (s) integrated after a late wake-up.
    wall_ns : callable() -> int, optional
        Reads the clock that stamps the states in real time (the node clock), only
        when the loop anchors.

    Examples
    --------
    >>> c = StepClock(1000.0, simulated=True)
    >>> c.anchor(0, steady_ns=0)
    >>> c.owed(c.target_step(5_000_000)), c.overruns
    (5, 4)
    """

    def __init__(self, rate: float, simulated: bool, time_scale: float = 1.0,
                 max_catch_up: float = 0.1, wall_ns=None):
        self.rate = rate
        self.period_ns = round(1e9 / rate)     # one step of the real-time loop (ns)
        self._wall_ns = wall_ns or (lambda: 0)
        self.simulated = simulated
        self.k = 0
        self.t0_ns = 0
        self.base = (0, 0)
        self.overruns = 0
        self.slips = 0
        self.configure(time_scale, max_catch_up)

    def configure(self, time_scale: float, max_catch_up: float) -> None:
        """Set the time scale and the catch-up bound (live parameters)."""
        self.time_scale = time_scale
        self.max_behind = max(1, int(max_catch_up * self.rate))

    @property
    def _scale(self) -> float:
        return self.time_scale if self.simulated else 1.0

    def anchor(self, k: int, steady_ns: int) -> None:
        """Make step ``k`` due at ``steady_ns``; in real time, state k stamped now."""
        self.base = (steady_ns, k)
        if not self.simulated:
            self.t0_ns = self._wall_ns() - round(k * 1e9 / self.rate)

    def rebase(self, steady_ns: int) -> None:
        """Keep the current step due now (after a time-scale change or a stall)."""
        self.base = (steady_ns, self.k)

    def deadline_ns(self, k: int) -> int:
        """Return the steady time at which step ``k`` is due."""
        base_ns, base_k = self.base
        return base_ns + round((k - base_k) * 1e9 / (self.rate * self._scale))

    def target_step(self, steady_ns: int) -> int:
        """Return the step index the steady clock says the loop should be at."""
        base_ns, base_k = self.base
        return base_k + int((steady_ns - base_ns) * 1e-9 * self._scale * self.rate)

    def first_due(self, steady_ns: int) -> int:
        """Return the first step due at or after the steady time ``steady_ns``.

        The smallest m with m_m ≥ ``steady_ns`` (``deadline_ns``), m_m ascending in m.

        >>> c = StepClock(1000.0, simulated=False)
        >>> c.anchor(0, steady_ns=0)
        >>> c.first_due(1_000_000), c.first_due(1_000_001), c.first_due(-5)
        (1, 2, 0)
        """
        m = self.target_step(steady_ns)
        while self.deadline_ns(m) < steady_ns:
            m += 1
        while self.deadline_ns(m - 1) >= steady_ns:
            m -= 1
        return m

    def target_from_stamp(self, clock_ns: int) -> int:
        """Return the step index of an external clock reading (``use_sim_time``)."""
        return int((clock_ns - self.t0_ns) * 1e-9 * self.rate)

    def owed(self, target: int, steady_ns: int = 0) -> int:
        """Return how many steps to take now to reach ``target`` (0 if none).

        More than ``max_catch_up`` behind: count a slip, re-anchor so that the next
        step is due now, and take one.
        """
        behind = target - self.k
        if behind <= 0:
            return 0
        if behind > self.max_behind:
            self.slips += 1
            self.anchor(self.k + 1, steady_ns)
            return 1
        self.overruns += behind - 1
        return behind

    def stalled(self, steady_ns: int) -> bool:
        """Lockstep: if the clock ran ahead past the bound, re-anchor and count a slip."""
        if self.target_step(steady_ns) - self.k > self.max_behind:
            self.rebase(steady_ns)
            self.slips += 1
            return True
        return False

    def state_ns(self, k: int) -> int:
        """Return the stamp of state ``k`` (ns)."""
        return self.t0_ns + round(k * 1e9 / self.rate)


def precise_sleep_until(deadline_ns: int) -> int:
    """Sleep until ``time.monotonic_ns() >= deadline_ns``; return the lateness in ns."""
    while True:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining <= 0:
            return -remaining
        time.sleep(remaining * 1e-9)
