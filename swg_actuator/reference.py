"""Reference solution of the gear model: scipy ``solve_ivp`` with exact regime switching.

This module is the yardstick for :mod:`swg_actuator.model.dynamics`.  It is
written again from the equations, in plain Python/numpy, and shares with the
numba kernel only the packed parameter layout (``P_*``), the state layout
(``X_*``) and the smooth friction laws F(ω) of the shaft speeds
(:func:`~swg_actuator.model.dynamics.friction_torques`: a closed form, tested on its
own, so a new law is written once and the reference integrates it too)::

    J_i ω̇_i = T_i − M_i − f_i ω_i − c_i θ_i − F_i(ω_i)
    J_o ω̇_o = M_o − T_l − f_o ω_o − c_o θ_o − F_o(ω_o)
    F(ω)    = [T_c + (T_s − T_c)·exp(−(ω/ω_st)²)]·tanh(ω/ω_s),   T_s = r_s·T_c
    θ_m     = i·θ_i
    e       = Σ e_n·sin(nθ_m + φ_n) (n = 1, 2) + e_o·sin(θ_o + φ_o)
    g       = 1 + Σ r_n·cos(nθ_m + ψ_n) (n = 1, 2) + r_o·cos(θ_o + ψ_o)
    Δ       = θ_i − θ_o − e
    Δe      = Δ − s·β   on flank s = ±1 (|Δ| > β),  no torque in the gap
    U       = g·W(Δe),   W = ∫k                (mesh potential)
    T_c     = g·k(Δe) + z,   T_d = C·dΔ/dt
    T_g     = max(0, T_c + min(T_c, T_d))     (s = +1, Modelica ElastoBacklash)
    T_g     = min(0, T_c + max(T_c, T_d))     (s = −1)
    T_g     = T_c + T_d                       (total backlash 2β ≤ 1e-10 rad)
    M_i     = ∂Δ/∂θ_i·T_g + ∂U/∂θ_i|_Δ,   M_o = −∂Δ/∂θ_o·T_g − ∂U/∂θ_o|_Δ
    ż       = σ·dΔ/dt·(1 − sgn(dΔ/dt)·z/T_h)  (Dahl hysteresis, in contact; z = 0 in the gap)

k(Δe) is K·Δe or the catalog law K1/K2/K3 with limit torques T1/T2.
:func:`energy_ledger` integrates the input work and the losses alongside,
so that stored + dissipated − input closes (:func:`energy`, :func:`power`).

How it is solved.  The right-hand side is smooth inside a *regime*
(flank, contact mode, stiffness segment, hysteresis direction) and only
continuous across regime boundaries.  A high-order solver stepping over such
a kink loses its order, so the regime is frozen (each branch extended past its
boundary) and every switching surface is an ``events=`` function of
:func:`scipy.integrate.solve_ivp`:

================================  =========================================
surface                           meaning
================================  =========================================
Δ − β = 0, Δ + β = 0              contact starts / ends on the ± flank
s·(T_c + T_d) = 0                 separation (the damper would pull)
s·T_c = 0                         separation in the LIMITED mode (only with z)
s·(T_c − T_d) = 0                 damper limit T_d = T_c (LIMITED mode)
s·Δe − φ1 = 0, s·Δe − φ2 = 0      piecewise-stiffness breakpoints
dΔ/dt = 0                         hysteresis branch (only with T_h > 0)
================================  =========================================

All events are terminal: the integration stops on the surface, the new
regime is classified and the solver restarts.  The new regime is read at a
probe point 10 ps further along the old regime's vector field (one Heun
step; the located state itself sits on the surface, on either side by
round-off), and each surface is then watched only for crossings *away* from
the side the probe is on, so the surface just crossed cannot fire again at
the restart.  With a mesh harmonic on, the solver step is kept below 0.1 rad
of its phase: in the gap the motion is smooth and steps grow long, and one
long step could cross the oscillating flank and come back unseen.

Closed loop.  :func:`simulate_reference` reproduces
:func:`swg_actuator.scenario.simulate` period by period: at t_k the
controller (:func:`swg_actuator.control.law.controller_update`, called from
Python) reads the state at t_k and its command is held over [t_k, t_k + dt].
"""

import math
from typing import Any, Dict, Mapping, Optional

import numpy as np
from scipy.integrate import solve_ivp

from swg_actuator.control import law
from swg_actuator.control.parameters import (
    CONTROLLER_SCHEMA, gains_vector, SETPOINT_SCHEMA, setpoint_vector)
from swg_actuator.control.signals import signal_value
from swg_actuator.model.dynamics import (
    friction_torques, N_STATE, P_BETA, P_C, P_CI, P_CO, P_FI, P_FO, P_JI, P_JO, P_K, P_K1, P_K2,
    P_PIECEWISE, P_RATIO, P_RIPPLE, P_RIPPLE1, P_RIPPLE1_PHASE, P_RIPPLE_PHASE, P_RIPPLEO,
    P_PRELOAD, P_RIPPLEO_PHASE, P_SIGMA, P_STATIC, P_T1, P_T2, P_TCI, P_TCO,
    P_TE, P_TE1, P_TE1_PHASE, P_TE_PHASE, P_TEO, P_TEO_PHASE, P_TH, P_TLIM, P_VS_I,
    P_VST_I, P_VST_O, P_STICK, P_ETA_F, P_ETA_B, P_PTH, P_NL, P_NL_W0,
    X_TI, X_TO, X_WI, X_WO, X_Z)
