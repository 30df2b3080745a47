"""Discrete cascade law: closed-form checks of the P/PI terms, derivative filter, anti-windup."""

import pytest

from swg_actuator.control import law
from swg_actuator.control.parameters import CONTROLLER_SCHEMA, gains_vector

DT = 1e-3


def gains(**kw):
    """Gains vector from controller parameters (defaults zeroed unless given)."""
    values = {'position.kp': 0.0, 'position.kd': 0.0, 'position.velocity_feedforward': 0.0,
              'velocity.kp': 0.0, 'velocity.ki': 0.0, 'position.derivative_time_constant': 0.0}
    values.update(kw)
    return gains_vector(CONTROLLER_SCHEMA.validate(values))


def update(state, g, ref=0.0, ref_vel=0.0, fb=0.0, fb_vel=0.0, dt=DT):
    return law.controller_update(state, g, ref, ref_vel, fb, fb_vel, dt)


def test_proportional_cascade():
    # T_m = K_v·(K_p·e + k_ff·ω_ref − ω_fb)/i, no integral, no derivative.
    g = gains(**{'position.kp': 20.0, 'velocity.kp': 100.0, 'gear_ratio': 80.0,
                 'position.velocity_feedforward': 0.5})
    tm = update(law.new_controller_state(), g, ref=0.01, ref_vel=0.2, fb=0.004, fb_vel=0.05)
    assert tm == pytest.approx(100.0 * (20.0 * 0.006 + 0.5 * 0.2 - 0.05) / 80.0, rel=1e-14)


def test_integrator_is_forward_euler_of_ki_times_the_velocity_error():
    # Constant velocity error c: after N periods I = K_i·c·dt·N and T_m = (K_v·c + I)/i.
    kv, ki, i, c = 2.0, 300.0, 50.0, 0.01
    g = gains(**{'velocity.kp': kv, 'velocity.ki': ki, 'gear_ratio': i})
    s = law.new_controller_state()
    for n in range(1, 101):
        tm = update(s, g, fb_vel=-c)
        assert s[law.C_I] == pytest.approx(ki * c * DT * n, rel=1e-12)
        assert tm == pytest.approx((kv * c + ki * c * DT * n) / i, rel=1e-12)


def test_derivative_filter_is_a_first_order_lag_of_the_difference_quotient():
    # e steps 0 -> E: the raw difference E/dt enters once, then decays by (1 − a)
    # per period with a = dt/(τ_d + dt).  The first call only primes e_prev (no kick).
    tau, err = 0.004, 0.002
    g = gains(**{'position.kd': 1.0, 'position.derivative_time_constant': tau})
    s = law.new_controller_state()
    update(s, g, ref=0.0)
    assert s[law.C_DF] == 0.0
    a = DT / (tau + DT)
    for k in range(6):
        update(s, g, ref=err)
        assert s[law.C_DF] == pytest.approx(a * (1 - a) ** k * err / DT, rel=1e-12)


def test_no_derivative_kick_on_the_first_period():
    g = gains(**{'position.kd': 5.0, 'velocity.kp': 10.0})
    s = law.new_controller_state()
    update(s, g, ref=1.0)
    assert s[law.C_DF] == 0.0 and s[law.C_PRIMED] == 1.0


def test_unfiltered_derivative_with_zero_time_constant():
    g = gains(**{'position.kd': 2.0, 'velocity.kp': 1.0, 'gear_ratio': 1.0})
    s = law.new_controller_state()
    update(s, g, ref=0.0)
    tm = update(s, g, ref=0.003)
    assert s[law.C_DF] == pytest.approx(0.003 / DT, rel=1e-12)
    assert tm == pytest.approx(2.0 * 0.003 / DT, rel=1e-12)


def test_saturation_at_the_motor_torque_limit_with_either_ratio_sign():
    for ratio in (80.0, -80.0):
        g = gains(**{'velocity.kp': 1e4, 'torque_limit': 3.0, 'gear_ratio': ratio})
        assert update(law.new_controller_state(), g, fb_vel=-1.0) == pytest.approx(
            3.0 if ratio > 0 else -3.0)
        assert update(law.new_controller_state(), g, fb_vel=1.0) == pytest.approx(
            -3.0 if ratio > 0 else 3.0)


def test_anti_windup_holds_the_integrator_while_saturated_the_same_way():
    # K_v·e_ω alone exceeds the limit: integrating would only wind up.
    g = gains(**{'velocity.kp': 1e4, 'velocity.ki': 1e4, 'torque_limit': 2.0,
                 'gear_ratio': 10.0})
    s = law.new_controller_state()
    for _ in range(200):
        assert update(s, g, fb_vel=-1.0) == 2.0
    assert s[law.C_I] == 0.0


def test_integrator_bounded_by_the_deliverable_torque_and_unwinds_at_once():
    # K_v = 0: only the integrator acts; it stops at T_max·|i| (output side) and, when
    # the error reverses, moves back by K_i·|e_ω|·dt in the very next period.
    ki, tmax, i = 1e6, 2.0, 10.0
    g = gains(**{'velocity.ki': ki, 'torque_limit': tmax, 'gear_ratio': i})
    s = law.new_controller_state()
    for _ in range(50):
        tm = update(s, g, fb_vel=-1.0)
    assert s[law.C_I] == tmax * i and tm == tmax
    update(s, g, fb_vel=1e-3)
    assert s[law.C_I] == pytest.approx(tmax * i - ki * 1e-3 * DT, rel=1e-12)


def test_feedback_from_the_motor_is_referred_to_the_output():
    g = gains(**{'gear_ratio': -50.0, 'feedback': 'motor'})
    assert law.feedback(g, 5.0, -10.0, 9.0, 9.0) == pytest.approx((-0.1, 0.2))
    g = gains(**{'gear_ratio': -50.0, 'feedback': 'output'})
    assert law.feedback(g, 5.0, -10.0, 0.3, 0.4) == (0.3, 0.4)
