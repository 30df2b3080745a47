"""Command supervision of a simulator loop: timeout, lockstep answers, counts (no ROS).

Real time: a command older than ``timeout`` (steady clock) is dropped (the plant's
safe state: motor torque 0, or a robot's drives holding position) until commands
return.  Lockstep: state k needs one answer before step k+1; an answer that comes
twice, or (single gear) is stamped for another state, is stale.  A state nobody
answered within ``timeout`` is either re-sent (single gear: the controller answers
stamps, so it must see the state) or stepped with the held command (robot: a
ros2_control write may be skipped by design), and counted.
"""

import math
from typing import Dict

__all__ = ['CommandWatch', 'ControllerMonitor', 'LoopMonitor', 'OK', 'WARN', 'ERROR',
           'STALL_WINDOW']

OK, WARN, ERROR = 0, 1, 2
#: A report window of at least this long (s) without a step, where steps are due, is a
#: stalled loop (e.g. its thread blocked in a middleware write).
STALL_WINDOW = 0.2


class CommandWatch:
    """What the loop knows about its commands.

    Parameters
    ----------
    timeout : float
        Command age (s) after which commands are dropped; in lockstep, the longest
        wait for an answer.
    lockstep : bool
        Steps wait for answers.
    resend : bool
        Lockstep: re-send an unanswered state (True) or step with the held command.
    """

    def __init__(self, timeout: float, lockstep: bool, resend: bool):
        self.timeout = timeout
        self.lockstep = lockstep
        self.resend = resend
        self.command_ns = None          # steady time of the last accepted command
        self.away_ns = 0                # time since then that the loop itself was away
        self.pass_ns = None             # steady time of the loop's latest pass
        self.timed_out = True           # no command yet
        self.answered = False
        self.waiting_since_ns = 0
        self.counts: Dict[str, int] = dict(rejected_commands=0, stale_commands=0,
                                           resent_states=0, held_steps=0,
                                           loop_freezes=0)   # passes after being away

    # -- commands -----------------------------------------------------------------------
    def offer(self, answers_this_state: bool = True) -> bool:
        """Return whether a usable command may be accepted now (lockstep rules).

        ``answers_this_state`` is False for a single-gear command stamped for another
        state.  A refused offer is counted as stale.
        """
        if self.lockstep:
            if self.answered or not answers_this_state:
                self.counts['stale_commands'] += 1
                return False
            self.answered = True
        return True

    def accepted(self, now_ns: int) -> bool:
        """Record an accepted command; return True if it ends a timeout."""
        self.command_ns = now_ns
        self.away_ns = 0
        resumed = self.timed_out
        self.timed_out = False
        return resumed

    def reject(self) -> None:
        """Count an undecodable or unusable command."""
        self.counts['rejected_commands'] += 1

    def passed(self, now_ns: int, period_ns: int) -> None:
        """Note a pass of the loop; time it was away beyond half the timeout does not age.

        A command's age counts the time the loop watched for the next one.  When the
        gap since the loop's previous pass exceeds its period by more than
        ``timeout / 2``, the loop itself was stopped: a freeze of the machine stops the
        controller as well (the 2-core test machine freezes every 120 s for up to 196 ms:
        :mod:`~swg_actuator.loop.witness`), and its next command cannot be on time.
        Without this, each such freeze dropped the motor torque to 0 for the catch-up
        after it (12 such passes in a 1-hour soak,
        measured on 2026-12-15 on a 2-core machine).  Shorter gaps (load, a catch-up
        burst) age the command as usual, so a loop that is merely behind still times
        out; a controller that went away during a freeze is caught ``timeout`` after the
        loop runs again.
        """
        if self.pass_ns is not None:
            away = now_ns - self.pass_ns - period_ns
            if away * 1e-9 > 0.5 * self.timeout:
                self.away_ns += away
                self.counts['loop_freezes'] += 1
        self.pass_ns = now_ns

    def expired(self, now_ns: int) -> bool:
        """Return True when the last command has just become older than the timeout.

        The age is ``now − t_command − away`` (see :meth:`passed`).
        """
        if self.timed_out:
            return False
        if (self.command_ns is None
                or (now_ns - self.command_ns - self.away_ns) * 1e-9 > self.timeout):
            self.timed_out = True
            return True
        return False

    def age(self, now_ns: int) -> float:
        """Return the age of the last accepted command (s; inf before the first)."""
        return math.inf if self.command_ns is None else (now_ns - self.command_ns) * 1e-9

    # -- lockstep -----------------------------------------------------------------------
    def new_state(self, now_ns: int) -> None:
        """Mark a new state published: it has no answer yet."""
        self.answered = False
        self.waiting_since_ns = now_ns

    def waited(self, now_ns: int) -> float:
        """Return how long (s) the current state has waited for its answer."""
        return (now_ns - self.waiting_since_ns) * 1e-9

    def give_up(self, now_ns: int) -> str:
        """Count an answer that did not come in time; return 'resend' or 'step'."""
        if self.resend:
            self.counts['resent_states'] += 1
            self.waiting_since_ns = now_ns
            return 'resend'
        self.counts['held_steps'] += 1
        self.answered = True
        return 'step'

    # -- report -------------------------------------------------------------------------
    def level(self, now_ns: int, problems: bool = False) -> int:
        """Return OK or WARN.

        Lockstep: WARN while a state waits longer than the timeout.  Real time: WARN
        while timed out, unless the plant holds safely without commands
        (``resend`` False, a robot), where only ``problems`` (e.g. unknown joints) warn.
        """
        if self.lockstep:
            return WARN if not self.answered and self.waited(now_ns) > self.timeout else OK
        if not self.resend:
            return WARN if problems else OK
        return WARN if self.timed_out else OK

    def message(self, now_ns: int, state_time: float, safe_state: str) -> str:
        """Return the one-line status for /diagnostics."""
        if self.lockstep:
            if self.level(now_ns) != OK:
                return f'lockstep: waiting for the command of t = {state_time:.6f} s'
            return 'lockstep: commands arriving'
        if self.timed_out:
            if self.command_ns is None:
                return f'no command yet: {safe_state}'
            return f'command timeout ({self.age(now_ns):.3f} s old): {safe_state}'
        return 'commands arriving'