from swg_actuator.model.parameters import to_vector, validate

__all__ = ['RTOL', 'ATOL', 'METHOD', 'FREE', 'DAMPED', 'LIMITED', 'SEPARATING',
           'regime', 'rhs', 'mesh_torque', 'energy', 'power', 'surfaces', 'integrate_held',
           'energy_ledger', 'simulate_reference', 'stick_regime', 'integrate_held_lossy']

#: Default relative and absolute tolerance of the reference integration.
RTOL = 1e-11
ATOL = 1e-13
#: Default solver: explicit 8th order with 7th-order dense output for the
#: event roots.  Inside one regime the problem is not stiff at the presets'
#: rates, and DOP853 is several times faster than Radau at these tolerances.
METHOD = 'DOP853'
#: Longest solver step of the loss model's integration (s).  solve_ivp sees an event
#: only as a sign change between the ends of a step; while a shaft sticks the field is
#: slow and DOP853's steps grow past a surface crossed and crossed back within one step
#: (seen: a switch at 0.36 s of a reversing drive missed, 1.9e-4 rad off the kernel, on
#: one CPU and not another; a 1e-13 rad/s change of the state made or unmade the miss).
#: With 1 ms steps the result no longer depends on it.
MAX_STEP_LOSSY = 1e-3

# Contact modes (same meaning as in the kernel; numbered independently here).
FREE, DAMPED, LIMITED, SEPARATING = 'free', 'damped', 'limited', 'separating'

#: Probe distance past a located switch, in seconds (see module docstring).
_PROBE = 1e-11


def _harmonics(x, p):
    """Transmission error, stiffness factor and their slopes at the state's angles.

    Returns (e, ∂e/∂θ_m, ∂e/∂θ_o, g, ∂g/∂θ_m, ∂g/∂θ_o) for
    e = Σ e_k·sin(n_k·θ + φ_k) and g = 1 + Σ r_k·cos(n_k·θ + ψ_k) over the
    harmonics 2× and 1× of the wave-generator angle θ_m = i·θ_i and 1× of θ_o.
    """
    if (p[P_TE] == 0.0 and p[P_TE1] == 0.0 and p[P_TEO] == 0.0 and p[P_RIPPLE] == 0.0
            and p[P_RIPPLE1] == 0.0 and p[P_RIPPLEO] == 0.0):
        return 0.0, 0.0, 0.0, 1.0, 0.0, 0.0
    theta_m = p[P_RATIO] * x[X_TI]
    theta_o = x[X_TO]
    te = ((p[P_TE], p[P_TE_PHASE], 2.0, theta_m, 'm'),
          (p[P_TE1], p[P_TE1_PHASE], 1.0, theta_m, 'm'),
          (p[P_TEO], p[P_TEO_PHASE], 1.0, theta_o, 'o'))
    ripple = ((p[P_RIPPLE], p[P_RIPPLE_PHASE], 2.0, theta_m, 'm'),
              (p[P_RIPPLE1], p[P_RIPPLE1_PHASE], 1.0, theta_m, 'm'),
              (p[P_RIPPLEO], p[P_RIPPLEO_PHASE], 1.0, theta_o, 'o'))
    e, g = 0.0, 1.0
    de = {'m': 0.0, 'o': 0.0}
    dg = {'m': 0.0, 'o': 0.0}
    for amp, phase, n, angle, var in te:
        e += amp * math.sin(n * angle + phase)
        de[var] += amp * n * math.cos(n * angle + phase)
    for amp, phase, n, angle, var in ripple:
        g += amp * math.cos(n * angle + phase)
        dg[var] -= amp * n * math.sin(n * angle + phase)
    return e, de['m'], de['o'], g, dg['m'], dg['o']


def _bonded(p):
    """Modelica's rule: total backlash 2β ≤ 1e-10 rad makes the mesh a plain spring-damper."""
    return 2.0 * p[P_BETA] <= 1e-10


def _kinematics(x, p):
    """(Δ, dΔ/dt) with the kinematic transmission error removed (rad, rad/s).

    Δ = θ_i − θ_o − e(iθ_i, θ_o), dΔ/dt = (1 − i·∂e/∂θ_m)·ω_i − (1 + ∂e/∂θ_o)·ω_o.
    """
    e, e_m, e_o, _, _, _ = _harmonics(x, p)
    delta = x[X_TI] - x[X_TO] - e
    ddelta = (1.0 - p[P_RATIO] * e_m) * x[X_WI] - (1.0 + e_o) * x[X_WO]
    return delta, ddelta


def _breakpoints(p):
    """Deflections φ1 = T1/K1 and φ2 = φ1 + (T2 − T1)/K2 of the catalog law (rad)."""
    phi1 = p[P_T1] / p[P_K1]
    return phi1, phi1 + (p[P_T2] - p[P_T1]) / p[P_K2]


