"""Gear kernel against closed-form results, energy balance and the contact law.

Specification:

* Frequency response.  With no backlash (2β ≤ 1e-10 rad, Modelica
  ElastoBacklash's rule) the mesh is a plain spring-damper
  T_g = K·Δ + C·dΔ/dt through Δ = 0, so the two-mass model is linear at
  every C, and then, with c_i = c_o = 0 and T_i = i·T_m::

      θ_o/T_i = (Cs + K) / (s·[(J_i s + f_i)(J_o s + f_o)·s + (Cs + K)(J_i s + f_i + J_o s + f_o)])

  The simulated open-loop response to a sine motor torque (held per period,
  so the analytic side carries the zero-order-hold factor
  (1 − e^{−jωT})/(jωT)) matches it within 0.05 dB and 0.1° at seven
  frequencies around the 32.7 Hz mesh resonance, for C = 0, 1, 5, 20 and
  100 N·m·s/rad oscillating through Δ = 0 (before the rule the damper
  limiter acted there: +0.42 dB, −1.94° near resonance at C = 5), and for
  C = 5 with a 50 N·m load torque balanced by a motor-torque bias.
* Free vibration: without damping the mesh oscillates at
  ω_n = √(K(J_i + J_o)/(J_i·J_o)) within 0.1 %.
* Passivity: without input, damping and friction the stored energy drifts by
  at most 1e-5 (relative) over 10 s, with and without backlash; with damping
  it never increases from one step to the next.
* Contact law: the mesh torque never pulls (T_g ≥ 0 on the + flank, ≤ 0 on
  the − flank, 0 in the gap) and is continuous at contact start.
"""

import math

import numpy as np
import pytest

from swg_actuator.model import dynamics as dyn
from swg_actuator.model.parameters import natural_frequency, output_referred, preset, to_vector
from swg_actuator.model.simulator import GearSimulator
from swg_actuator.scenario import Scenario, simulate

RATIO = 80.0
DT = 1e-4
#: Sine periods as whole numbers of control periods (so the fit window holds
#: whole periods): 20, 25, 28.6, 31.25, 33.3, 40 and 50 Hz.
PERIOD_SAMPLES = (500, 400, 350, 320, 300, 250, 200)


def _analytic(values, omega):
    """θ_o/T_m at s = jω: i·(Cs + K)/(s·[...]) as in the module docstring."""
    r = output_referred(values)
    s = 1j * omega
    g = r['C'] * s + r['K']
    a = r['J_i'] * s + r['f_i']
    b = r['J_o'] * s + r['f_o']
    return r['ratio'] * g / (s * (a * b * s + g * (a + b)))


def _measured(values, period_samples, amplitude, bias, load, settle, state):
    n_per = period_samples
    f = 1.0 / (n_per * DT)
    fit_periods = max(1, int(round(0.5 * f)))
    duration = settle + fit_periods * n_per * DT
    sc = Scenario(duration=duration, dt=DT, mode='open_loop', load_torque=load,
                  setpoint={'waveform': 'sine', 'amplitude': amplitude, 'frequency': f,
                            'offset': bias, 'start_delay': 0.0})
    tr = simulate(values, sc, state=state)
    w = slice(len(tr.t) - 1 - fit_periods * n_per, len(tr.t) - 1)
    t = tr.t[w]
    omega = 2.0 * math.pi * f
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), t])
    coef, *_ = np.linalg.lstsq(basis, tr.output_angle[w], rcond=None)
    a, b = coef[0], coef[1]
    # Held input samples A·sin(ωt_k): baseband phasor −jA·(1 − e^{−jωT})/(jωT).
    zoh = (1.0 - np.exp(-1j * omega * DT)) / (1j * omega * DT)
    measured = (b - 1j * a) / (-1j * amplitude * zoh)
    return omega, measured, tr


@pytest.mark.parametrize('damping,load,settle', [
    (0.0, 0.0, 6.0), (1.0, 0.0, 6.0), (5.0, 0.0, 2.5), (20.0, 0.0, 2.5), (100.0, 0.0, 2.5),
    (5.0, 50.0, 2.5)], ids=['C=0', 'C=1', 'C=5', 'C=20', 'C=100', 'C=5-preloaded'])
def test_frequency_response_matches_two_mass_transfer_function(damping, load, settle):
    values = preset('article_nominal', **{'gear.backlash': 0.0, 'gear.mesh_damping': damping})
    k = values['gear.stiffness']
    # Start in the static preload deflection Δe = T_l/K (zero without load).
    x0 = [load / k, 0.0, 0.0, 0.0, 0.0]
    for n_per in PERIOD_SAMPLES:
        omega, g_sim, tr = _measured(values, n_per, amplitude=0.2, bias=load / RATIO,
                                     load=load, settle=settle, state=x0)
        g_ref = _analytic(values, omega)
        db = 20.0 * math.log10(abs(g_sim) / abs(g_ref))
        deg = math.degrees(np.angle(g_sim / g_ref))
        assert abs(db) <= 0.05, f'{omega / 2 / math.pi:.2f} Hz: {db:.4f} dB'
        assert abs(deg) <= 0.1, f'{omega / 2 / math.pi:.2f} Hz: {deg:.4f}°'
        if load > 0.0:
            # Loaded: DAMPED everywhere, i.e. |C·dΔ/dt| < K·Δe on the + flank.
            ddelta = tr.motor_velocity / RATIO - tr.output_velocity
            tc = k * tr.elastic_deflection
            assert (tr.contact == 1).all()
            assert (np.abs(damping * ddelta) < tc).all()


