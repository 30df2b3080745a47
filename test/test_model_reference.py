"""The reference solution is independent of the kernel and agrees with it pointwise.

Specification:

* the reference's regime classification, frozen-regime right-hand side and
  mesh torque (written again from the equations in plain Python) agree with
  the numba kernel's at random states covering every regime: both flanks and
  the gap, all four contact modes, all three stiffness segments, both
  hysteresis directions;
* the reference's max/min form of the contact law equals the regime form;
* the reference is converged: DOP853 at rtol 1e-11 and Radau at rtol 1e-10
  agree to 1e-10 rad on a closed-loop run with backlash impacts.
"""

import numpy as np
import pytest

from swg_actuator.model import dynamics as dyn
from swg_actuator import reference as ref
from swg_actuator.model.parameters import preset, to_vector
from swg_actuator.scenario import Scenario

MODES = {dyn.FREE: ref.FREE, dyn.DAMPED: ref.DAMPED, dyn.LIMITED: ref.LIMITED,
         dyn.SEPARATING: ref.SEPARATING}


def _random_states(p, n, rng):
    """States whose deflection and relative speed span gap, flanks, segments and modes."""
    beta = p[dyn.P_BETA]
    span = 0.02 if p[dyn.P_PIECEWISE] else 0.004     # beyond φ2 = 0.01375 rad
    x = np.empty((n, dyn.N_STATE))
    x[:, dyn.X_TO] = rng.uniform(-1.0, 1.0, n)
    delta = rng.choice([-1.0, 1.0], n) * (beta + rng.uniform(-0.5 * beta - 1e-4, span, n))
    # θ_i so that Δ = θ_i − θ_o − e_TE(θ_i) hits the target (fixed point, |2i·e_TE| < 1).
    ti = x[:, dyn.X_TO] + delta
    for _ in range(60):
        te = p[dyn.P_TE] * np.sin(2.0 * p[dyn.P_RATIO] * ti + p[dyn.P_TE_PHASE])
        ti = x[:, dyn.X_TO] + delta + te
    x[:, dyn.X_TI] = ti
    x[:, dyn.X_WO] = rng.uniform(-2.0, 2.0, n)
    x[:, dyn.X_WI] = x[:, dyn.X_WO] + rng.uniform(-30.0, 30.0, n)
    th = p[dyn.P_TH]
    x[:, dyn.X_Z] = rng.uniform(-th, th, n) if th > 0 else 0.0
    return x


@pytest.mark.parametrize('name', ['article_nominal', 'article_literal', 'catalog_piecewise'])
def test_independent_rhs_matches_kernel_in_every_regime(name):
    p = to_vector(preset(name))
    rng = np.random.default_rng(7)
    seen = set()
    for x in _random_states(p, 1500, rng):
        side, mode, seg, hdir = dyn.classify(x, p)
        reg = ref.regime(x, p)
        assert reg == (side, MODES[mode], seg, hdir), x
        seen.add(reg)
        t_in, t_load = rng.uniform(-500.0, 500.0), rng.uniform(-20.0, 20.0)
        want = ref.rhs(x, p, reg, t_in, t_load)
        got = dyn.rhs_auto(x, p, t_in, t_load)
        scale = np.abs(want) + np.array([1.0, 1.0 / p[dyn.P_JI], 1.0, 1.0 / p[dyn.P_JO], 1.0])
        np.testing.assert_array_less(np.abs(got - want), 1e-12 * scale, err_msg=str(x))
        tg = ref.mesh_torque(x, p)
        assert abs(dyn.mesh_torque(x, p) - tg) <= 1e-12 * (1.0 + abs(tg))
    modes = {(r[0], r[1]) for r in seen}
    for s in (1, -1):
        for m in (ref.DAMPED, ref.LIMITED, ref.SEPARATING):
            assert (s, m) in modes, f'regime (flank {s}, {m}) never sampled'
    assert (0, ref.FREE) in modes
    if p[dyn.P_PIECEWISE]:
        assert {r[2] for r in seen} == {0, 1, 2}
    if p[dyn.P_TH] > 0:
        assert {r[3] for r in seen if r[0] != 0} == {-1, 1}


