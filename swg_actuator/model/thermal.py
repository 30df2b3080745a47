"""Thermal model of the gear: losses heat one thermal mass that convects to the ambient.

One lumped node (gear, grease and housing at one temperature T)::

    C_th·dT/dt = P_loss − (T − T_amb)/R_th          C_th in J/K, R_th in K/W, P in W

P_loss is every mechanical loss of the model (mesh damping, viscous and Coulomb
friction, hysteresis), taken from the energy balance: the work the motor and the
load put in minus what the gear stores.  T feeds the lubricant model
(:mod:`swg_actuator.model.lubricant`), so a cold gear that runs warms its grease
and loses damping as it does; ``temperature`` is then the ambient T_amb
(``thermal.mode: thermal``; ``fixed`` keeps the gear at ``temperature``).

Integration.  The node is advanced once per control period h with the period's
mean loss P held, by the exact solution of the linear first-order system::

    T(t + h) = T_∞ + (T(t) − T_∞)·exp(−h/τ),   T_∞ = T_amb + P·R_th,   τ = R_th·C_th

so the only error is holding P over one period (the mechanics varies on
milliseconds, τ is minutes: 500 J/K · 1 K/W = 500 s by default), and the steady
state T_∞ − T_amb = P·R_th is exact.  The damping follows the temperature with a
lag of at most :data:`REPACK_STEP` kelvin: the packed solver vector is rebuilt when
the gear temperature has moved that far since the last rebuild (a rebuild costs
tens of microseconds, a period's heat raises T by microkelvins).  Losses only
dissipate and T never falls below the ambient, so the damping stays at or below
its value at the ambient, which the parameter check has already accepted.
"""

import math
from typing import Any, Mapping

import numpy as np

from swg_actuator.model import dynamics as dyn

__all__ = ['ThermalNode', 'REPACK_STEP', 'is_thermal', 'dissipation_rate']

#: Gear temperature change (K) after which the solver vector is rebuilt.
REPACK_STEP = 0.05


def is_thermal(values: Mapping[str, Any]) -> bool:
    """Return True if ``values`` select the thermal mode."""
    return values.get('thermal.mode', 'fixed') == 'thermal'


class ThermalNode:
    """One thermal mass with convection to ambient, advanced exactly per period.

    Parameters
    ----------
    temperature : float
        Initial temperature T (°C).

    Attributes
    ----------
    temperature : float
        Gear temperature T (°C).
    energy : float
        Heat put in so far, ∫P_loss dt (J).
    packed_temperature : float
        Temperature the solver vector was last built at (°C).

    Examples
    --------
    >>> node = ThermalNode(20.0)
    >>> for _ in range(100):
    ...     _ = node.step(10.0, ambient=20.0, capacity=500.0, resistance=2.0, h=120.0)
    >>> round(node.temperature - 20.0, 3)   # P·R_th = 20 K after 12 τ (τ = 1000 s)
    20.0
    """

    def __init__(self, temperature: float):
        self.temperature = float(temperature)
        self.packed_temperature = float(temperature)
        self.energy = 0.0

    def step(self, power: float, ambient: float, capacity: float, resistance: float,
             h: float) -> float:
        """Advance by ``h`` s with loss ``power`` (W) held; returns the new T (°C).

        T(t + h) = T_∞ + (T − T_∞)·exp(−h/(R_th·C_th)),  T_∞ = T_amb + P·R_th.
        """
        p = max(float(power), 0.0)      # rounding in the energy balance can dip below 0
        t_inf = ambient + p * resistance
        decay = math.exp(-h / (resistance * capacity))
        self.temperature = t_inf + (self.temperature - t_inf) * decay
        self.energy += p * h
        return self.temperature

    def needs_repack(self) -> bool:
        """Return True if T moved :data:`REPACK_STEP` K or more since the last rebuild."""
        return abs(self.temperature - self.packed_temperature) >= REPACK_STEP


def dissipation_rate(x: np.ndarray, p: np.ndarray, t_in: float, t_load: float,
                     eps: float = 1.0e-7) -> float:
    """Return the instantaneous loss power D (W) of state ``x``: input power − dE/dt.

    D = T_i·ω_i − T_l·ω_o − dE/dt, with dE/dt = (E(x + ε·ẋ) − E(x − ε·ẋ))/2ε along the
    model's own vector field (so it holds for any loss the kernel has), ``t_in`` the
    output-referred motor torque T_i = i·T_m and ``t_load`` the load T_l (N·m).
    """
    f = dyn.rhs_auto(x, p, t_in, t_load)
    de = (dyn.mechanical_energy(x + eps * f, p) - dyn.mechanical_energy(x - eps * f, p)) / (
        2.0 * eps)
    return t_in * x[dyn.X_WI] - t_load * x[dyn.X_WO] - de
