"""Stick/slip friction (friction.model stick_slip): exact sticking and breakaway, both shafts."""

import math

import pytest

from swg_actuator.model import dynamics as dyn
from swg_actuator.model.parameters import ARCMIN, preset
from swg_actuator.model.simulator import GearSimulator

T_C = 2.0          # N·m Coulomb level (output shaft; motor shaft: T_C/i at the motor)
RATIO_S = 1.5      # breakaway T_s = 1.5·T_c


def _gear(model, shafts=('motor', 'output'), **extra):
    # T_C at the output on each shaft with friction (the motor's T_C/i reflects to T_C).
    values = {'friction.model': model, 'friction.static_ratio': RATIO_S, 'gear.backlash': 0.0,
              'output.coulomb_friction': T_C if 'output' in shafts else 0.0,
              'motor.coulomb_friction': T_C / 80.0 if 'motor' in shafts else 0.0,
              'motor.viscous_friction': 0.0, 'output.viscous_friction': 0.0}
    values.update(extra)
    return GearSimulator(preset('article_nominal', **values))


def _run(sim, motor, load, seconds=5.0, dt=1e-3):
    for _ in range(int(round(seconds / dt))):
        sim.step(motor, load, dt)
    return sim


@pytest.mark.parametrize('shaft', ['output', 'motor'])
def test_a_torque_one_percent_below_breakaway_does_not_move(shaft):
    t_s = RATIO_S * T_C
    motor, load = (0.0, -0.99 * t_s) if shaft == 'output' else (0.99 * t_s / 80.0, 0.0)
    sim = _run(_gear('stick_slip', (shaft,)), motor, load)
    moved = max(abs(sim.x[dyn.X_TI]), abs(sim.x[dyn.X_TO]))
    assert moved <= 1e-9, f'{shaft}: moved {moved:.3g} rad in 5 s'
    assert sim.x[dyn.X_WI] == 0.0 and sim.x[dyn.X_WO] == 0.0
    # The tanh law of the smooth model creeps under the same torque.
    creep = _run(_gear('smooth', (shaft,)), motor, load)
    assert max(abs(creep.x[dyn.X_TI]), abs(creep.x[dyn.X_TO])) > 1e-4


@pytest.mark.parametrize('shaft', ['output', 'motor'])
def test_a_torque_one_percent_above_breakaway_breaks_away(shaft):
    t_s = RATIO_S * T_C
    motor, load = (0.0, -1.01 * t_s) if shaft == 'output' else (1.01 * t_s / 80.0, 0.0)
    sim = _run(_gear('stick_slip', (shaft,)), motor, load, seconds=1.0)
    # It starts slowly (1 % excess over T_s) and speeds up as the Stribeck level falls
    # towards T_c: far beyond the 1e-9 rad of the stuck case, and still accelerating.
    # (a negative load T_l drives the output forwards: J_o ω̇_o = T_g − T_l − ...)
    assert sim.x[dyn.X_TO] > 1e-2
    assert sim.x[dyn.X_WO] > 0.0 and sim.x[dyn.X_WI] > 0.0


def test_a_sliding_shaft_sticks_again_when_it_stops():
    # Spun up, then the torque removed: the friction stops the gear and holds it at
    # exactly zero speed (the smooth law would let it drift on at ω_s-scale speeds).
    sim = _run(_gear('stick_slip'), 0.0, -2.0 * RATIO_S * T_C, seconds=0.5)
    assert abs(sim.output_velocity) > 0.5
    _run(sim, 0.0, 0.0, seconds=3.0)
    assert sim.x[dyn.X_WO] == 0.0 and sim.x[dyn.X_WI] == 0.0
    held = (sim.x[dyn.X_TI], sim.x[dyn.X_TO])
    _run(sim, 0.0, 0.5 * T_C, seconds=1.0)          # below breakaway: still held
    assert (sim.x[dyn.X_TI], sim.x[dyn.X_TO]) == held


def test_breakaway_torque_is_exact():
    # Ramp the load slowly: the output starts to move when |T_l| passes T_s (within the
    # 1 ms ramp resolution: 0.1 % of T_s per step), not 8 % below it as with tanh.
    t_s = RATIO_S * T_C
    sim = _gear('stick_slip', ('output',))
    k = 0
    while sim.x[dyn.X_WO] == 0.0 and k < 2000:
        k += 1
        sim.step(0.0, -t_s * 0.9 * (1.0 + k * 1e-4), 1e-3)
    load_at_breakaway = t_s * 0.9 * (1.0 + k * 1e-4)
    assert load_at_breakaway == pytest.approx(t_s, rel=2e-4)
    assert math.isfinite(sim.output_angle)


def test_kernel_agrees_with_the_event_located_reference():
    # Both shafts with friction, the article's 8′ backlash, a load that reverses every
    # 0.25 s at 1.3·T_s and a small motor torque: slides, stops, sticks, breaks away
    # again, and the teeth cross the gap; 10 ms periods, 1.5 s.
    from swg_actuator.reference import integrate_held_lossy
    t_s = RATIO_S * T_C
    sim = _gear('stick_slip', **{'output.viscous_friction': 0.5, 'gear.backlash': 8 * ARCMIN})
    x_ref = sim.x.copy()
    worst = 0.0
    stuck_seen = 0
    for k in range(150):
        load = (1.3 if (k // 25) % 2 == 0 else -1.3) * t_s
        motor = 0.01
        sim.step(motor, load, 0.01)
        x_ref, _ = integrate_held_lossy(x_ref, sim.p, motor * 80.0, load, 0.01)
        worst = max(worst, abs(sim.x[dyn.X_TO] - x_ref[dyn.X_TO]),
                    abs(sim.x[dyn.X_TI] - x_ref[dyn.X_TI]))
        stuck_seen += sim.x[dyn.X_WO] == 0.0
    assert stuck_seen > 0                # the run does stick between the slides
    assert worst <= 1e-6, f'kernel vs reference: {worst:.3g} rad'
