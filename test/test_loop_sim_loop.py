"""SimLoop with a fake plant: catch-up, publish lead, lockstep, timeouts (no ROS, no threads)."""

from collections import namedtuple

import pytest

from swg_actuator.analysis.latency import stamp_parts_to_ns
import swg_actuator.loop.sim_loop as sim_loop
from swg_actuator.loop.sim_loop import SimLoop
from swg_actuator.loop.step_clock import StepClock
from swg_actuator.loop.supervision import CommandWatch, LoopMonitor
from swg_actuator.nodes.node_parameters import check_sim_runtime, SIM_NODE_SCHEMA
from swg_actuator.schema import ParameterError

Msg = namedtuple('Msg', 'stamp_ns value')
#: A command with its receive stamp on the wall clock (ns).
Arrived = namedtuple('Arrived', 'stamp_ns value received')
MS = 1_000_000
#: Wall clock minus steady clock in _FakeTime (ns): any offset, not a round number.
WALL_OFFSET = 1_765_000_000_123_456_789


class _FakeCommands:
    def __init__(self):
        self.queue = []

    def take_all(self):
        out = [(m, {'received_timestamp': getattr(m, 'received', 0)}) for m in self.queue]
        self.queue = []
        return out

    def wait(self, timeout):
        return bool(self.queue)


class _FakePlant:
    safe_state = 'torque 0'

    def __init__(self):
        self.commands = _FakeCommands()
        self.held = None
        self.steps = []          # command held over each step
        self.published = []      # (stamp ns, full)
        self.timeouts = 0

    def command_value(self, msg):
        return msg.value

    def accept(self, value):
        self.held = value

    def step(self, dt, load):
        self.steps.append(self.held)

    def publish(self, sec, nsec, full=True):
        self.published.append((stamp_parts_to_ns(sec, nsec), full))

    def timeout(self):
        self.timeouts += 1
        self.held = 0.0

    def problems(self):
        return False


def _loop(lockstep=False, stamped=True, every=1, timeout=0.1, simulated=True):
    plant = _FakePlant()
    clock = StepClock(1000.0, simulated=simulated)
    watch = CommandWatch(timeout, lockstep, resend=stamped)
    reports = []
    loop = SimLoop(plant, clock, watch, LoopMonitor(1000.0), 1e-3, stamped_answers=stamped,
                   command_every=every, report=lambda: reports.append(clock.k))
    loop.time_scale = 0.0          # lockstep as fast as the answers come
    loop.start()
    return loop, plant, reports


def test_catch_up_publishes_every_state_of_a_burst():
    loop, plant, _ = _loop()
    loop.catch_up(target=4)
    assert loop.k == 4 and loop.clock.overruns == 3
    assert plant.published[1:] == [(1 * MS, False), (2 * MS, False), (3 * MS, False),
                                   (4 * MS, True)]


def test_single_gear_lockstep_takes_the_answer_stamped_for_the_state():
    loop, plant, _ = _loop(lockstep=True)
    plant.commands.queue = [Msg(5 * MS, 9.0), Msg(0, 1.5)]   # another state's, then ours
    loop.lockstep_once()
    assert loop.k == 1 and plant.steps == [1.5]
    assert loop.watch.counts['stale_commands'] == 1
    loop.lockstep_once()                                    # no answer yet: no step
    assert loop.k == 1


def test_robot_lockstep_steps_after_the_first_command_every_nth_state():
    loop, plant, _ = _loop(lockstep=True, stamped=False, every=2)
    plant.commands.queue = [Msg(0, 1.0)]
    loop.lockstep_once()
    loop.lockstep_once()                 # state 1 needs no answer (every 2nd)
    assert loop.k == 2 and plant.steps == [1.0, 1.0]
    loop.lockstep_once()                 # state 2 waits
    assert loop.k == 2


def test_unanswered_states_are_resent_or_stepped_after_the_timeout():
    loop, plant, _ = _loop(lockstep=True, timeout=0.0)
    n = len(plant.published)
    loop.lockstep_once()
    assert loop.k == 0 and len(plant.published) == n + 1    # state 0 sent again
    robot, rplant, _ = _loop(lockstep=True, stamped=False, timeout=0.0)
    robot.lockstep_once()
    assert robot.k == 1 and robot.watch.counts['held_steps'] == 1


def test_a_stale_command_drops_to_the_safe_state_once():
    loop, plant, reports = _loop(timeout=10.0, simulated=False)
    plant.commands.queue = [Msg(0, 2.0)]
    loop.catch_up(target=1)
    assert plant.steps == [2.0]
    loop.watch.timeout = 0.0            # the command is now too old
    loop.catch_up(target=2)
    loop.catch_up(target=3)
    assert plant.timeouts == 1 and plant.steps[-1] == 0.0
    assert reports                      # diagnostics published at the resume and timeout


class _FakeTime:
    """A steady clock that moves only when slept on: each sleep ends ``late`` ns late."""

    def __init__(self, late_ns=0):
        self.now = 0
        self.late = late_ns
        self.events = []

    def monotonic_ns(self):
        return self.now

    def time_ns(self):
        return self.now + WALL_OFFSET

    def sleep_until(self, deadline_ns):
        self.events.append(('sleep', deadline_ns))
        if deadline_ns > self.now:
            self.now = deadline_ns + self.late
        return 0


def _timed_loop(monkeypatch, lead_ns, late_ns=0):
    fake = _FakeTime(late_ns)
    monkeypatch.setattr(sim_loop, 'time', fake)
    monkeypatch.setattr(sim_loop, 'precise_sleep_until', fake.sleep_until)
    loop, plant, _ = _loop(simulated=False)
    loop.lead_ns = lead_ns
    plant.step = lambda dt, load: fake.events.append(('step', fake.now))
    plant.publish = lambda sec, nsec, full=True: fake.events.append(
        ('publish', fake.now, stamp_parts_to_ns(sec, nsec), full))
    fake.events.clear()
    return loop, fake


