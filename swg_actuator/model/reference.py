"""Reference solution of the gear model: scipy ``solve_ivp`` with exact regime switching.

This module is the yardstick for :mod:`swg_actuator.model.dynamics`.  It is
written again from the equations, in plain Python/numpy, and shares nothing
with the numba kernel but the packed parameter layout (``P_*``) and the state
layout (``X_*``)::

    J_i ω̇_i = T_i − T_g − f_i ω_i − c_i θ_i − F_i(ω_i)
    J_o ω̇_o = T_g − T_l − f_o ω_o − c_o θ_o − F_o(ω_o)
    F(ω)    = [T_c + (T_s − T_c)·exp(−(ω/ω_st)²)]·tanh(ω/ω_s),   T_s = r_s·T_c
    Δ       = θ_i − θ_o − e_TE·sin(2iθ_i + φ_TE)
    Δe      = Δ − s·β   on flank s = ±1 (|Δ| > β),  no torque in the gap
    T_c     = k(Δe)·(1 + r·cos 2iθ_i) + z,   T_d = C·dΔ/dt
    T_g     = max(0, T_c + min(T_c, T_d))     (s = +1, Modelica ElastoBacklash)
    T_g     = min(0, T_c + max(T_c, T_d))     (s = −1)
    ż       = σ·dΔ/dt·(1 − sgn(dΔ/dt)·z/T_h)  (Dahl hysteresis, in contact; z = 0 in the gap)

k(Δe) is K·Δe or the catalog law K1/K2/K3 with limit torques T1/T2.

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
the restart.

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
    N_STATE, P_BETA, P_C, P_CI, P_CO, P_FI, P_FO, P_JI, P_JO, P_K, P_K1, P_K2,
    P_PIECEWISE, P_RATIO, P_RIPPLE, P_SIGMA, P_STATIC, P_T1, P_T2, P_TCI, P_TCO,
    P_TE, P_TE_PHASE, P_TH, P_TLIM, P_VS_I, P_VS_O, P_VST_I, P_VST_O,
    X_TI, X_TO, X_WI, X_WO, X_Z)
from swg_actuator.model.parameters import to_vector, validate

__all__ = ['RTOL', 'ATOL', 'METHOD', 'FREE', 'DAMPED', 'LIMITED', 'SEPARATING',
           'regime', 'rhs', 'mesh_torque', 'surfaces', 'integrate_held',
           'simulate_reference']

#: Default relative and absolute tolerance of the reference integration.
RTOL = 1e-11
ATOL = 1e-13
#: Default solver: explicit 8th order with 7th-order dense output for the
#: event roots.  Inside one regime the problem is not stiff at the presets'
#: rates, and DOP853 is several times faster than Radau at these tolerances.
METHOD = 'DOP853'

# Contact modes (same meaning as in the kernel; numbered independently here).
FREE, DAMPED, LIMITED, SEPARATING = 'free', 'damped', 'limited', 'separating'

#: Probe distance past a located switch, in seconds (see module docstring).
_PROBE = 1e-11


def _kinematics(x, p):
    """(Δ, dΔ/dt) with the kinematic transmission error removed (rad, rad/s)."""
    e = p[P_TE]
    ti, wi = x[X_TI], x[X_WI]
    delta = ti - x[X_TO]
    ddelta = wi - x[X_WO]
    if e != 0.0:
        i2 = 2.0 * p[P_RATIO]
        arg = i2 * ti + p[P_TE_PHASE]
        delta -= e * math.sin(arg)
        ddelta -= e * math.cos(arg) * i2 * wi
    return delta, ddelta


def _breakpoints(p):
    """Deflections φ1 = T1/K1 and φ2 = φ1 + (T2 − T1)/K2 of the catalog law (rad)."""
    phi1 = p[P_T1] / p[P_K1]
    return phi1, phi1 + (p[P_T2] - p[P_T1]) / p[P_K2]


def _spring(a, seg, ti, p):
    """Spring torque magnitude for deflection magnitude a ≥ 0 on segment ``seg`` (N·m)."""
    if p[P_PIECEWISE] == 0.0:
        t = p[P_K] * a
    else:
        phi1, phi2 = _breakpoints(p)
        if seg == 0:
            t = p[P_K1] * a
        elif seg == 1:
            t = p[P_T1] + p[P_K2] * (a - phi1)
        else:
            t = p[P_T2] + p[P_K] * (a - phi2)
    return t * (1.0 + p[P_RIPPLE] * math.cos(2.0 * p[P_RATIO] * ti))


def _segment(a, p):
    if p[P_PIECEWISE] == 0.0:
        return 0
    phi1, phi2 = _breakpoints(p)
    return 0 if a <= phi1 else (1 if a <= phi2 else 2)


def _friction(w, tc, ratio_static, w_stribeck, w_stick):
    if tc == 0.0:
        return 0.0
    level = tc * (1.0 + (ratio_static - 1.0) * math.exp(-(w / w_stribeck) ** 2))
    return level * math.tanh(w / w_stick)


def regime(x, p):
    """Regime of state ``x``: (flank s, mode, stiffness segment, hysteresis direction).

    s = +1/−1 when Δ > β / Δ < −β, else 0 (the gap, mode ``'free'``).  On
    flank s, with u = s·T_c and v = s·T_d: ``'separating'`` if
    u + min(u, v) ≤ 0, else ``'damped'`` if v ≤ u, else ``'limited'``.
    The hysteresis direction is sgn(dΔ/dt) (+1 at 0) when T_h > 0, else 0.
    """
    delta, ddelta = _kinematics(x, p)
    beta = p[P_BETA]
    if delta > beta:
        s = 1
    elif delta < -beta:
        s = -1
    else:
        return 0, FREE, 0, 0
    a = s * (delta - s * beta)
    seg = _segment(a, p)
    tc = s * _spring(a, seg, x[X_TI], p) + x[X_Z]
    # Flank-signed torques: positive when they push the driven flank.
    u = s * tc
    v = s * p[P_C] * ddelta
    if u + min(u, v) <= 0.0:
        mode = SEPARATING
    elif v <= u:
        mode = DAMPED
    else:
        mode = LIMITED
    hdir = 0 if p[P_TH] <= 0.0 else (1 if ddelta >= 0.0 else -1)
    return s, mode, seg, hdir


def mesh_torque(x, p):
    """Return T_g (N·m) by the max/min form of the contact law (no regimes involved)."""
    delta, ddelta = _kinematics(x, p)
    beta = p[P_BETA]
    if abs(delta) <= beta:
        return 0.0
    s = 1 if delta > beta else -1
    a = s * (delta - s * beta)
    tc = s * _spring(a, _segment(a, p), x[X_TI], p) + x[X_Z]
    td = p[P_C] * ddelta
    if s > 0:
        return max(0.0, tc + min(tc, td))
    return min(0.0, tc + max(tc, td))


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
    s, mode, seg, hdir = reg
    tg = 0.0
    dz = 0.0
    if s != 0:
        delta, ddelta = _kinematics(x, p)
        # Frozen segment: the signed deflection s·Δe may leave its segment's
        # range; the branch is evaluated as it is, linearly continued.
        a = s * (delta - s * p[P_BETA])
        tc = s * _spring(a, seg, x[X_TI], p) + x[X_Z]
        if mode == DAMPED:
            tg = tc + p[P_C] * ddelta
        elif mode == LIMITED:
            tg = 2.0 * tc
        if p[P_TH] > 0.0:
            dz = p[P_SIGMA] * ddelta * (1.0 - hdir * x[X_Z] / p[P_TH])
    wi, wo = x[X_WI], x[X_WO]
    loss_i = (p[P_FI] * wi + p[P_CI] * x[X_TI]
              + _friction(wi, p[P_TCI], p[P_STATIC], p[P_VST_I], p[P_VS_I]))
    loss_o = (p[P_FO] * wo + p[P_CO] * x[X_TO]
              + _friction(wo, p[P_TCO], p[P_STATIC], p[P_VST_O], p[P_VS_O]))
    return np.array([wi, (t_in - tg - loss_i) / p[P_JI],
                     wo, (tg - t_load - loss_o) / p[P_JO], dz])


def surfaces(x, p, reg):
    """Values of the switching functions that bound regime ``reg`` at state ``x``.

    Returns a list; each entry changes sign where the regime changes (see the
    table in the module docstring).  In the gap: [Δ − β, Δ + β].  On flank s:
    [s·Δe, s·(T_c + T_d), s·T_c, s·(T_c − T_d)] + [s·Δe − φ1, s·Δe − φ2] (piecewise)
    + [dΔ/dt] (hysteresis).
    """
    s, _, seg, _ = reg
    delta, ddelta = _kinematics(x, p)
    beta = p[P_BETA]
    if s == 0:
        return [delta - beta, delta + beta]
    a = s * (delta - s * beta)
    tc = s * _spring(a, seg, x[X_TI], p) + x[X_Z]
    td = p[P_C] * ddelta
    out = [a, s * (tc + td), s * tc, s * (tc - td)]
    if p[P_PIECEWISE] != 0.0:
        phi1, phi2 = _breakpoints(p)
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
    x = np.array(x0, dtype=float)
    reg, dirs = _probe(x, p, regime(x, p), t_in, t_load)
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
        sol = solve_ivp(rhs_wrapper, (t, duration), x, method=method, rtol=rtol, atol=atol,
                        events=evs, args=(p, reg, t_in, t_load), t_eval=seg_eval)
        if not sol.success:
            raise RuntimeError(f'reference integration failed at t = {t}: {sol.message}')
        y = sol.y
        if want is not None:
            # Only the t_eval points before a terminal event are returned.
            y = np.asarray(sol.y, dtype=float).reshape(N_STATE, -1)
            idx = np.nonzero(inside)[0]
            n = min(y.shape[1], len(idx))
            samples[idx[:n]] = y[:, :n].T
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
        reg, dirs = _probe(x, p, old, t_in, t_load)
        if reg[0] == 0 and old[0] != 0:
            x[X_Z] = 0.0      # the hysteresis memory is lost when the teeth separate


def rhs_wrapper(t, y, p, reg, t_in, t_load):
    """``solve_ivp`` signature of :func:`rhs` (the system is autonomous)."""
    return rhs(y, p, reg, t_in, t_load)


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