class LoopMonitor:
    """Rate, real-time factor and slips of a loop between two reports.

    A slip is a fault of the moment (a stall, a start-up on a busy machine): the
    loop reports WARN for ``slip_warn`` seconds after one, and the count stays in
    the values.  A window of at least :data:`STALL_WINDOW` without a single step,
    when steps are due (``expect_progress``: real time, not lockstep or an external
    clock), is ERROR: the loop thread is alive but stuck, and the node must not look
    healthy.
    """

    def __init__(self, rate: float, slip_warn: float = 5.0):
        self.rate = rate
        self.slip_warn = slip_warn
        self._window = (None, 0, 0.0)           # steady s, k, substeps at window start
        self._slips = (0, -math.inf)            # slip count at the last report, when it grew
        self.max_late_ns = 0

    def late(self, ns: int) -> None:
        """Note a wake-up ``ns`` behind its deadline; the worst per window is reported."""
        if ns > self.max_late_ns:
            self.max_late_ns = ns

    def report(self, now: float, k: int, clock, stats, expect_progress: bool = False) -> tuple:
        """Return (level, message, values) for the window ending ``now`` (steady s).

        ``clock`` is the :class:`~swg_actuator.loop.step_clock.StepClock`, ``stats``
        the plant's (substeps, located events, unlocated events) totals;
        ``expect_progress``: steps are due in this window (see the class docstring).
        """
        wall, k0, sub0 = self._window
        substeps, events, unlocated = stats
        span = max(now - wall, 1e-9) if wall is not None else math.inf
        steps = k - k0
        self._window = (now, k, substeps)
        dt = 1.0 / self.rate
        values = {'rate_nominal_hz': self.rate, 'rate_achieved_hz': steps / span,
                  'real_time_factor': steps * dt / span, 'sim_time_s': k * dt,
                  'overruns': clock.overruns, 'slips': clock.slips,
                  'max_lateness_ms': self.max_late_ns * 1e-6,
                  'substeps_per_step': (substeps - sub0) / steps if steps else 0.0,
                  'contact_events': int(events), 'unlocated_events': int(unlocated)}
        self.max_late_ns = 0
        if clock.slips > self._slips[0]:
            self._slips = (clock.slips, now)
        since = now - self._slips[1]
        level = WARN if since < self.slip_warn else OK
        msg = (f'{values["rate_achieved_hz"]:.1f} Hz, RTF {values["real_time_factor"]:.3f}'
               + (f', {clock.slips} slips (last {since:.1f} s ago)' if clock.slips else ''))
        if expect_progress and steps == 0 and STALL_WINDOW <= span < math.inf:
            level, msg = ERROR, f'loop stalled: no step in {span:.2f} s (state {k}); ' + msg
        return level, msg, values


class ControllerMonitor:
    """The controller's health between two reports: refusals, clamps, feedback age.

    WARN while there is no fresh feedback (the controller does not command then), while
    states or setpoints were refused or clamped since the last report, or while no
    setpoint has arrived yet (the controller holds position).
    """

    def __init__(self):
        self._reported = (0, 0, 0)

    def report(self, state_age: float, state_timeout: float, refused_states: int,
               refused_setpoints: int, clamped_setpoints: int, waiting_for_setpoint: bool,
               error: float) -> tuple:
        """Return (level, message) for the window since the last call."""
        now = (refused_states, refused_setpoints, clamped_setpoints)
        fresh = [n - m for n, m in zip(now, self._reported)]
        self._reported = now
        if state_age > state_timeout:
            return WARN, 'no joint_states: not commanding'
        if any(fresh):
            return WARN, (f'refused {fresh[0]} states, {fresh[1]} setpoints; clamped '
                          f'{fresh[2]} setpoints since the last report')
        if waiting_for_setpoint:
            return WARN, 'no setpoint yet: holding position'
        return OK, f'tracking error {error:.3g} rad'