def test_with_a_lead_the_state_is_integrated_early_and_published_at_its_deadline(
        monkeypatch):
    loop, fake = _timed_loop(monkeypatch, lead_ns=300_000)
    loop.realtime_once()
    assert fake.events == [('sleep', 1 * MS - 300_000), ('step', 1 * MS - 300_000),
                           ('sleep', 1 * MS), ('publish', 1 * MS, 1 * MS, True)]
    loop, fake = _timed_loop(monkeypatch, lead_ns=0)        # no lead: published when done
    loop.realtime_once()
    assert fake.events == [('sleep', 1 * MS), ('step', 1 * MS),
                           ('publish', 1 * MS, 1 * MS, True)]


def test_with_a_lead_a_late_wake_up_publishes_the_owed_states_at_once(monkeypatch):
    # woke 2.5 ms late for the 0.7 ms wake-up: states 1..3 are due by then (2 overruns)
    loop, fake = _timed_loop(monkeypatch, lead_ns=300_000, late_ns=2_500_000)
    loop.realtime_once()
    published = [e for e in fake.events if e[0] == 'publish']
    assert [(stamp, full) for _, _, stamp, full in published] == [
        (1 * MS, False), (2 * MS, False), (3 * MS, True)]
    assert all(now == 3_200_000 for _, now, _, _ in published)   # none held back
    assert loop.k == 3 and loop.clock.overruns == 2


def test_a_late_wake_up_applies_each_command_from_the_period_it_arrived_in(monkeypatch):
    # lead 0.3 ms: the loop should wake at 0.7 ms for step 0 → 1 and wakes at 4.2 ms;
    # steps 0 → 4 are owed.  The commands arrived at 0.5, 0.8, 2.6 and 3.9 ms: on time
    # they would have acted over steps 0→1, 1→2, 2→3 and (after 3.7 ms) from 4→5 on.
    # Applying the newest to the whole burst, as before, gave [4, 4, 4, 4].
    loop, fake = _timed_loop(monkeypatch, lead_ns=300_000, late_ns=3_500_000)
    plant = loop.plant
    held = []
    plant.step = lambda dt, load: held.append(plant.held)
    plant.commands.queue = [Arrived(0, float(i + 1), t + WALL_OFFSET)
                            for i, t in enumerate((500_000, 800_000, 2_600_000, 3_900_000))]
    loop.realtime_once()
    assert loop.k == 4 and loop.clock.overruns == 3
    assert held == [1.0, 2.0, 3.0, 3.0]
    assert plant.held == 4.0                        # it acts from the next period on
    # without a receive stamp a command counts as arrived at the wake-up (6.7 ms, due
    # for 4.7 ms): steps 4 → 7 are owed, and it acts over the last, 6 → 7
    fake.late = 2_000_000
    plant.commands.queue = [Msg(0, 5.0)]
    loop.realtime_once()
    assert held[4:] == [4.0, 4.0, 5.0]


def test_a_wake_up_late_by_less_than_a_period_holds_a_later_command_for_the_next(
        monkeypatch):
    # lead 0.3 ms: the loop takes the commands for step 0 → 1 at 0.7 ms and wakes at
    # 1.2 ms, one step owed.  The command that arrived at 0.9 ms came after that take,
    # when on time it would have acted from 1 → 2; applying it over 0 → 1, as before,
    # gave [2.0]: a command acting over a period whose state was due before it came.
    loop, fake = _timed_loop(monkeypatch, lead_ns=300_000, late_ns=500_000)
    plant = loop.plant
    held = []
    plant.step = lambda dt, load: held.append(plant.held)
    plant.commands.queue = [Arrived(0, 1.0, 500_000 + WALL_OFFSET),
                            Arrived(0, 2.0, 900_000 + WALL_OFFSET)]
    loop.realtime_once()
    assert loop.k == 1 and loop.clock.overruns == 0
    assert held == [1.0]
    assert plant.held == 2.0                        # it acts from the next period on


def test_a_lead_of_a_whole_period_is_refused_naming_the_period():
    values = dict(SIM_NODE_SCHEMA.defaults(), rate=2000.0)
    check_sim_runtime(dict(values, publish_lead=4.9e-4))
    with pytest.raises(ParameterError, match=r'^publish_lead = 0.0005 refused: must be '
                                             r'shorter than the period 1/rate = 0.0005 s$'):
        check_sim_runtime(dict(values, publish_lead=5.0e-4))


def test_a_freeze_of_the_whole_machine_does_not_drop_the_torque(monkeypatch):
    # the sim woke 130 ms late with no new command (the controller was frozen too):
    # the catch-up after it used to integrate with torque 0
    loop, fake = _timed_loop(monkeypatch, lead_ns=0)
    plant = loop.plant
    plant.commands.queue = [Msg(0, 2.0)]
    for _ in range(5):
        loop.realtime_once()
    fake.late = 130 * MS                    # this wake-up comes 130 ms late
    loop.realtime_once()
    fake.late = 0
    assert plant.timeouts == 0 and loop.watch.counts['loop_freezes'] == 1
    plant.commands.queue = [Msg(0, 2.5)]    # the controller's next command
    loop.realtime_once()
    assert plant.held == 2.5 and plant.timeouts == 0
    # a controller gone for good is still caught 0.1 s after the loop runs again
    for _ in range(99):
        loop.realtime_once()
    assert plant.timeouts == 0
    for _ in range(3):
        loop.realtime_once()
    assert plant.timeouts == 1 and plant.held == 0.0
