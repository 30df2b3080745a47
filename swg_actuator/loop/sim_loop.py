"""sim_node's loop, one pass at a time: pacing, commands, stepping, publishing (no ROS).

The loop owns a plant (:mod:`swg_actuator.nodes.sim_plants`: a simulator, its command
subscription and its state publishers), a :class:`~swg_actuator.loop.step_clock.StepClock`
and a :class:`~swg_actuator.loop.supervision.CommandWatch`; the node only wires
parameters, topics and services to it.  Three ways to run it:

* :meth:`SimLoop.realtime_once` (its own thread): sleep to ``lead`` before the
  deadline of step k+1, take the newest commands, integrate every period the clock
  says is owed (a late wake-up is caught up, each command acting from the period it
  arrived in; beyond ``max_catch_up`` a slip), then sleep to the deadline and publish
  state k+1, so that the time a state goes out does not vary with the time its
  integration took;
* :meth:`SimLoop.lockstep_once` (its own thread, simulated clock): step k+1 only once
  state k is answered (single gear: the command stamped t_k; robot: the first command
  after state k, waiting only after every ``command_every``-th state), at most
  ``timeout`` s, then re-send the state (single gear) or step with the held command;
* :meth:`SimLoop.tick_once` (a node-clock timer): an external /clock sets the pace.

The plant is stepped and reset under :attr:`SimLoop.lock`, which live parameter
changes (the executor thread) take too.
"""

import threading
import time

from swg_actuator.loop.step_clock import precise_sleep_until, StepClock
from swg_actuator.stamps import ns_to_stamp_parts
from swg_actuator.loop.supervision import CommandWatch

__all__ = ['SimLoop']


