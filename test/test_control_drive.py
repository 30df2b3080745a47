"""Servo-drive model (:mod:`swg_actuator.control.drive`) against closed-form results.

Specification, each on a one-joint :class:`RobotSimulator` (h = 1 ms):

* Current loop (CST).  A step of joint torque T gives the motor torque
  T_m(t) = T/i·(1 − e^{−ω_c·t}) at the drive instants t = m·h_d, to 1e-12
  relative (the first-order lag is discretised exactly); beyond the motor's
  limit the same law holds with T/i replaced by ±T_max.
* CST on a frictionless gear without backlash: the steady acceleration is
  T/(J_m·i² + J_o).  The momentum J_i·ω_i + J_o·ω_o grows by exactly T per second
  once the current loop has settled; the output velocity's slope differs from it
  only by the decaying mesh oscillation, bounded in closed form below.
* CSV: with the velocity PI the steady velocity error is zero and the integrator
  holds the friction torque (f_i + f_o)·ω; P only (f_i = 0) against a load T_l the
  steady error is (T_l + f·ω_cmd)/(K_v + f), i.e. T_l/K_v without friction.
* CSP: a position step against a held load settles with zero error (integral);
  P only, the error at rest is T_l/(K_p·K_v).  On a rigid gear the step response
  equals the exact sampled model of the documented drive equations, and differs
  from the continuous cascade's closed form
  θ/θ_ref = K_p(K_v s + K_i) / (J s³ + K_v s² + (K_p K_v + K_i) s + K_p K_i)
  only by what the drive period costs (computed, not guessed).
* Anti-windup: after a long torque saturation the velocity overshoot is that of
  the linear loop leaving saturation with an empty integrator, also when a torque
  feed-forward uses up the headroom.
* Modes and tuning: ``mode_of`` maps interfaces to CSP/CSV/CST and refuses others;
  velocity feed-forward removes the steady ramp error (closed form
  e = V/K_p·(1 − k_ff + f/K_v·[P only]) plus the command's sample-and-hold);
  ``drive_vector`` gives the documented gains (article gear: K_p 20 1/s,
  K_v 100 N·m·s/rad, K_i 1500 N·m/rad).
"""

import math

import numpy as np
import pytest
from scipy import signal

from swg_actuator.control import drive
from swg_actuator.model import dynamics as dyn
from swg_actuator.model.parameters import output_referred
from swg_actuator.robot.simulator import RobotSimulator
from swg_actuator.robot.spec import joint_defaults, JointSpec, single_joint_robot
from swg_actuator.schema import ParameterError

H = 1e-3
RATIO = 80.0
FRICTIONLESS = {'motor.viscous_friction': 0.0, 'output.viscous_friction': 0.0}


def _robot(values=None, interfaces=('effort',), state=None):
    return RobotSimulator(single_joint_robot(values or {}, command_interfaces=interfaces),
                          state=state)


def _gains(sim):
    d = sim.D[0]
    return d[drive.D_KP], d[drive.D_KV], d[drive.D_KI]


def _inertia(sim):
    ref = output_referred(sim.values[0])
    return ref['J_i'], ref['J_o']


# -- current loop (CST) --------------------------------------------------------------------

@pytest.mark.parametrize('torque,expected_limit', [(100.0, None), (2000.0, 7.0),
                                                   (-2000.0, -7.0)],
                         ids=['inside', 'saturated+', 'saturated-'])
def test_current_loop_is_an_exact_first_order_lag(torque, expected_limit):
    fc, sub = 50.0, 4
    sim = _robot({'output.inertia': 1.0e5, 'drive.current_bandwidth': fc,
                  'drive.substeps': sub})
    sim.set_command(0, 'effort', torque)
    target = torque / RATIO if expected_limit is None else expected_limit
    wc = 2.0 * math.pi * fc
    for k in range(1, 61):
        sim.step(H)
        expected = target * (1.0 - math.exp(-wc * k * H))   # after 4k drive updates
        assert sim.S[0, drive.S_TORQUE] == pytest.approx(expected, rel=1e-12, abs=0.0)
        # The kernel applies the drive's torque as it is (already within the limit).
        assert sim.applied[0] == sim.S[0, drive.S_TORQUE]
        assert abs(sim.applied[0]) <= 7.0


# -- CST: rigid-body acceleration ---------------------------------------------------------

