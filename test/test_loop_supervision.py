"""CommandWatch and LoopMonitor: timeouts, lockstep answers, slips that warn for a while."""

from swg_actuator.loop.step_clock import StepClock
from swg_actuator.loop.supervision import CommandWatch, ERROR, LoopMonitor, OK, WARN

S = 1_000_000_000


def test_timeout_fires_once_and_commands_resume():
    w = CommandWatch(0.1, lockstep=False, resend=True)
    assert not w.expired(0)                       # no command yet: already timed out
    assert w.level(0) == WARN and 'no command yet' in w.message(0, 0.0, 'torque 0')
    assert w.accepted(1 * S)                      # ends the timeout
    assert not w.expired(1 * S + S // 20)
    assert w.expired(1 * S + S // 5) and not w.expired(2 * S)
    msg = w.message(1 * S + S // 5, 0.0, 'torque 0')
    assert msg == 'command timeout (0.200 s old): torque 0'


def test_a_robot_holding_without_commands_is_not_a_fault():
    w = CommandWatch(0.1, lockstep=False, resend=False)
    assert w.level(0) == OK
    assert w.level(0, problems=True) == WARN


def test_lockstep_takes_one_answer_per_state():
    w = CommandWatch(0.1, lockstep=True, resend=True)
    w.new_state(0)
    assert not w.offer(answers_this_state=False)  # stamped for another state
    assert w.offer() and not w.offer()            # second answer is stale
    assert w.counts['stale_commands'] == 2
    w.new_state(S)
    assert not w.answered


def test_unanswered_states_are_resent_or_stepped():
    single = CommandWatch(0.1, lockstep=True, resend=True)
    single.new_state(0)
    assert single.level(S // 5) == WARN
    assert single.give_up(S // 5) == 'resend' and not single.answered
    assert single.waited(S // 5) == 0.0
    robot = CommandWatch(0.1, lockstep=True, resend=False)
    robot.new_state(0)
    assert robot.give_up(S // 5) == 'step' and robot.answered
    assert robot.counts['held_steps'] == 1


def test_loop_monitor_rate_and_slip_warning_window():
    clock = StepClock(1000.0, simulated=True)
    m = LoopMonitor(1000.0, slip_warn=5.0)
    m.report(0.0, 0, clock, (0, 0, 0))
    level, msg, values = m.report(2.0, 2000, clock, (16000, 3, 0))
    assert level == OK and values['rate_achieved_hz'] == 1000.0
    assert values['substeps_per_step'] == 8.0 and values['contact_events'] == 3
    clock.slips = 1
    assert m.report(3.0, 3000, clock, (24000, 3, 0))[0] == WARN
    assert m.report(7.9, 7900, clock, (0, 0, 0))[0] == WARN
    level, msg, _ = m.report(8.1, 8100, clock, (0, 0, 0))
    assert level == OK and '1 slips (last 5.1 s ago)' in msg


def test_controller_monitor_warns_on_fresh_refusals_only():
    from swg_actuator.loop.supervision import ControllerMonitor
    m = ControllerMonitor()
    assert m.report(0.5, 0.1, 0, 0, 0, False, 0.0) == (WARN, 'no joint_states: not commanding')
    level, msg = m.report(0.01, 0.1, 2, 1, 0, False, 0.0)
    assert level == WARN and msg.startswith('refused 2 states, 1 setpoints')
    assert m.report(0.01, 0.1, 2, 1, 0, True, 0.0) == (WARN, 'no setpoint yet: holding position')
    assert m.report(0.01, 0.1, 2, 1, 0, False, 1e-3) == (OK, 'tracking error 0.001 rad')


def test_loop_monitor_reports_a_stuck_loop_as_error_where_steps_are_due():
    clock = StepClock(1000.0, simulated=True)
    m = LoopMonitor(1000.0)
    m.report(0.0, 0, clock, (0, 0, 0), True)
    assert m.report(0.5, 500, clock, (0, 0, 0), True)[0] == OK
    level, msg, values = m.report(1.0, 500, clock, (0, 0, 0), True)     # no step in 0.5 s
    assert level == ERROR and msg.startswith('loop stalled: no step in 0.50 s (state 500)')
    assert values['rate_achieved_hz'] == 0.0
    # Lockstep waiting, a paused or externally clocked loop: no steps are due.
    assert m.report(1.5, 500, clock, (0, 0, 0), False)[0] == OK
    # A window shorter than STALL_WINDOW (two reports close together) says nothing yet.
    m.report(2.0, 600, clock, (0, 0, 0), True)
    assert m.report(2.1, 600, clock, (0, 0, 0), True)[0] == OK
    assert m.report(2.5, 700, clock, (0, 0, 0), True)[0] == OK


def test_a_freeze_of_the_loop_itself_does_not_age_the_command():
    # every 120 s the test machine froze for up to 196 ms: sim_node then woke with a
    # command 130 ms old (the controller had been frozen too) and dropped the torque to 0
    w = CommandWatch(0.1, lockstep=False, resend=True)
    ms = S // 1000
    w.accepted(1000 * ms)
    w.passed(1000 * ms, ms)
    w.passed(1131 * ms, ms)                       # away 130 ms beyond its period
    assert not w.expired(1131 * ms) and w.counts['loop_freezes'] == 1
    assert not w.expired(1230 * ms)               # 99 ms of watching
    assert w.expired(1232 * ms)                   # a controller that went away is caught
    assert w.message(1232 * ms, 0.0, 'torque 0') == 'command timeout (0.232 s old): torque 0'
    # gaps of less than half the timeout beyond the period (load, catch-up) still age it
    w = CommandWatch(0.1, lockstep=False, resend=True)
    w.accepted(0)
    for t in range(0, 121, 40):
        w.passed(t * ms, ms)
    assert w.counts['loop_freezes'] == 0 and w.expired(120 * ms)
    # a command ends the credit: the next one ages from its own arrival
    w = CommandWatch(0.1, lockstep=False, resend=True)
    w.accepted(0)
    w.passed(0, ms)
    w.passed(200 * ms, ms)
    w.accepted(201 * ms)
    assert w.away_ns == 0 and w.expired(302 * ms)