class SimLoop:
    """The stepping loop of one plant (see module docstring).

    Parameters
    ----------
    plant : GearPlant or RobotPlant
        step(dt, load), publish(sec, nsec, full), command_value(msg), accept(value),
        timeout(), problems(), safe_state, commands (a PolledSubscription).
    clock : StepClock
    watch : CommandWatch
    monitor : LoopMonitor
        Told how late each wake-up was.
    dt : float
        Period (s).
    stamped_answers : bool
        Lockstep answers carry the stamp of the state they answer (single gear).
    command_every : int
        Lockstep: wait for an answer after every n-th state.
    publish_clock : callable(sec, nsec), optional
        Publishes /clock before each state (simulated clock).
    report : callable(), optional
        Publishes /diagnostics now (on a level change, a timeout, a resume).
    log : callable(level, text), optional
        ``level`` is 'info' or 'warn'.

    Attributes
    ----------
    lead_ns : int
        Real time: how long before a deadline the loop wakes to take commands and
        integrate (ns; 0: at the deadline, and the state goes out when integrated).
        Commands that arrive within the last ``lead_ns`` of a period apply from the
        next period on.
    """

    def __init__(self, plant, clock: StepClock, watch: CommandWatch, monitor, dt: float,
                 stamped_answers: bool, command_every: int = 1, publish_clock=None,
                 report=None, log=None):
        self.plant = plant
        self.clock = clock
        self.watch = watch
        self.monitor = monitor
        self.dt = dt
        self.stamped_answers = stamped_answers
        self.command_every = command_every
        self.publish_clock = publish_clock
        self.report = report or (lambda: None)
        self.log = log or (lambda level, text: None)
        self.lock = threading.Lock()
        self.load = 0.0
        self.time_scale = clock.time_scale
        self.published = 0           # state messages sent (diagnostics, exit log)
        self.latency_ns = 0          # command stamp → its receipt, last command
        self.delivery_max_ns = 0     # command sent → received, worst since take_delivery_max()
        self.last_level = None       # command level last reported
        self.lead_ns = 0

    @property
    def k(self) -> int:
        """Return the index of the newest state."""
        return self.clock.k

    def start(self) -> None:
        """Anchor state 0 now and publish it (not at construction: no catch-up burst)."""
        self.clock.anchor(0, time.monotonic_ns())
        self.publish_state()
        self.watch.new_state(time.monotonic_ns())

    # -- the three ways to run --------------------------------------------------------
    def realtime_once(self) -> None:
        """Wake ``lead_ns`` before the next deadline, catch up, publish at the deadline."""
        lead = self.lead_ns
        self.monitor.late(precise_sleep_until(self.clock.deadline_ns(self.k + 1) - lead))
        now = time.monotonic_ns()
        # A freeze of the loop itself does not age the command (CommandWatch.passed).
        self.watch.passed(now, self.clock.period_ns)
        self.catch_up(self.clock.target_step(now + lead), hold=lead > 0, by_arrival=True)

    def tick_once(self, clock_ns: int) -> None:
        """Catch up to an external clock reading ``clock_ns`` (use_sim_time)."""
        if self.k == 0 and self.clock.t0_ns == 0:
            self.clock.t0_ns = clock_ns   # /clock had not started: t_0 is its first reading
            return
        self.catch_up(self.clock.target_from_stamp(clock_ns))

    def catch_up(self, target: int, hold: bool = False, by_arrival: bool = False) -> None:
        """Take the commands, then integrate every period up to step ``target``.

        ``by_arrival`` (real time): a late wake-up applies each command from the step
        the loop would have applied it to had it woken on time, by its arrival (the
        middleware's receive stamp), not the newest one over periods before it came;
        one step late by less than a period included, so that no command acts over a
        period whose state was due before it arrived.  Otherwise (an external clock)
        the newest acts over the burst.
        ``hold``: publish the newest state at its deadline, not when it is integrated.
        """
        taken = self.plant.commands.take_all()
        steps = self.clock.owed(target, time.monotonic_ns())   # beyond the bound: a slip
        due = self._by_arrival(taken) if by_arrival and steps else []
        for msg, info in (taken if not due else ()):
            self.on_command(msg, info)
        while due and due[0][0] <= self.k:   # those in hand now: before the timeout check
            self.on_command(*due.pop(0)[1:])
        self.supervise()
        if steps:
            self.step_and_publish(steps, hold, due)

    def _by_arrival(self, taken):
        """Return ``[(j, msg, info)]``: each command for step j → j+1, oldest first.

        The loop on time takes commands ``lead_ns`` before step m's deadline m_m and
        holds them over step m−1 → m, so a command received at steady time r acts
        from j = (first m with m_m − lead ≥ r) − 1.  The receive stamp is on the wall
        clock; the offset to the steady clock is read once (their drift over one
        burst is nil).  No receive stamp: taken as arrived now.
        """
        now, wall = time.monotonic_ns(), time.time_ns()
        out = []
        for msg, info in taken:
            received = info.get('received_timestamp', 0)
            arrived = now - (wall - received) if received else now
            out.append((self.clock.first_due(min(arrived, now) + self.lead_ns) - 1, msg,
                        info))
        out.sort(key=lambda e: e[0])        # stable: equal steps keep arrival order
        return out

    def lockstep_once(self) -> None:
        """Wait (bounded) for the answer to state k, then take step k+1."""
        watch = self.watch
        if not watch.answered and self.k % self.command_every == 0:
            waited = watch.waited(time.monotonic_ns())
            if waited > watch.timeout and watch.give_up(time.monotonic_ns()) == 'resend':
                self.publish_state()   # a controller that joined late never saw state k
                self.check_level()
                return
            if not watch.answered:
                if self.plant.commands.wait(min(watch.timeout - waited, 0.05) + 1e-4):
                    self.take_commands()
                if not watch.answered:
                    self.check_level()
                    return
        if self.time_scale > 0.0:
            precise_sleep_until(self.clock.deadline_ns(self.k + 1))
            self.clock.stalled(time.monotonic_ns())   # stalled: do not race after
        self.take_commands()
        self.step_and_publish(1)
        self.check_level()

    # -- stepping and publishing ----------------------------------------------------------
    def step_and_publish(self, steps: int, hold: bool = False, due=()) -> None:
        """Take ``steps`` periods; publish every state on the state topic, the rest once.

        ``hold``: the newest state goes out at its deadline (a catch-up burst's earlier
        states, already due, at once).  ``due``: ``[(j, msg, info)]`` commands to take
        before step j → j+1 (:meth:`_by_arrival`); those due later act from the next
        period on.
        """
        due = list(due)
        with self.lock:
            for i in range(steps):
                while due and due[0][0] <= self.k:
                    self.on_command(*due.pop(0)[1:], locked=True)
                self.plant.step(self.dt, self.load)
                self.clock.k += 1
                if i < steps - 1:
                    # A catch-up burst keeps uniform 1/rate sampling for consumers
                    # (analysis, bags); the other topics carry the newest state only.
                    self.plant.publish(*ns_to_stamp_parts(self.clock.state_ns(self.k)),
                                       full=False)
                    self.published += 1
            if hold:
                # Under the lock: a reset or a parameter set must not land between the
                # state integrated and the state published (at most lead_ns).
                precise_sleep_until(self.clock.deadline_ns(self.k))
            for _, msg, info in due:
                self.on_command(msg, info, locked=True)
            self.watch.new_state(time.monotonic_ns())
            self.publish_state()

    def publish_state(self) -> None:
        """Publish /clock (simulated clock) and state k."""
        sec, nsec = ns_to_stamp_parts(self.clock.state_ns(self.k))
        if self.publish_clock is not None:
            self.publish_clock(sec, nsec)
        self.plant.publish(sec, nsec)
        self.published += 1

    # -- commands -----------------------------------------------------------------------
    def take_commands(self) -> None:
        """Take every queued command message."""
        for msg, info in self.plant.commands.take_all():
            self.on_command(msg, info)

    def on_command(self, msg, info, locked: bool = False) -> None:
        """Check one command message and hold what it commands (never integrate junk).

        ``locked``: the caller holds :attr:`lock` (inside a burst).
        """
        value = None if msg is None else self.plant.command_value(msg)
        if value is None:
            self.watch.reject()
            return
        stamp_ns = msg.stamp_ns
        ours = not self.stamped_answers or stamp_ns == self.clock.state_ns(self.k)
        if not self.watch.offer(ours):
            return
        if locked:
            self.plant.accept(value)
        else:
            with self.lock:
                self.plant.accept(value)
        if stamp_ns and not self.clock.simulated:
            self.latency_ns = info['received_timestamp'] - stamp_ns
        sent = info.get('source_timestamp', 0)
        if sent:
            # the middleware's own stamps: what the machine added to the command, not
            # how long its sender took from stamping it to sending it (from another
            # host the two clocks' offset is in it too)
            self.delivery_max_ns = max(self.delivery_max_ns, info['received_timestamp'] - sent)
        if self.watch.accepted(time.monotonic_ns()):
            self.log('info', 'commands received: control resumed')
            self.report()

    def take_delivery_max(self) -> int:
        """Return the worst command delivery time (ns) since the last call; start anew."""
        worst, self.delivery_max_ns = self.delivery_max_ns, 0
        return worst

    def supervise(self) -> None:
        """Drop to the plant's safe state once the last command is too old."""
        if self.watch.expired(time.monotonic_ns()):
            with self.lock:
                self.plant.timeout()
            self.log('warn', f'no command for {self.watch.timeout:g} s: '
                             f'{self.plant.safe_state} until commands return')
            self.report()

    def command_level(self) -> int:
        """Return the command level: 0 OK, 1 WARN (see CommandWatch.level)."""
        return self.watch.level(time.monotonic_ns(), self.plant.problems())

    def check_level(self) -> None:
        """Report at once when the command level changed since the last report."""
        if self.command_level() != self.last_level:
            self.report()