def test_cst_acceleration_is_torque_over_total_inertia():
    k_mesh, damping, torque = 1.0e6, 5.0, 100.0
    sim = _robot(dict(FRICTIONLESS, **{'gear.backlash': 0.0, 'gear.stiffness': k_mesh,
                                       'gear.mesh_damping': damping}))
    sim.set_command(0, 'effort', torque)
    ji, jo = _inertia(sim)
    j = ji + jo
    alpha = torque / j
    samples = {}
    for k in range(1, 2001):
        sim.step(H)
        if k in (1000, 2000):
            x = sim.X[0]
            samples[k] = (x[dyn.X_WO], ji * x[dyn.X_WI] + jo * x[dyn.X_WO])
    (w1, p1), (w2, p2) = samples[1000], samples[2000]
    # Momentum: d/dt(J_i ω_i + J_o ω_o) = i·T_m = T once T_m has settled (e^{−ω_c t}
    # is 0 in double precision after 1 s); RK4 integrates a constant rate exactly.
    assert (p2 - p1) / 1.0 == pytest.approx(torque, rel=1e-9)
    # ω_o = ω_cm − J_i/J·(ω_i − ω_o).  The step excites the mesh mode with a relative
    # velocity amplitude at most ω_n·Δe_ss (undamped step, Δe_ss = T·J_o/(J·K)),
    # decaying as e^{−ζ·ω_n·t}; over the 1 s window the slope error is at most
    # twice that amplitude at t = 1 s.
    omega_n = math.sqrt(k_mesh * j / (ji * jo))
    zeta = damping / (2.0 * math.sqrt(k_mesh * ji * jo / j))
    amplitude = ji / j * omega_n * torque * jo / (j * k_mesh) * math.exp(-zeta * omega_n)
    assert abs((w2 - w1) / 1.0 - alpha) <= 2.0 * amplitude
    assert 2.0 * amplitude / alpha < 1e-6     # the bound is tight enough to mean it


# -- CSV -----------------------------------------------------------------------------------

def test_csv_pi_has_zero_steady_velocity_error():
    sim = _robot({}, ('velocity',))              # article gear: backlash, friction
    sim.set_command(0, 'velocity', 1.0)
    for _ in range(5000):
        sim.step(H)
    x = sim.X[0]
    assert abs(x[dyn.X_WI] - 1.0) <= 1e-9
    assert abs(x[dyn.X_WO] - 1.0) <= 1e-9
    # The integrator carries the viscous friction torque (f_i + f_o)·ω at the output.
    ref = output_referred(sim.values[0])
    assert sim.S[0, drive.S_INTEGRAL] == pytest.approx(ref['f_i'] + ref['f_o'], rel=1e-9)


@pytest.mark.parametrize('friction', [False, True], ids=['frictionless', 'viscous'])
def test_csv_p_only_steady_error_is_load_over_kv(friction):
    values = {'drive.velocity_integral_frequency': 0.0}
    if not friction:
        values.update(FRICTIONLESS)
    sim = _robot(values, ('velocity',))
    w_cmd, load = 2.0, 50.0
    sim.set_command(0, 'velocity', w_cmd)
    sim.set_load(0, load)
    for _ in range(3000):
        sim.step(H)
    _, kv, ki = _gains(sim)
    assert ki == 0.0
    ref = output_referred(sim.values[0])
    f = ref['f_i'] + ref['f_o']
    # K_v·e = T_l + f·(ω_cmd − e)  →  e = (T_l + f·ω_cmd)/(K_v + f).
    expected = (load + f * w_cmd) / (kv + f)
    if not friction:
        assert expected == load / kv
    assert w_cmd - sim.X[0, dyn.X_WI] == pytest.approx(expected, rel=1e-9)
    assert w_cmd - sim.X[0, dyn.X_WO] == pytest.approx(expected, rel=1e-9)


# -- CSP -----------------------------------------------------------------------------------