def test_free_vibration_at_two_mass_natural_frequency():
    values = preset('article_nominal', **{
        'gear.backlash': 0.0, 'gear.mesh_damping': 0.0, 'motor.viscous_friction': 0.0,
        'output.viscous_friction': 0.0})
    x0 = [1e-3, 0.0, 0.0, 0.0, 0.0]
    sc = Scenario(duration=1.0, dt=DT, mode='open_loop',
                  setpoint={'waveform': 'constant', 'amplitude': 0.0})
    tr = simulate(values, sc, state=x0)
    d = tr.relative_angle
    k = np.nonzero((d[:-1] > 0.0) & (d[1:] <= 0.0))[0]          # downward crossings
    tz = tr.t[k] + DT * d[k] / (d[k] - d[k + 1])
    period = np.polyfit(np.arange(len(tz)), tz, 1)[0]
    r = output_referred(values)
    omega_n = math.sqrt(r['K'] * (r['J_i'] + r['J_o']) / (r['J_i'] * r['J_o']))
    assert len(tz) >= 30
    assert abs(2.0 * math.pi / period / omega_n - 1.0) <= 1e-3
    assert natural_frequency(values) == pytest.approx(omega_n, rel=1e-15)
    # The article's nominal gear: ω_n ≈ 205.7 rad/s (32.7 Hz).
    assert omega_n == pytest.approx(205.7, abs=0.1)


def _lossless(backlash):
    return {'gear.backlash': backlash, 'gear.mesh_damping': 0.0, 'motor.viscous_friction': 0.0,
            'output.viscous_friction': 0.0}


@pytest.mark.parametrize('backlash', [0.0, 8.0 * math.pi / 180 / 60], ids=['no-gap', '8arcmin'])
def test_energy_is_conserved_without_losses(backlash):
    beta = 0.5 * backlash
    # Mesh-mode energy (deflection) plus a relative speed that rattles through the gap.
    sim = GearSimulator(_lossless(backlash), state=[beta + 1e-3, 0.02, 0.0, -0.05, 0.0])
    e0 = sim.energy()
    worst = 0.0
    for _ in range(10000):
        sim.step(0.0, 0.0, 1e-3)
        worst = max(worst, abs(sim.energy() / e0 - 1.0))
    if backlash > 0.0:
        assert sim.stats[1] > 100          # many flank changes located
    else:
        assert sim.stats[1] == 0           # zero backlash: one spring, no regime change
    assert worst <= 1e-5


@pytest.mark.parametrize('name', ['article_nominal', 'article_literal'])
def test_energy_never_increases_with_damping(name):
    values = preset(name, **{'gear.mesh_damping': 20.0})
    beta = 0.5 * values['gear.backlash']
    sim = GearSimulator(values, state=[beta + 2e-3, 0.5, 0.0, -1.0, 0.0])
    e = sim.energy()
    e0 = e
    for _ in range(3000):
        sim.step(0.0, 0.0, 1e-3)
        e_new = sim.energy()
        assert e_new <= e + 1e-13 * e0
        e = e_new
    assert e < e0


@pytest.mark.parametrize('name', ['article_nominal', 'catalog_piecewise'])
def test_mesh_torque_never_pulls(name):
    p = to_vector(preset(name, **{'gear.mesh_damping': 50.0}))
    rng = np.random.default_rng(11)
    beta = p[dyn.P_BETA]
    th = p[dyn.P_TH]
    n_sep = 0
    for _ in range(20000):
        x = np.array([rng.uniform(-3 * beta, 3 * beta), rng.uniform(-50, 50), 0.0,
                      rng.uniform(-5, 5), rng.uniform(-th, th)])
        _, _, side = dyn.deflection(x, p)
        tg = dyn.mesh_torque(x, p)
        assert side * tg >= 0.0, (x, tg)
        if side == 0:
            assert tg == 0.0
        n_sep += side != 0 and tg == 0.0
    assert n_sep > 100                     # separating states were sampled


@pytest.mark.parametrize('ddelta', [-20.0, -1.0, 0.0, 1.0, 20.0])
def test_mesh_torque_is_continuous_at_contact_start(ddelta):
    p = to_vector(preset('article_nominal', **{'gear.mesh_damping': 50.0}))
    beta = p[dyn.P_BETA]
    k = p[dyn.P_K]
    for side in (1, -1):
        for eps in (1e-6, 1e-9, 1e-12):
            x = np.array([side * (beta + eps), ddelta, 0.0, 0.0, 0.0])
            tg = dyn.mesh_torque(x, p)
            # The naive law K·Δe + C·dΔe/dt would give C·dΔ/dt = ±1000 N·m here.
            assert abs(tg) <= 2.0 * k * eps * (1.0 + 1e-12)
            x[0] = side * (beta - eps)
            assert dyn.mesh_torque(x, p) == 0.0