def _law(a, seg, p):
    """Ripple-free spring torque magnitude k(a) and strain energy W(a) for a ≥ 0 (N·m, J)."""
    if p[P_PIECEWISE] == 0.0:
        return p[P_K] * a, 0.5 * p[P_K] * a * a
    phi1, phi2 = _breakpoints(p)
    w1 = 0.5 * p[P_T1] * phi1
    if seg == 0:
        return p[P_K1] * a, 0.5 * p[P_K1] * a * a
    if seg == 1:
        return (p[P_T1] + p[P_K2] * (a - phi1),
                w1 + p[P_T1] * (a - phi1) + 0.5 * p[P_K2] * (a - phi1) ** 2)
    w2 = w1 + 0.5 * (p[P_T1] + p[P_T2]) * (phi2 - phi1)
    return (p[P_T2] + p[P_K] * (a - phi2),
            w2 + p[P_T2] * (a - phi2) + 0.5 * p[P_K] * (a - phi2) ** 2)


def _spring(a, seg, x, p):
    """Spring torque magnitude g·k(a) for deflection magnitude a ≥ 0 on segment ``seg`` (N·m)."""
    return _law(a, seg, p)[0] * _harmonics(x, p)[3]


def _segment(a, p):
    if p[P_PIECEWISE] == 0.0:
        return 0
    phi1, phi2 = _breakpoints(p)
    return 0 if a <= phi1 else (1 if a <= phi2 else 2)


def _flank(x, p):
    """(s, a, sign): flank, deflection magnitude a ≥ 0 and the sign of the spring torque.

    s = 0 in the gap.  Zero backlash: s = +1 always (one regime), a = |Δ| and
    the torque takes the sign of Δ.
    """
    delta, _ = _kinematics(x, p)
    beta = p[P_BETA]
    if _bonded(p):
        return 1, abs(delta), (1.0 if delta >= 0.0 else -1.0)
    if delta > beta:
        return 1, delta - beta, 1.0
    if delta < -beta:
        return -1, -delta - beta, -1.0
    return 0, 0.0, 0.0


def _preload_offset(p):
    """Flank deflection δ_p (rad) at the preload T_p, k(δ_p) = T_p; 0 if none or backlash."""
    tp = p[P_PRELOAD]
    if tp <= 0.0 or not _bonded(p):
        return 0.0
    if p[P_PIECEWISE] == 0.0:
        return tp / p[P_K]
    phi1, phi2 = _breakpoints(p)
    if tp <= p[P_T1]:
        return tp / p[P_K1]
    if tp <= p[P_T2]:
        return phi1 + (tp - p[P_T1]) / p[P_K2]
    return phi2 + (tp - p[P_T2]) / p[P_K]


def _state_segment(x, p):
    """Stiffness segment at ``x``.

    Preloaded: (0 if lifted, else 1 + segment) of δ_p + Δ, plus 4·(the same of δ_p − Δ).
    """
    delta, _ = _kinematics(x, p)
    dp = _preload_offset(p)
    if dp > 0.0:
        sp, sm = dp + delta, dp - delta
        return ((0 if sp <= 0.0 else 1 + _segment(sp, p))
                + 4 * (0 if sm <= 0.0 else 1 + _segment(sm, p)))
    return _segment(_flank(x, p)[1], p)


