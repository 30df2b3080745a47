"""StepClock: deadlines, catch-up, slips; simulated time slows down instead of jumping."""

from swg_actuator.loop.step_clock import StepClock

MS = 1_000_000


def _take(clock, steps):
    clock.k += steps


def test_deadlines_follow_the_rate_and_time_scale():
    c = StepClock(1000.0, simulated=True, time_scale=0.5)
    c.anchor(0, steady_ns=10 * MS)
    assert c.deadline_ns(1) == 12 * MS          # half speed: 2 ms of wall per step
    assert c.target_step(30 * MS) == 10


def test_a_late_wake_up_is_caught_up_and_counted_as_overruns():
    c = StepClock(1000.0, simulated=False, wall_ns=lambda: 0)
    c.anchor(0, 0)
    steps = c.owed(c.target_step(7 * MS), 7 * MS)
    assert (steps, c.overruns, c.slips) == (7, 6, 0)
    _take(c, steps)
    assert c.owed(c.target_step(7 * MS), 7 * MS) == 0


def test_real_time_slip_re_stamps_on_the_wall_clock():
    wall = [5_000 * MS]
    c = StepClock(1000.0, simulated=False, max_catch_up=0.1, wall_ns=lambda: wall[0])
    c.anchor(0, 0)
    assert c.state_ns(0) == 5_000 * MS
    wall[0] = 5_500 * MS                        # a 0.5 s stall (> 0.1 s catch-up)
    steps = c.owed(c.target_step(500 * MS), 500 * MS)
    assert (steps, c.slips) == (1, 1)
    _take(c, steps)
    assert c.state_ns(c.k) == 5_500 * MS        # stamped when it is published
    assert c.deadline_ns(c.k) == 500 * MS


def test_simulated_time_slows_down_instead_of_jumping():
    c = StepClock(1000.0, simulated=True, max_catch_up=0.1)
    c.anchor(0, 0)
    _take(c, c.owed(c.target_step(MS), MS))
    stamp = c.state_ns(c.k)
    steps = c.owed(c.target_step(800 * MS), 800 * MS)    # machine could not keep up
    assert (steps, c.slips) == (1, 1)
    _take(c, steps)
    assert c.state_ns(c.k) - stamp == MS        # one period of simulated time, no jump


def test_lockstep_stall_rebases_without_racing():
    c = StepClock(1000.0, simulated=True, max_catch_up=0.01)
    c.anchor(0, 0)
    assert not c.stalled(5 * MS)
    assert c.stalled(50 * MS) and c.slips == 1
    assert c.deadline_ns(c.k) == 50 * MS
