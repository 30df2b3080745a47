"""Servo-drive model: the cascaded position/velocity/current loops of a drive in CSP/CSV/CST.

A robot joint's command (what ros2_control writes on a ``<command_interface>``) goes
to the drive, not to the motor: the drive closes its own loops on the motor encoder
and produces the motor torque.  Modes (CiA 402 names)::

    CSP (position):  ω_ref = K_p·(θ_cmd − θ_fb) + k_ff·ω_cmd           (1/s, output rad/s)
    CSV (velocity):  ω_ref = ω_cmd
    both:            ω_ref ← sat(ω_ref, ±ω_max)
                     e_ω   = ω_ref − ω_fb
                     T_o   = K_v·e_ω + I,   I ← I + K_i·e_ω·h             (N·m at the output)
                     T_ref = T_o / i + T_cmd / i                          (N·m, motor shaft)
    CST (effort):    T_ref = T_cmd / i                                    (torque at the joint)
    current loop:    T_m ← T_m + (sat(T_ref, ±T_max) − T_m)·(1 − e^{−ω_c·h})

θ_fb comes from the motor encoder (θ_m/i; ``drive.feedback: motor``, as a drive
without a secondary encoder) or a load encoder on the output (θ_o; ``output``);
ω_fb is the motor encoder's ω_m/i in both cases, as dual-loop drives close the
velocity loop on the motor side of the compliant gear.  T_cmd is the
effort command (a torque feed-forward in CSP/CSV, as CiA 402's torque offset) and
ω_cmd the velocity command (velocity offset in CSP).  The closed current loop is a
first-order lag of bandwidth ω_c = 2π·f_c, integrated exactly over each drive
period, so any bandwidth is stable.  The drive runs ``drive.substeps`` times per
simulator period h_sim (h = h_sim/substeps; 4 at 1 kHz gives a 4 kHz
position/velocity loop, below the 8–16 kHz of industrial drives but well above
the mesh resonance).

Gains are set as bandwidths, as drives' auto-tuning does, on the inertia the
tuning assumes (J = J_m·i² + J_o unless ``drive.inertia`` is given)::

    K_p = 2π·f_p (1/s)     K_v = J·2π·f_v (N·m·s/rad)     K_i = K_v·2π·f_i (N·m/rad)

so one set of defaults suits every gear size.  The defaults (f_p 3.2 Hz,
f_v 9.4 Hz, f_i 2.4 Hz) reproduce controller_node's tuning for the article's gear
(K_p 20 1/s, K_v 100 N·m·s/rad, K_i 1500 N·m/rad on J = 1.69 kg·m²).

Anti-windup by conditional integration, as in :mod:`swg_actuator.control.law`: the
integrator holds while the torque is saturated (|T_o + T_cmd| > T_max·|i|, the
feed-forward counted) and the error drives it further, and |I| never exceeds what
the motor can deliver.
"""

import math
from typing import Any, Mapping

from numba import njit
import numpy as np

from swg_actuator import jit_cache
from swg_actuator.schema import ParamSpec, Schema

jit_cache.configure()  # before any @njit: a cache per kernel version

__all__ = ['DRIVE_SCHEMA', 'INTERFACES', 'MODE_POSITION', 'MODE_VELOCITY', 'MODE_EFFORT',
           'mode_of', 'drive_vector', 'drive_torque', 'N_DRIVE', 'N_DRIVE_STATE',
           'U_POSITION', 'U_VELOCITY', 'U_EFFORT', 'N_COMMAND']

#: ros2_control command interfaces the drive serves, in the order of ``mode_of``.
INTERFACES = ('position', 'velocity', 'effort')
MODE_POSITION, MODE_VELOCITY, MODE_EFFORT = 0, 1, 2

# Command vector of one joint: what the command interfaces hold (joint side, SI).
U_POSITION, U_VELOCITY, U_EFFORT = 0, 1, 2
N_COMMAND = 3

# Packed drive vector (derived gains, output-referred): see drive_vector().
(D_MODE, D_KP, D_KV, D_KI, D_FF, D_WMAX, D_WC, D_MOTOR_FB, D_SUBSTEPS) = range(9)
N_DRIVE = 9

# Drive memory: velocity integrator I (N·m at the output), current-loop torque T_m.
S_INTEGRAL, S_TORQUE = 0, 1
N_DRIVE_STATE = 2

DRIVE_SCHEMA = Schema('servo drive', (
    ParamSpec('drive.position_bandwidth', 3.183, 'Hz',
              'Position-loop bandwidth f_p (CSP): K_p = 2π·f_p', symbol='f_p',
              minimum=0.0, maximum=500.0),
    ParamSpec('drive.velocity_bandwidth', 9.42, 'Hz',
              'Velocity-loop bandwidth f_v: K_v = J·2π·f_v on the tuning inertia J',
              symbol='f_v', minimum=0.0, maximum=2000.0),
    ParamSpec('drive.velocity_integral_frequency', 2.387, 'Hz',
              'Velocity-loop integral corner f_i: K_i = K_v·2π·f_i (0 = P only)',
              symbol='f_i', minimum=0.0, maximum=2000.0),
    ParamSpec('drive.velocity_feedforward', 1.0, '1',
              'CSP: share of the velocity command fed forward to the velocity loop',
              symbol='k_ff', minimum=0.0, maximum=2.0),
    ParamSpec('drive.velocity_limit', 10.0, 'rad/s',
              'Limit of the velocity reference at the joint', symbol='ω_max',
              minimum=0.0, maximum=1.0e4, exclusive_min=True),
    ParamSpec('drive.current_bandwidth', 1000.0, 'Hz',
              'Bandwidth of the closed current (torque) loop, a first-order lag',
              symbol='f_c', minimum=1.0, maximum=1.0e5),
    ParamSpec('drive.inertia', 0.0, 'kg·m²',
              'Output-referred inertia the tuning assumes; 0 = the gear\'s own '
              'J_m·i² + J_o', symbol='J', minimum=0.0, maximum=1.0e6),
    ParamSpec('drive.feedback', 'motor', '',
              'Encoder the position loop closes on: motor (θ_m/i) or output (θ_o, a '
              'load encoder); the velocity loop always uses the motor (ω_m/i)',
              choices=('motor', 'output')),
    ParamSpec('drive.substeps', 4, '1',
              'Drive loop updates per simulator period (4 at 1 kHz: a 4 kHz drive)',
              minimum=1, maximum=64),
))


