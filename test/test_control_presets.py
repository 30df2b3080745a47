"""Each gear preset has a controller preset that tracks the README's test sine (batch core)."""

import numpy as np
import pytest

from swg_actuator.control.parameters import CONTROLLER_PRESETS
from swg_actuator.model.parameters import PRESETS, preset
from swg_actuator.scenario import Scenario, simulate

SINE = {'waveform': 'sine', 'amplitude': 0.05, 'frequency': 1.0, 'start_delay': 0.2}


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_controller_preset_tracks_the_sine(name):
    tr = simulate(preset(name), Scenario(duration=3.0, setpoint=SINE,
                                         controller=CONTROLLER_PRESETS[name]))
    settled = tr.t > 1.2
    err = np.max(np.abs(tr.setpoint[settled] - tr.output_angle[settled]))
    assert err < 0.01, err                            # rad, of a 0.05 rad sine
    # not riding the torque limit (chattering would)
    assert np.max(np.abs(tr.motor_torque[settled])) < 0.9 * preset(name)['motor.torque_limit']


def test_nominal_gains_fail_on_the_literal_gear():
    """Why article_literal has its own controller preset."""
    tr = simulate(preset('article_literal'), Scenario(duration=3.0, setpoint=SINE))
    settled = tr.t > 1.2
    assert np.max(np.abs(tr.setpoint[settled] - tr.output_angle[settled])) > 0.02