@pytest.mark.parametrize('integral', [True, False], ids=['PI', 'P'])
def test_csp_step_against_a_load_settles_with_the_closed_form_error(integral):
    load, target = 50.0, 0.1
    values = {} if integral else {'drive.velocity_integral_frequency': 0.0}
    sim = _robot(values, ('position',))
    sim.set_command(0, 'position', target)
    sim.set_load(0, load)
    for _ in range(4000):
        sim.step(H)
    kp, kv, _ = _gains(sim)
    x = sim.X[0]
    # At rest friction is gone: K_v·(K_p·e − 0) + I = T_l, with I = T_l (PI) or 0 (P).
    expected = 0.0 if integral else load / (kp * kv)
    assert target - x[dyn.X_TI] == pytest.approx(expected, abs=1e-9)
    assert abs(x[dyn.X_WI]) <= 1e-9
    # The output sits behind the motor encoder by the backlash and the mesh deflection.
    beta = 0.5 * sim.values[0]['gear.backlash']
    assert x[dyn.X_TI] - x[dyn.X_TO] == pytest.approx(beta + load / 1.0e4, rel=1e-6)


def _sampled_rigid_step(kp, kv, ki, j, wc, hd, sub, amplitude, n):
    """θ(t_k) of the drive equations (module docstring) on a rigid body J θ̈ = T, exact."""
    a = 1.0 - math.exp(-wc * hd)
    th = w = integral = torque = 0.0
    out = np.zeros(n + 1)
    for k in range(n):
        for _ in range(sub):
            ew = kp * (amplitude - th) - w
            integral += ki * ew * hd
            torque += (kv * ew + integral - torque) * a
            # T held over the drive period: exact ZOH solution of J θ̈ = T.
            th += w * hd + torque * hd * hd / (2.0 * j)
            w += torque * hd / j
        out[k + 1] = th
    return out


def test_csp_step_response_has_the_cascade_closed_form():
    k_mesh, sub, fc, amplitude, n = 1.0e8, 64, 1.0e5, 0.1, 1500
    sim = _robot(dict(FRICTIONLESS, **{'gear.backlash': 0.0, 'gear.stiffness': k_mesh,
                                       'drive.substeps': sub, 'drive.current_bandwidth': fc}),
                 ('position',))
    sim.set_command(0, 'position', amplitude)
    theta = np.zeros(n + 1)
    deflection = 0.0
    for k in range(n):
        sim.step(H)
        theta[k + 1] = sim.X[0, dyn.X_TI]           # the encoder the loop closes on
        deflection = max(deflection, abs(sim.outputs()[0, 7]))
    kp, kv, ki = _gains(sim)
    ji, jo = _inertia(sim)
    j = ji + jo
    t = np.arange(n + 1) * H
    # J s² θ = (K_v + K_i/s)·(K_p(θ_ref − θ) − sθ), multiplied out.
    cascade = signal.lti([kp * kv, kp * ki], [j, kv, kp * kv + ki, kp * ki])
    _, continuous = signal.step(cascade, T=t)
    continuous *= amplitude
    sampled = _sampled_rigid_step(kp, kv, ki, j, 2.0 * math.pi * fc, H / sub, sub,
                                  amplitude, n)
    # 1. The kernel is the sampled model on a compliant gear: the residual is of the
    #    order of the mesh deflection (max |Δe| = 6.2e-7 rad here; measured 1e-7 rad).
    assert deflection < 1e-6
    assert np.abs(theta - sampled).max() <= 2.0 * deflection
    # 2. Sampling at h_d = 15.6 µs (current lag 1.6 µs, e^{−ω_c·h_d} = 5.5e-5) moves
    #    the response off the continuous closed form by the computed amount only,
    #    a loop delay of about 1.4·h_d: 1.5e-4 of the step.
    sampling = np.abs(sampled - continuous).max()
    assert sampling <= 2e-4 * amplitude
    assert np.abs(theta - continuous).max() <= sampling + 2.0 * deflection
    # The closed form's poles are what the gains imply (all real parts < 0) and the
    # step settles: zero steady error by the integral.
    assert (np.roots([j, kv, kp * kv + ki, kp * ki]).real < 0.0).all()
    assert abs(theta[-1] - amplitude) <= 1e-8


