"""Cascaded position/velocity controller law (shared by controller_node and batch runs).

Discrete law, evaluated once per controller period ``dt`` (output-referred)::

    e     = θ_ref − θ_fb
    ė_f  ← ė_f + dt/(τ_d + dt)·((e − e_prev)/dt − ė_f)        (filtered derivative)
    ω_cmd = K_p·e + K_d·ė_f + k_ff·ω_ref                        (position loop, 1/s)
    e_ω   = ω_cmd − ω_fb
    T_o   = K_v·e_ω + I,        I ← I + K_i·e_ω·dt               (velocity PI, N·m at output)
    T_m   = sat(T_o / i, ±T_max)                                 (motor torque, N·m)

Anti-windup by conditional integration: the integrator holds while the
output is saturated and the velocity error would drive it further into
saturation, and |I| never exceeds the torque the motor can deliver.
Feedback comes from the output (θ_o, ω_o) or the motor (θ_m/i, ω_m/i).
"""

from numba import njit
import numpy as np

from swg_actuator import jit_cache

jit_cache.configure()  # before any @njit: a cache per kernel version

__all__ = ['G_KP', 'G_KD', 'G_TAU_D', 'G_FF', 'G_KV', 'G_KI', 'G_TLIM', 'G_RATIO',
           'G_MOTOR_FEEDBACK', 'N_GAINS', 'N_CTRL_STATE', 'controller_update',
           'new_controller_state', 'feedback']

(G_KP, G_KD, G_TAU_D, G_FF, G_KV, G_KI, G_TLIM, G_RATIO, G_MOTOR_FEEDBACK) = range(9)
N_GAINS = 9

# Controller memory: integrator I, previous error, filtered derivative, primed flag.
C_I, C_EPREV, C_DF, C_PRIMED = range(4)
N_CTRL_STATE = 4


def new_controller_state() -> np.ndarray:
    """Return a fresh (zeroed) controller memory vector."""
    return np.zeros(N_CTRL_STATE)


@njit(cache=True, error_model='numpy')
def feedback(gains, motor_angle, motor_velocity, output_angle, output_velocity):
    """(θ_fb, ω_fb) output-referred, from the motor or the output encoder."""
    if gains[G_MOTOR_FEEDBACK] != 0.0:
        i = gains[G_RATIO]
        return motor_angle / i, motor_velocity / i
    return output_angle, output_velocity


@njit(cache=True, error_model='numpy')
def controller_update(state, gains, ref, ref_velocity, fb, fb_velocity, dt):
    """One controller period: return the motor torque command T_m (N·m).

    Parameters
    ----------
    state : ndarray, shape (4,)
        Controller memory, updated in place.
    gains : ndarray, shape (9,)
        [K_p (1/s), K_d (1), τ_d (s), k_ff (1), K_v (N·m·s/rad), K_i (N·m/rad),
        T_max (N·m, motor), i (ratio), motor feedback (0/1)].
    ref, ref_velocity : float
        Setpoint θ_ref (rad) and its rate ω_ref (rad/s) at the output.
    fb, fb_velocity : float
        Feedback angle and velocity, output-referred.
    dt : float
        Controller period (s).
    """
    e = ref - fb
    if state[C_PRIMED] == 0.0:
        state[C_EPREV] = e
        state[C_PRIMED] = 1.0
    raw = (e - state[C_EPREV]) / dt
    state[C_DF] += dt / (gains[G_TAU_D] + dt) * (raw - state[C_DF])
    state[C_EPREV] = e
    w_cmd = gains[G_KP] * e + gains[G_KD] * state[C_DF] + gains[G_FF] * ref_velocity
    ew = w_cmd - fb_velocity
    ratio = gains[G_RATIO]
    tlim_out = gains[G_TLIM] * abs(ratio)
    t_out = gains[G_KV] * ew + state[C_I]
    saturated_high = t_out > tlim_out
    saturated_low = t_out < -tlim_out
    if not ((saturated_high and ew > 0.0) or (saturated_low and ew < 0.0)):
        state[C_I] += gains[G_KI] * ew * dt
        state[C_I] = min(max(state[C_I], -tlim_out), tlim_out)
    t_out = gains[G_KV] * ew + state[C_I]
    tm = t_out / ratio
    return min(max(tm, -gains[G_TLIM]), gains[G_TLIM])
