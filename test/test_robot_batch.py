"""Batch robot runs: the timing convention of sim_node's lockstep, all joints per call."""

import numpy as np
import pytest

from swg_actuator.robot.simulator import RobotSimulator
from swg_actuator.robot.batch import simulate_robot
from swg_actuator.robot.spec import JointSpec, RobotSpec, validate_joint


def _arm(n=3):
    return RobotSpec('arm', tuple(
        JointSpec(f'j{k}', validate_joint({'gear.stiffness': 1e4 * (k + 1)}), ('position',))
        for k in range(n)))


def test_schedule_applies_after_the_state_it_answers_bit_for_bit():
    robot = _arm()
    schedule = [(0, [(0, 'position', 0.01)]), (250, [(2, 'position', -0.02),
                                                     (1, 'position', 0.005)])]
    run = simulate_robot(robot, 0.5, 1e-3, schedule)
    sim = RobotSimulator(robot)
    expected = [sim.outputs().copy()]
    for k in range(500):
        for step, commands in schedule:
            if step == k:
                for j, iface, v in commands:
                    sim.set_command(j, iface, v)
        sim.step(1e-3)
        expected.append(sim.outputs().copy())
    assert np.array_equal(run.outputs, np.array(expected))
    assert run.t[0] == 0.0 and run.t[-1] == pytest.approx(0.5)
    # State 250 is the last one before the second command: joint 2's motor still at rest.
    assert run.outputs[250, 2, 4] == 0.0 and run.outputs[251, 2, 4] < 0.0   # ω_m


def test_record_every_keeps_every_nth_state():
    run = simulate_robot(_arm(1), 0.1, 1e-3, [], record_every=10)
    assert run.outputs.shape == (11, 1, 9)


@pytest.mark.parametrize('bad', [[(0, [(5, 'position', 0.0)])], [(0, [(0, 'torque', 1.0)])]])
def test_commands_for_missing_joints_or_interfaces_are_refused(bad):
    with pytest.raises(ValueError, match='refused'):
        simulate_robot(_arm(2), 0.01, 1e-3, bad)


def test_bad_timing_is_refused():
    with pytest.raises(ValueError, match='dt'):
        simulate_robot(_arm(1), 0.01, 0.0, [])