@pytest.mark.parametrize('backlash', [0.0, None], ids=['no-backlash', 'article-backlash'])
def test_csp_on_the_load_encoder_is_stable(backlash):
    # drive.feedback = output: position on θ_o, velocity on the motor (dual loop).
    # Closing the velocity loop on ω_o too put the 33 Hz mesh resonance inside it
    # and a 0.01 rad step ended in a ±0.075 rad saturated limit cycle.
    values = {'drive.feedback': 'output'}
    if backlash is not None:
        values['gear.backlash'] = backlash
    sim = _robot(values, ('position',))
    sim.set_command(0, 'position', 0.01)
    late = []
    for k in range(5000):
        sim.step(H)
        if k >= 3000:
            late.append(sim.X[0, dyn.X_TO] - 0.01)
    beta = 0.5 * sim.values[0]['gear.backlash']
    if beta == 0.0:
        assert np.abs(late).max() <= 1e-9
    else:
        # The integral on the load side hunts across the gap (the classic backlash
        # limit cycle), bounded by the gap: measured 1.6 mrad with β = 1.16 mrad.
        assert np.abs(late).max() <= 2.0 * beta


# -- anti-windup ---------------------------------------------------------------------------

def _linear_overshoot(kv, ki, j, e0):
    """Largest negative velocity error of J ė = −K_v·e − I, İ = K_i·e from (e0, I = 0)."""
    a = np.array([[-kv / j, -1.0 / j], [ki, 0.0]])
    ss = signal.StateSpace(a, np.zeros((2, 1)), np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    t = np.linspace(0.0, 3.0, 30001)
    _, y, _ = signal.lsim(ss, np.zeros_like(t), t, X0=[e0, 0.0])
    return -y.min()


@pytest.mark.parametrize('torque_limit,feedforward', [(0.3, 0.0), (7.0, 500.0)],
                         ids=['low-limit', 'feedforward-uses-headroom'])
def test_overshoot_after_long_saturation_is_the_linear_one(torque_limit, feedforward):
    # Velocity step of 5 rad/s: the torque is saturated for 0.33 s (low limit) or
    # 0.12 s (a 500 N·m offset balancing a 500 N·m load leaves 60 N·m of 560).
    # Conditional integration keeps I where it was (0) until K_v·e + T_ff falls below
    # the limit, at e0 = (T_max·i − T_ff)/K_v; from there the loop is linear, and its
    # overshoot is that of the PI loop from (e0, I = 0).  Measured with the drive's
    # integrator running on behind the limit: 5.4x (low limit) and 38x (feed-forward)
    # that; judging saturation without the feed-forward: 33x in the second case.
    values = dict(FRICTIONLESS, **{'motor.torque_limit': torque_limit,
                                   'gear.backlash': 0.0, 'gear.stiffness': 1.0e6})
    spec = single_joint_robot(values, command_interfaces=('velocity', 'effort'))
    preload = feedforward / 1.0e6
    sim = RobotSimulator(spec, state=[preload, 0.0, 0.0, 0.0, 0.0])
    sim.set_command(0, 'effort', feedforward)
    sim.set_load(0, feedforward)
    for _ in range(1000):                           # settle the preloaded start
        sim.step(H)
    w_cmd = 5.0
    sim.set_command(0, 'velocity', w_cmd)
    w = np.zeros(3000)
    saturated = 0
    for k in range(3000):
        sim.step(H)
        w[k] = sim.X[0, dyn.X_WI]
        saturated += abs(sim.applied[0]) >= torque_limit * (1.0 - 1e-9)
    _, kv, ki = _gains(sim)
    ji, jo = _inertia(sim)
    e0 = (torque_limit * RATIO - feedforward) / kv
    predicted = _linear_overshoot(kv, ki, ji + jo, e0)
    overshoot = w.max() - w_cmd
    assert saturated >= 80                          # a long saturation happened
    # 1 %: the 4 kHz drive's sampling delay (≈1.4·h_d = 0.35 ms) against the loop's
    # J/K_v = 17 ms, and the stiff mesh; measured 0.34 % and 0.03 % below.
    assert overshoot == pytest.approx(predicted, rel=0.01)
    assert abs(w[-1] - w_cmd) <= 1e-9


# -- modes, feed-forward, tuning -----------------------------------------------------------

@pytest.mark.parametrize('interfaces,mode', [
    (('position',), drive.MODE_POSITION), (('velocity',), drive.MODE_VELOCITY),
    (('effort',), drive.MODE_EFFORT), (('position', 'velocity'), drive.MODE_POSITION),
    (('velocity', 'position'), drive.MODE_POSITION),
    (('position', 'velocity', 'effort'), drive.MODE_POSITION),
    (('velocity', 'effort'), drive.MODE_VELOCITY), (('effort', 'velocity'), drive.MODE_VELOCITY),
])
def test_mode_of_maps_interfaces_to_csp_csv_cst(interfaces, mode):
    assert drive.mode_of(interfaces) == mode
    assert JointSpec('j', joint_defaults(), interfaces).mode == mode


@pytest.mark.parametrize('interfaces', [(), ('acceleration',), ('position', 'current')])
def test_mode_of_refuses_what_the_drive_cannot_serve(interfaces):
    with pytest.raises(ValueError, match=r'command interfaces .* refused: the drive serves '
                                         r'position, velocity, effort'):
        drive.mode_of(interfaces)
    with pytest.raises(ParameterError, match=r'^joint wrist: command interfaces'):
        JointSpec('wrist', joint_defaults(), interfaces)


@pytest.mark.parametrize('k_ff,integral', [(1.0, True), (0.0, True), (0.0, False),
                                           (0.5, False), (1.0, False)])
def test_velocity_feedforward_removes_the_ramp_error(k_ff, integral):
    values = {'drive.velocity_feedforward': k_ff}
    if not integral:
        values['drive.velocity_integral_frequency'] = 0.0
    sim = _robot(values, ('position', 'velocity'))   # article gear, motor encoder
    v, n = 0.5, 4000
    sub = int(sim.D[0, drive.D_SUBSTEPS])
    lag = np.zeros(n)
    for k in range(n):
        sim.set_command(0, 'position', v * k * H)
        sim.set_command(0, 'velocity', v)
        sim.step(H)
        lag[k] = v * (k + 1) * H - sim.X[0, dyn.X_TI]
    kp, kv, _ = _gains(sim)
    ref = output_referred(sim.values[0])
    f = ref['f_i'] + ref['f_o']
    # Steady ramp, ω = v.  The velocity error's mean over a period is 0 with the
    # integral, f·v/K_v without, and e_ω = K_p·e + (k_ff − 1)·v, so
    #     e = v/K_p·(1 − k_ff + [P only] f/K_v).
    closed_form = v / kp * (1.0 - k_ff + (0.0 if integral else f / kv))
    # The command is a staircase held over each 1 ms period and read by `sub` drive
    # updates at t_k + m·h/sub: on average it is v·h·(sub − 1)/(2·sub) behind the ramp.
    hold = v * H * (sub - 1) / (2.0 * sub)
    steady = lag[-1000:]
    assert np.abs(steady - (closed_form + hold)).max() <= 0.01 * v * H
    if k_ff == 1.0 and integral:
        assert np.abs(steady).max() <= 0.5 * v * H    # "~0": the sample-and-hold only


def test_drive_vector_gains_follow_the_bandwidth_formulas():
    values = joint_defaults()
    ref = output_referred(values)
    j = ref['J_i'] + ref['J_o']
    assert j == pytest.approx(2.2e-4 * 80.0 ** 2 + 0.284, rel=1e-15)
    d = drive.drive_vector(values, drive.MODE_POSITION, j)
    two_pi = 2.0 * math.pi
    assert d[drive.D_KP] == two_pi * values['drive.position_bandwidth']
    assert d[drive.D_KV] == j * two_pi * values['drive.velocity_bandwidth']
    assert d[drive.D_KI] == d[drive.D_KV] * two_pi * values['drive.velocity_integral_frequency']
    # controller_node's tuning of the article gear, within 1 %.
    assert d[drive.D_KP] == pytest.approx(20.0, rel=0.01)
    assert d[drive.D_KV] == pytest.approx(100.0, rel=0.01)
    assert d[drive.D_KI] == pytest.approx(1500.0, rel=0.01)
    assert d[drive.D_WC] == two_pi * values['drive.current_bandwidth']
    assert d[drive.D_MOTOR_FB] == 1.0 and d[drive.D_SUBSTEPS] == 4
    # drive.inertia, when given, replaces the gear's own inertia in the tuning.
    d2 = drive.drive_vector(dict(values, **{'drive.inertia': 3.0}), drive.MODE_POSITION, j)
    assert d2[drive.D_KV] == 3.0 * two_pi * values['drive.velocity_bandwidth']
    out = drive.drive_vector(dict(values, **{'drive.feedback': 'output'}), drive.MODE_EFFORT, j)
    assert out[drive.D_MOTOR_FB] == 0.0 and out[drive.D_MODE] == drive.MODE_EFFORT