def mode_of(command_interfaces) -> int:
    """Return the drive mode for a joint's declared command interfaces.

    position (with or without velocity/effort offsets) → CSP; velocity (with or
    without effort) → CSV; effort alone → CST.

    Raises
    ------
    ValueError
        For an empty set or an interface the drive cannot serve.
    """
    names = tuple(command_interfaces)
    unknown = [n for n in names if n not in INTERFACES]
    if unknown or not names:
        raise ValueError(f'command interfaces {list(names)!r} refused: the drive serves '
                         f'{", ".join(INTERFACES)} (at least one)')
    if 'position' in names:
        return MODE_POSITION
    if 'velocity' in names:
        return MODE_VELOCITY
    return MODE_EFFORT


def drive_vector(values: Mapping[str, Any], mode: int, tuning_inertia: float) -> np.ndarray:
    """Pack validated drive parameters for :func:`drive_torque` (gains derived).

    Parameters
    ----------
    values : mapping
        ``drive.*`` values (validated by :data:`DRIVE_SCHEMA`).
    mode : int
        MODE_POSITION, MODE_VELOCITY or MODE_EFFORT.
    tuning_inertia : float
        J_m·i² + J_o of the joint's gear (kg·m², output-referred), used when
        ``drive.inertia`` is 0.
    """
    j = values['drive.inertia'] or tuning_inertia
    d = np.zeros(N_DRIVE)
    d[D_MODE] = mode
    d[D_KP] = 2.0 * math.pi * values['drive.position_bandwidth']
    d[D_KV] = j * 2.0 * math.pi * values['drive.velocity_bandwidth']
    d[D_KI] = d[D_KV] * 2.0 * math.pi * values['drive.velocity_integral_frequency']
    d[D_FF] = values['drive.velocity_feedforward']
    d[D_WMAX] = values['drive.velocity_limit']
    d[D_WC] = 2.0 * math.pi * values['drive.current_bandwidth']
    d[D_MOTOR_FB] = 1.0 if values['drive.feedback'] == 'motor' else 0.0
    d[D_SUBSTEPS] = values['drive.substeps']
    return d


@njit(cache=True, error_model='numpy')
def drive_torque(d, s, u, ratio, tlim, theta_i, omega_i, theta_o, omega_o, h):
    """One drive period of length ``h``: update memory ``s``; return the motor torque T_m.

    Parameters
    ----------
    d : ndarray, shape (N_DRIVE,)
        Packed drive vector (:func:`drive_vector`).
    s : ndarray, shape (N_DRIVE_STATE,)
        Drive memory [I, T_m], updated in place.
    u : ndarray, shape (N_COMMAND,)
        Commands at the joint: position (rad), velocity (rad/s), effort (N·m).
    ratio, tlim : float
        Signed gear ratio i and motor torque limit T_max (N·m).
    theta_i, omega_i, theta_o, omega_o : float
        Output-referred gear state (θ_i = θ_m/i is what the motor encoder reads).
    h : float
        Drive period (s).

    Returns
    -------
    float
        Motor torque T_m (N·m at the motor shaft), after the current loop.
    """
    mode = int(d[D_MODE])
    t_ref = u[U_EFFORT] / ratio
    if mode != MODE_EFFORT:
        # The velocity loop always closes on the motor encoder; a load encoder
        # serves the position loop only (dual-loop).  Closing the velocity loop
        # through the compliant mesh puts its resonance inside the loop: at the
        # default tuning the loop gain there is ≈ 2π·f_v/ω_n·Q ≈ 3 for any stiffness
        # (measured: ±0.075 rad limit cycle for a 0.01 rad step on the article gear).
        fb = theta_i if d[D_MOTOR_FB] != 0.0 else theta_o
        fbv = omega_i
        if mode == MODE_POSITION:
            w_ref = d[D_KP] * (u[U_POSITION] - fb) + d[D_FF] * u[U_VELOCITY]
        else:
            w_ref = u[U_VELOCITY]
        w_ref = min(max(w_ref, -d[D_WMAX]), d[D_WMAX])
        ew = w_ref - fbv
        tlim_out = tlim * abs(ratio)
        # Saturation is judged on the total joint torque, feed-forward included: a
        # torque offset (gravity compensation) that uses up the motor's headroom
        # must stop the integrator as well (otherwise it winds up behind the limit).
        t_out = d[D_KV] * ew + s[S_INTEGRAL] + u[U_EFFORT]
        if not ((t_out > tlim_out and ew > 0.0) or (t_out < -tlim_out and ew < 0.0)):
            s[S_INTEGRAL] += d[D_KI] * ew * h
            s[S_INTEGRAL] = min(max(s[S_INTEGRAL], -tlim_out), tlim_out)
        t_ref += (d[D_KV] * ew + s[S_INTEGRAL]) / ratio
    t_ref = min(max(t_ref, -tlim), tlim)
    s[S_TORQUE] += (t_ref - s[S_TORQUE]) * (1.0 - math.exp(-d[D_WC] * h))
    return s[S_TORQUE]