def test_max_min_contact_law_equals_regime_form():
    p = to_vector(preset('catalog_piecewise'))
    rng = np.random.default_rng(3)
    for x in _random_states(p, 1000, rng):
        reg = ref.regime(x, p)
        # T_g from the frozen-regime RHS: J_o·ω̇_o + f_o·ω_o + friction with no load.
        d = ref.rhs(x, p, reg, 0.0, 0.0)
        d_free = ref.rhs(x, p, (0, ref.FREE, 0, 0), 0.0, 0.0)
        tg_regime = (d[dyn.X_WO] - d_free[dyn.X_WO]) * p[dyn.P_JO]
        tg = ref.mesh_torque(x, p)
        assert abs(tg_regime - tg) <= 1e-9 * (1.0 + abs(tg))


def test_reference_is_converged():
    values = preset('article_nominal')
    sc = Scenario(duration=0.4, dt=1e-3,
                  setpoint={'waveform': 'sine', 'amplitude': 0.05, 'frequency': 2.0,
                            'start_delay': 0.05})
    a = ref.simulate_reference(values, sc)                       # DOP853, rtol 1e-11
    b = ref.simulate_reference(values, sc, method='Radau', rtol=1e-10, atol=1e-13)
    assert a.stats['events'] > 10                                # impacts happened
    assert a.stats['events'] == b.stats['events']
    assert np.abs(a.output_angle - b.output_angle).max() <= 1e-10
    assert np.abs(a.motor_angle - b.motor_angle).max() <= 1e-10 * 80.0


def test_open_loop_held_torque_run_matches_kernel():
    # Held motor torque through backlash impacts: samples from t_eval across
    # event restarts equal the kernel's state at the same instants.
    values = preset('article_nominal', **{'gear.mesh_damping': 20.0})
    p = to_vector(values)
    beta = p[dyn.P_BETA]
    x0 = np.array([-beta, 0.0, 0.0, 0.0, 0.0])     # teeth on the − flank, torque pushes +
    tm = 2.0
    times = np.arange(1, 101) * 1e-3
    x_end, samples, events = ref.integrate_held(x0, p, tm * p[dyn.P_RATIO], 0.0, times[-1],
                                                t_eval=times)
    assert events >= 2                            # crosses the gap, hits the + flank
    x = x0.copy()
    stats = np.zeros(3)
    for k, t in enumerate(times):
        dyn.advance(x, p, tm, 0.0, 1e-3, stats)
        # 1e-9 rad on the angles, 1e-6 rad/s on the speeds (which reach 9 rad/s).
        np.testing.assert_array_less(np.abs(x[:4] - samples[k, :4]),
                                     np.array([1e-9, 1e-6, 1e-9, 1e-6]), err_msg=str(t))
    np.testing.assert_array_equal(samples[-1], x_end)


@pytest.mark.parametrize('name', ['article_nominal', 'article_literal'])
def test_linear_fast_path_matches_reference_and_general_path(name):
    # The article's model runs on dynamics._rk4_linear; it must be the same
    # right-hand side and the same RK4 step as the general path.
    p = to_vector(preset(name))
    assert dyn._is_simple(p)
    assert not dyn._is_simple(to_vector(preset('catalog_piecewise')))
    rng = np.random.default_rng(5)
    for x in _random_states(p, 500, rng):
        reg = ref.regime(x, p)
        side, mode, _, _ = dyn.classify(x, p)
        t_in, t_load = rng.uniform(-500.0, 500.0), rng.uniform(-20.0, 20.0)
        want = ref.rhs(x, p, reg, t_in, t_load)
        got = dyn._rhs_linear(x[0], x[1], x[2], x[3], p, side, mode, t_in, t_load)
        assert abs(got[0] - want[1]) <= 1e-12 * (abs(want[1]) + 1.0 / p[dyn.P_JI])
        assert abs(got[1] - want[3]) <= 1e-12 * (abs(want[3]) + 1.0 / p[dyn.P_JO])
        h = 2e-5
        fast = dyn._rk4_linear(x[0], x[1], x[2], x[3], x[4], p, side, mode, t_in, t_load, h)
        general = dyn._rk4(x[0], x[1], x[2], x[3], x[4], p, side, mode, 0, 0, t_in, t_load, h)
        np.testing.assert_allclose(fast, general, rtol=1e-13, atol=1e-15)
