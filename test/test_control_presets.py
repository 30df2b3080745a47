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


def test_controller_for_gear_takes_ratio_and_torque_limit_from_the_gear():
    from swg_actuator.control.parameters import controller_for_gear
    gear = {'gear.ratio': -120.0, 'motor.torque_limit': 3.5}
    c = controller_for_gear(gear, {'velocity.kp': 50.0})
    assert (c['gear_ratio'], c['torque_limit'], c['velocity.kp']) == (-120.0, 3.5, 50.0)
    # an explicit override still wins (a controller assuming another ratio on purpose)
    assert controller_for_gear(gear, {'gear_ratio': 100.0})['gear_ratio'] == 100.0
    with pytest.raises(ValueError, match='gear_ratio'):
        controller_for_gear({'gear.ratio': 0.5, 'motor.torque_limit': 3.5})


def test_controller_params_file_follows_its_gear_preset(monkeypatch):
    # A gear preset with another ratio and torque limit: the generated controller file
    # carries them, nothing in CONTROLLER_PRESETS repeats them.
    import yaml
    from swg_actuator.cli import presets
    other = dict(preset('article_nominal'), **{'gear.ratio': 120.0, 'motor.torque_limit': 12.0})
    monkeypatch.setattr(presets, 'preset', lambda name: other)
    doc = yaml.safe_load(presets.controller_yaml('article_nominal'))
    params = doc['controller_node']['ros__parameters']
    assert (params['gear_ratio'], params['torque_limit']) == (120.0, 12.0)


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_controller_presets_never_repeat_a_gear_fact(name):
    from swg_actuator.control.parameters import GEAR_FACTS
    assert not set(GEAR_FACTS) & set(CONTROLLER_PRESETS[name])