def _elastic_ref(x, p, s, seg):
    """(k, W): ripple-free spring torque on Δ (signed, N·m) and strain energy (J), frozen seg.

    Flank s with backlash: s·k(s·Δe), W(s·Δe), s·Δe continued past contact
    end.  Zero backlash: sgn(Δ)·k(|Δ|).  Preloaded: k(δ_p + Δ) − k(δ_p − Δ)
    and W(δ_p + Δ) + W(δ_p − Δ) − 2W(δ_p), over the flanks in contact.
    """
    delta, _ = _kinematics(x, p)
    dp = _preload_offset(p)
    if dp > 0.0:
        k = w = 0.0
        if seg % 4:
            kp, wp = _law(dp + delta, seg % 4 - 1, p)
            k, w = k + kp, w + wp
        if seg // 4:
            km, wm = _law(dp - delta, seg // 4 - 1, p)
            k, w = k - km, w + wm
        return k, w - 2.0 * _law(dp, _segment(dp, p), p)[1]
    if _bonded(p):
        a, sign = abs(delta), (1.0 if delta >= 0.0 else -1.0)
    else:
        a, sign = s * (delta - s * p[P_BETA]), float(s)
    k, w = _law(a, seg, p)
    return sign * k, w


def regime(x, p):
    """Regime of state ``x``: (flank s, mode, stiffness segment, hysteresis direction).

    s = +1/−1 when Δ > β / Δ < −β, else 0 (the gap, mode ``'free'``).  On
    flank s, with u = s·T_c and v = s·T_d: ``'separating'`` if
    u + min(u, v) ≤ 0, else ``'damped'`` if v ≤ u, else ``'limited'``.
    Zero backlash: (1, ``'damped'``, segment, ·) everywhere.
    The hysteresis direction is sgn(dΔ/dt) (+1 at 0) when T_h > 0, else 0.
    """
    _, ddelta = _kinematics(x, p)
    s = _flank(x, p)[0]
    if s == 0:
        return 0, FREE, 0, 0
    seg = _state_segment(x, p)
    hdir = 0 if p[P_TH] <= 0.0 else (1 if ddelta >= 0.0 else -1)
    if _bonded(p):
        return 1, DAMPED, seg, hdir
    tc = _elastic_ref(x, p, s, seg)[0] * _harmonics(x, p)[3] + x[X_Z]
    # Flank-signed torques: positive when they push the driven flank.
    u = s * tc
    v = s * p[P_C] * ddelta
    if u + min(u, v) <= 0.0:
        mode = SEPARATING
    elif v <= u:
        mode = DAMPED
    else:
        mode = LIMITED
    return s, mode, seg, hdir


def _contact(x, p, reg):
    """(T_g, T_c, W, dΔ/dt) of the frozen regime: contact-law torque on Δ and its parts."""
    s, mode, seg, _ = reg
    _, ddelta = _kinematics(x, p)
    if s == 0:
        return 0.0, 0.0, 0.0, ddelta
    k, w = _elastic_ref(x, p, s, seg)
    tc = k * _harmonics(x, p)[3] + x[X_Z]
    tg = 0.0
    if mode == DAMPED:
        tg = tc + p[P_C] * ddelta
    elif mode == LIMITED:
        tg = 2.0 * tc
    return tg, tc, w, ddelta


def _mesh_forces(x, p, reg):
    """Mesh torques (on the input, on the output) of the frozen regime (N·m).

    U = g·W(Δe) with Δ = θ_i − θ_o − e; the contact-law torque T_g acts on
    Δ, so by virtual work the input receives −(∂Δ/∂θ_i·T_g + ∂U/∂θ_m·i)|_Δ
    and the output −(∂Δ/∂θ_o·T_g + ∂U/∂θ_o|_Δ).  Returned with the sign
    convention of the equations of motion: input −T_in, output +T_out.
    """
    if reg[0] == 0:
        return 0.0, 0.0
    tg, _, w, _ = _contact(x, p, reg)
    _, e_m, e_o, _, g_m, g_o = _harmonics(x, p)
    i = p[P_RATIO]
    return (1.0 - i * e_m) * tg + i * g_m * w, (1.0 + e_o) * tg - g_o * w


def mesh_torque(x, p):
    """Return the mesh torque on the output (N·m), the contact law in its max/min form.

    T_g = max(0, T_c + min(T_c, T_d)) on the + flank (min/max mirrored on
    the − flank, T_c + T_d with zero backlash), then a_o·T_g − g_o·W.
    """
    s = _flank(x, p)[0]
    if s == 0:
        return 0.0
    _, ddelta = _kinematics(x, p)
    k, w = _elastic_ref(x, p, s, _state_segment(x, p))
    tc = k * _harmonics(x, p)[3] + x[X_Z]
    td = p[P_C] * ddelta
    if _bonded(p):
        tg = tc + td
    elif s > 0:
        tg = max(0.0, tc + min(tc, td))
    else:
        tg = min(0.0, tc + max(tc, td))
    _, _, e_o, _, _, g_o = _harmonics(x, p)
    return (1.0 + e_o) * tg - g_o * w


def rhs(x, p, reg, t_in, t_load):
    """Time derivative of ``x`` with regime ``reg`` frozen (each branch extended).

    Parameters
    ----------
    x : array_like, shape (5,)
        State [θ_i (rad), ω_i (rad/s), θ_o (rad), ω_o (rad/s), z (N·m)].
    p : ndarray
        Packed, output-referred parameters (:func:`to_vector`).
    reg : tuple
        (s, mode, segment, hysteresis direction) from :func:`regime`.
    t_in, t_load : float
        Output-referred input torque T_i = i·T_m and load torque T_l (N·m).

    Returns
    -------
    ndarray, shape (5,)
        [ω_i, ω̇_i, ω_o, ω̇_o, ż].
    """
    s, _, _, hdir = reg
    m_in, m_out = _mesh_forces(x, p, reg)
    dz = 0.0
    if s != 0 and p[P_TH] > 0.0:
        _, ddelta = _kinematics(x, p)
        dz = p[P_SIGMA] * ddelta * (1.0 - hdir * x[X_Z] / p[P_TH])
    wi, wo = x[X_WI], x[X_WO]
    f_i, f_o = friction_torques(wi, wo, p)
    loss_i = p[P_FI] * wi + p[P_CI] * x[X_TI] + f_i
    loss_o = p[P_FO] * wo + p[P_CO] * x[X_TO] + f_o
    return np.array([wi, (t_in - m_in - loss_i) / p[P_JI],
                     wo, (m_out - t_load - loss_o) / p[P_JO], dz])


def energy(x, p):
    """Return the stored energy in J: ½J_iω_i² + ½J_oω_o² + g·W(Δe) + ½c_iθ_i² + ½c_oθ_o²."""
    s = _flank(x, p)[0]
    u = 0.0
    if s != 0:
        u = _elastic_ref(x, p, s, _state_segment(x, p))[1] * _harmonics(x, p)[3]
    return (0.5 * p[P_JI] * x[X_WI] ** 2 + 0.5 * p[P_JO] * x[X_WO] ** 2 + u
            + 0.5 * p[P_CI] * x[X_TI] ** 2 + 0.5 * p[P_CO] * x[X_TO] ** 2)


def power(x, p, reg, t_in, t_load):
    """(P_in, P_loss) in W: work rate of the applied torques, and of every loss.

    P_loss = (T_g − g·k)·dΔ/dt (damper, limiter, Dahl torque) + the viscous
    and Coulomb friction powers; dE/dt = P_in − P_loss for E = :func:`energy`.
    """
    tg, tc, _, ddelta = _contact(x, p, reg)
    wi, wo = x[X_WI], x[X_WO]
    f_i, f_o = friction_torques(wi, wo, p)
    loss = (p[P_FI] * wi + f_i) * wi + (p[P_FO] * wo + f_o) * wo
    if reg[0] != 0:
        loss += (tg - (tc - x[X_Z])) * ddelta
    return t_in * wi - t_load * wo, loss


def surfaces(x, p, reg):
    """Values of the switching functions that bound regime ``reg`` at state ``x``.

    Returns a list; each entry changes sign where the regime changes (see the
    table in the module docstring).  In the gap: [Δ − β, Δ + β].  On flank s:
    [s·Δe, s·(T_c + T_d), s·T_c, s·(T_c − T_d)] + [s·Δe − φ1, s·Δe − φ2] (piecewise)
    + [dΔ/dt] (hysteresis).  Zero backlash: the breakpoints in |Δ| and dΔ/dt only;
    preloaded: the lift-off surfaces δ_p ± Δ and each flank's breakpoints.
    """
    s, _, seg, _ = reg
    delta, ddelta = _kinematics(x, p)
    beta = p[P_BETA]
    if s == 0:
        return [delta - beta, delta + beta]
    dp = _preload_offset(p)
    if dp > 0.0:
        flanks = [dp + delta, dp - delta]         # lift-off of either flank
        out = list(flanks)
    elif _bonded(p):
        flanks = [abs(delta)]
        out = []
    else:
        a = s * (delta - s * beta)
        flanks = [a]
        tc = s * _spring(a, seg, x, p) + x[X_Z]
        td = p[P_C] * ddelta
        out = [a, s * (tc + td), s * tc, s * (tc - td)]
    if p[P_PIECEWISE] != 0.0:
        phi1, phi2 = _breakpoints(p)
        for a in flanks:
            out += [a - phi1, a - phi2]
    if p[P_TH] > 0.0:
        out.append(ddelta)
    return out


def _event(j, direction):
    def g(t, y, p, reg, t_in, t_load):
        return surfaces(y, p, reg)[j]
    g.terminal = True
    g.direction = direction
    return g


def integrate_held(x0, p, t_in, t_load, duration, t_eval=None, method=METHOD,
                   rtol=RTOL, atol=ATOL, max_events=100000):
    """Integrate the gear with held torques, switching regimes at located events.

    Parameters
    ----------
    x0 : array_like, shape (5,)
        Initial state.
    p : ndarray
        Packed parameters (:func:`swg_actuator.model.parameters.to_vector`).
    t_in : float
        Output-referred input torque T_i = i·T_m (N·m), already saturated.
    t_load : float
        Load torque T_l on the output (N·m).
    duration : float
        Length of the interval (s).
    t_eval : array_like, optional
        Times in [0, duration] at which to return the state as well.
    method, rtol, atol : optional
        Passed to :func:`scipy.integrate.solve_ivp`.
    max_events : int
        Safety limit on the number of restarts.

    Returns
    -------
    x : ndarray, shape (5,)
        State at ``duration``.
    samples : ndarray, shape (len(t_eval), 5) or None
        States at ``t_eval``.
    events : int
        Number of regime switches located.
    """
    x, samples, events = _integrate(x0, p, t_in, t_load, duration, t_eval, method, rtol, atol,
                                    max_events, ledger=False)
    return x, samples, events


def energy_ledger(x0, p, t_in, t_load, duration, method=METHOD, rtol=RTOL, atol=ATOL,
                  max_events=100000):
    """Integrate like :func:`integrate_held`, with the input work and the losses alongside.

    The state is extended by W_in = ∫P_in dt and W_loss = ∫P_loss dt
    (:func:`power`), integrated by the same solver with the same events, so
    that E(t) − E(0) + W_loss − W_in = 0 up to the solver's tolerance when
    the mesh forces are the gradient of the stored energy (:func:`energy`).

    Returns
    -------
    x : ndarray, shape (5,)
        State at ``duration``.
    w_in, w_loss : float
        Input work and dissipated energy over the interval (J).
    events : int
        Number of regime switches located.
    """
    y, _, events = _integrate(x0, p, t_in, t_load, duration, None, method, rtol, atol,
                              max_events, ledger=True)
    return y[:N_STATE].copy(), y[N_STATE], y[N_STATE + 1], events


def _integrate(x0, p, t_in, t_load, duration, t_eval, method, rtol, atol, max_events, ledger):
    x = np.array(x0, dtype=float)[:N_STATE]
    if ledger:
        x = np.concatenate([x, [0.0, 0.0]])
    n_y = len(x)
    reg, dirs = _probe(x[:N_STATE], p, regime(x, p), t_in, t_load)
    t = 0.0
    want = None if t_eval is None else np.asarray(t_eval, dtype=float)
    samples = None if want is None else np.empty((len(want), N_STATE))
    events = 0
    while True:
        evs = [_event(j, d) for j, d in enumerate(dirs)]
        seg_eval = None
        if want is not None:
            inside = (want >= t) & (want <= duration)
            seg_eval = want[inside]
            # The end time goes last, so the final state is always returned.
            if not len(seg_eval) or seg_eval[-1] < duration:
                seg_eval = np.append(seg_eval, duration)
        fun = _ledger_wrapper if ledger else rhs_wrapper
        sol = solve_ivp(fun, (t, duration), x, method=method, rtol=rtol, atol=atol,
                        events=evs, args=(p, reg, t_in, t_load), t_eval=seg_eval,
                        max_step=_max_step(x, p))
        if not sol.success:
            raise RuntimeError(f'reference integration failed at t = {t}: {sol.message}')
        y = sol.y
        if want is not None:
            # Only the t_eval points before a terminal event are returned.
            y = np.asarray(sol.y, dtype=float).reshape(n_y, -1)
            idx = np.nonzero(inside)[0]
            n = min(y.shape[1], len(idx))
            samples[idx[:n]] = y[:N_STATE, :n].T
        if sol.status != 1:
            return y[:, -1].copy(), samples, events
        # The earliest of the fired events ends this regime.
        fired = [(te[0], j) for j, te in enumerate(sol.t_events) if len(te)]
        t_e, j = min(fired)
        x = sol.y_events[j][0].copy()
        t = t_e
        events += 1
        if events > max_events:
            raise RuntimeError(f'more than {max_events} regime switches (chattering?)')
        old = reg
        reg, dirs = _probe(x[:N_STATE], p, old, t_in, t_load)
        if reg[0] == 0 and old[0] != 0:
            x[X_Z] = 0.0      # the hysteresis memory is lost when the teeth separate


def _max_step(x, p):
    """Longest solver step (s): 0.1 rad of the fastest mesh harmonic's phase, if any is on.

    Events are found from sign changes between solver steps.  In the gap the
    motion is smooth and the steps grow long, but the transmission error
    makes Δ oscillate at up to 2|i·ω_i| + |ω_o|: one long step could cross
    the flank and come back unseen.
    """
    amps = (p[P_TE], p[P_TE1], p[P_TEO], p[P_RIPPLE], p[P_RIPPLE1], p[P_RIPPLEO])
    if not any(amps):
        return np.inf
    rate = 2.0 * abs(p[P_RATIO] * x[X_WI]) + abs(x[X_WO])
    return np.inf if rate == 0.0 else 0.1 / rate


def rhs_wrapper(t, y, p, reg, t_in, t_load):
    """``solve_ivp`` signature of :func:`rhs` (the system is autonomous)."""
    return rhs(y, p, reg, t_in, t_load)


def _ledger_wrapper(t, y, p, reg, t_in, t_load):
    """:func:`rhs` with the input and loss powers appended (for :func:`energy_ledger`)."""
    return np.concatenate([rhs(y, p, reg, t_in, t_load), power(y, p, reg, t_in, t_load)])


def _probe(x, p, reg, t_in, t_load):
    """Regime the trajectory enters from ``x`` and the event directions to watch.

    The state is moved a little along the vector field of ``reg`` (one Heun
    step, second order, so a start at rest still moves by its acceleration);
    the regime at the probe point is the one entered.  Each surface is then
    watched only for crossings away from its sign at the probe
    (direction = −sign).  If a surface is still exactly zero at the probe
    (grazing, or a start at rest on a surface) the probe distance grows,
    from 1e-11 s to at most 1e-7 s.
    """
    tau = _PROBE
    while True:
        f0 = rhs(x, p, reg, t_in, t_load)
        f1 = rhs(x + tau * f0, p, reg, t_in, t_load)
        xp = x + 0.5 * tau * (f0 + f1)
        new = regime(xp, p)
        values = surfaces(xp, p, new)
        if all(v != 0.0 for v in values) or tau >= 1e-7:
            return new, [-math.copysign(1.0, v) if v != 0.0 else 0.0 for v in values]
        tau *= 100.0


def simulate_reference(values: Optional[Mapping[str, Any]], scenario, state=None,
                       method: str = METHOD, rtol: float = RTOL, atol: float = ATOL):
    """Run ``scenario`` like :func:`swg_actuator.scenario.simulate`, to reference accuracy.

    Same timing as the batch kernel: for k = 0 … n, at t_k = k·dt read the
    setpoint and (closed loop) feed the state at t_k to the controller; the
    saturated command T_m is held while the gear is integrated over
    [t_k, t_k + dt] by :func:`integrate_held`.

    Returns
    -------
    swg_actuator.scenario.Trajectory
        With the columns of :data:`swg_actuator.scenario.COLUMNS`; ``stats``
        holds the number of located regime switches.
    """
    from swg_actuator.scenario import COLUMNS, Trajectory
    full: Dict[str, Any] = validate(values or {})
    p = to_vector(full)
    ctrl_values = {'gear_ratio': full['gear.ratio'], 'torque_limit': full['motor.torque_limit']}
    ctrl_values.update(scenario.controller)
    gains = gains_vector(CONTROLLER_SCHEMA.validate(ctrl_values))
    sig = setpoint_vector(SETPOINT_SCHEMA.validate(scenario.setpoint))
    ctrl = law.new_controller_state()
    dt = float(scenario.dt)
    n = int(round(scenario.duration / dt))
    x = np.zeros(N_STATE) if state is None else np.array(state, dtype=float)
    closed = scenario.mode == 'closed_loop'
    i = p[P_RATIO]
    tlim = p[P_TLIM]
    load = float(scenario.load_torque)
    rows = []
    events = 0
    for k in range(n + 1):
        t = k * dt
        ref, vref = signal_value(sig, t)
        if closed:
            fb, fbv = law.feedback(gains, i * x[X_TI], i * x[X_WI], x[X_TO], x[X_WO])
            cmd = law.controller_update(ctrl, gains, ref, vref, fb, fbv, dt)
        else:
            cmd = ref
        tm = min(max(cmd, -tlim), tlim)
        if k % scenario.record_every == 0:
            delta, _ = _kinematics(x, p)
            beta = p[P_BETA]
            side = 1 if delta > beta else (-1 if delta < -beta else 0)
            rows.append((t, ref, vref, i * x[X_TI], i * x[X_WI], x[X_TO], x[X_WO], tm,
                         mesh_torque(x, p), delta, delta - side * beta if side else 0.0,
                         side))
        if k < n:
            x, _, ne = integrate_held(x, p, tm * i, load, dt, method=method,
                                      rtol=rtol, atol=atol)
            events += ne
    data = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    return Trajectory(data, full, scenario, {'events': float(events)})


# -- The losses: stick/slip friction, meshing efficiency, no-load drag ------------------
#
# Written from the laws, independently of the kernel's _advance_lossy.  Stick/slip
# (Karnopp): each shaft slides (s = sgn ω) or, at ω = 0, sticks while its net torque
# without friction |n| ≤ T_s; sliding friction is the Stribeck level
# T_c + (T_s − T_c)e^{−(ω/ω_st)²} against the motion, a stuck shaft has ω̇ = 0.
# Efficiency: with P = T_o·ω_i (T_o the mesh torque on the output) the input shaft
# carries the extra T_o(1/η_f − 1) for P > 0 and −T_o(1 − η_b) for P < 0, times
# min(1, |P|/P_th).  No-load drag on the input: T_NL·ω(ω² + ω_s²)^(−1/6)·ω_0^(−2/3).
# Switching surfaces: ω = 0 while sliding (then ω is set to 0 and the shaft sticks if
# |n| ≤ T_s), n ∓ T_s while stuck, and P, P ∓ P_th with an efficiency below 1.

def _no_coulomb(p):
    q = p.copy()
    q[P_TCI] = 0.0
    q[P_TCO] = 0.0
    return q


def _stick_net(x, p, reg, t_in, t_load):
    """Net torques without friction on the input and output shafts, at ω = 0 (N·m).

    J·ω̇ of :func:`rhs` without the Coulomb terms (the viscous terms vanish at rest).
    """
    dx = rhs(x, _no_coulomb(p), reg, t_in, t_load)
    return dx[1] * p[P_JI], dx[3] * p[P_JO]


def _stick_side(w, n, ts):
    if w != 0.0:
        return 1 if w > 0.0 else -1
    return 0 if abs(n) <= ts else (1 if n > 0.0 else -1)


def stick_regime(x, p, t_in, t_load):
    """Friction regimes (s_i, s_o) of ``x``: −1/+1 sliding, 0 stuck (0, 0 without stick/slip)."""
    if p[P_STICK] == 0.0:
        return 0, 0
    n_i, n_o = _stick_net(x, p, regime(x, p), t_in, t_load)
    return (_stick_side(x[X_WI], n_i, p[P_TCI] * p[P_STATIC]),
            _stick_side(x[X_WO], n_o, p[P_TCO] * p[P_STATIC]))


def _efficiency_on(p):
    return p[P_ETA_F] < 1.0 or p[P_ETA_B] < 1.0


def _mesh_power(x, p, reg):
    """P = T_o·ω_i, the power the input puts into the mesh (W), and T_o (N·m)."""
    t_o = _mesh_forces(x, p, reg)[1]
    return t_o * x[X_WI], t_o


def _input_losses(x, p, reg):
    """Efficiency loss and no-load drag on the input shaft (N·m, opposing)."""
    loss = 0.0
    if _efficiency_on(p):
        power, t_o = _mesh_power(x, p, reg)
        full = t_o * (1.0 / p[P_ETA_F] - 1.0) if power >= 0.0 else -t_o * (1.0 - p[P_ETA_B])
        loss += full * min(1.0, abs(power) / p[P_PTH])
    if p[P_NL] != 0.0:
        w = x[X_WI]
        loss += p[P_NL] * w * (w * w + p[P_VS_I] ** 2) ** (-1.0 / 6.0) * p[P_NL_W0]
    return loss


def _stick_rhs(t, x, p, q, reg, fr, t_in, t_load):
    dx = rhs(x, q, reg, t_in, t_load)          # q: p with the tanh Coulomb terms off
    dx[1] -= _input_losses(x, p, reg) / p[P_JI]
    if p[P_STICK] == 0.0:
        return dx
    for k, (w, tc, vst, j) in enumerate(((X_WI, P_TCI, P_VST_I, P_JI),
                                         (X_WO, P_TCO, P_VST_O, P_JO))):
        if fr[k] == 0:
            dx[w] = 0.0
        else:
            level = p[tc] * (1.0 + (p[P_STATIC] - 1.0) * math.exp(-(x[w] / p[vst]) ** 2))
            dx[w] -= fr[k] * level / p[j]
    return dx


def _stick_surfaces(x, p, reg, fr, t_in, t_load):
    out = list(surfaces(x, p, reg))
    if p[P_STICK] != 0.0:
        n = _stick_net(x, p, reg, t_in, t_load)
        for k, (w, tc) in enumerate(((X_WI, P_TCI), (X_WO, P_TCO))):
            ts = p[tc] * p[P_STATIC]
            out += [x[w]] if fr[k] != 0 else [n[k] - ts, n[k] + ts]
    # In the gap and while separating T_o = 0, so P ≡ 0: no surface there.
    if _efficiency_on(p) and reg[0] != 0 and reg[1] != SEPARATING:
        power = _mesh_power(x, p, reg)[0]
        out += [power - p[P_PTH], power, power + p[P_PTH]]
    return out


def integrate_held_lossy(x0, p, t_in, t_load, duration, method=METHOD, rtol=RTOL,
                         atol=ATOL, max_events=100000):
    """:func:`integrate_held` with the losses: stick/slip, efficiency, no-load drag.

    Returns the state at ``duration`` and the number of located switches.
    """
    q = _no_coulomb(p) if p[P_STICK] != 0.0 else p
    x = np.array(x0, dtype=float)
    t = 0.0
    events = 0
    reg = regime(x, p)
    fr = stick_regime(x, p, t_in, t_load)
    while True:
        # Probe a little along the field to read the regime entered and the signs.
        tau = _PROBE
        while True:
            xp = x + tau * _stick_rhs(0.0, x, p, q, reg, fr, t_in, t_load)
            reg_p = regime(xp, p)
            # Read there too: at a breakaway the located state has |n| = T_s exactly.
            fr_p = stick_regime(xp, p, t_in, t_load)
            values = _stick_surfaces(xp, p, reg_p, fr_p, t_in, t_load)
            if all(v != 0.0 for v in values) or tau >= 1e-7:
                break
            tau *= 100.0
        reg, fr = reg_p, fr_p
        dirs = [-math.copysign(1.0, v) if v != 0.0 else 0.0 for v in values]
        # A sliding shaft's ω = 0 is watched in the direction that ends its slide (a
        # shaft breaking away starts on that surface).
        first = len(surfaces(xp, p, reg))
        for k in range(2):
            if fr[k] != 0:
                dirs[first] = -float(fr[k])
            first += 1 if fr[k] != 0 else 2

        def make(j, d):
            def g(t, y, *args):
                return _stick_surfaces(y, p, reg, fr, t_in, t_load)[j]
            g.terminal = True
            g.direction = d
            return g
        sol = solve_ivp(_stick_rhs, (t, duration), x, method=method, rtol=rtol, atol=atol,
                        max_step=MAX_STEP_LOSSY,
                        events=[make(j, d) for j, d in enumerate(dirs)],
                        args=(p, q, reg, fr, t_in, t_load))
        if not sol.success:
            raise RuntimeError(f'reference integration failed at t = {t}: {sol.message}')
        if sol.status != 1:
            return sol.y[:, -1].copy(), events
        t, j = min((te[0], j) for j, te in enumerate(sol.t_events) if len(te))
        x = sol.y_events[j][0].copy()
        events += 1
        if events > max_events:
            raise RuntimeError(f'more than {max_events} regime switches (chattering?)')
        # A sliding shaft that reached ω = 0: exactly 0, then stuck or reversed by n.
        first = len(surfaces(x, p, reg))
        for k, w in enumerate((X_WI, X_WO)):
            if fr[k] != 0 and j == first:
                x[w] = 0.0
            first += 1 if fr[k] != 0 else 2
        old = reg
        reg = regime(x, p)
        fr = stick_regime(x, p, t_in, t_load)
        if reg[0] == 0 and old[0] != 0:
            x[X_Z] = 0.0
