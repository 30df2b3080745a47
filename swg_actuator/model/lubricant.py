"""Lubricant model: temperature → base-oil viscosity → damping multiplier.

Viscosity follows the Walther equation of ASTM D341, the standard
viscosity–temperature law for lubricating oils::

    log10(log10(ν + 0.7)) = A − B·log10(T)        ν in mm²/s (cSt), T in K

fitted through two anchor points per grease; dynamic viscosity is η = ρ·ν.

The damping coefficients of the gear (mesh damping C, viscous friction f_m and
f_o) are split into a temperature-independent structural part and a part that
comes from shearing the lubricant, proportional to its viscosity::

    m(T) = (1 − w) + w · η(T) / η(T_ref)

``m`` multiplies the nominal damping values, which hold at ``T_ref``; ``w`` is
the lubricant share of the damping at ``T_ref`` (schema parameter
``damping.lubricant_share``).

Calibration against the article (Table 3).  The article gives only the base-oil
viscosities at −40 °C (Grease A ≈ 1100 mPa·s, Grease B ≈ 300 mPa·s) and the
damping multipliers it calibrated (5× and 1.2× nominal).  The room-temperature
viscosities below are our assumptions, typical of the two grease families
(an ester-based general aerospace grease, ≈15 cSt at 40 °C; a silicone-based
low-temperature grease, whose viscosity changes little with temperature).
``w`` is then solved from Grease A alone (:func:`calibrated_damping_share`);
with that ``w`` the model *predicts* Grease B's multiplier at −40 °C, which
comes out at the article's 1.2×.
"""

from dataclasses import dataclass
import math
from typing import Dict

__all__ = ['Grease', 'GREASES', 'viscosity', 'damping_multiplier',
           'calibrated_damping_share', 'CELSIUS_TO_KELVIN']

CELSIUS_TO_KELVIN = 273.15


@dataclass(frozen=True)
class Grease:
    """A grease's base oil, described by two viscosity anchor points.

    Parameters
    ----------
    name : str
        Identifier used by the ``lubricant`` parameter.
    label : str
        Human-readable description.
    density : float
        Base-oil density ρ in g/cm³ (so that η [mPa·s] = ρ · ν [cSt]).
    anchors : tuple of (float, float)
        Two (temperature °C, dynamic viscosity mPa·s) points.
    """

    name: str
    label: str
    density: float
    anchors: tuple

    def walther_coefficients(self):
        """Return (A, B) of log10(log10(ν + 0.7)) = A − B·log10(T_K)."""
        (t1, eta1), (t2, eta2) = self.anchors
        x1 = math.log10(t1 + CELSIUS_TO_KELVIN)
        x2 = math.log10(t2 + CELSIUS_TO_KELVIN)
        y1 = math.log10(math.log10(eta1 / self.density + 0.7))
        y2 = math.log10(math.log10(eta2 / self.density + 0.7))
        b = (y1 - y2) / (x2 - x1)
        return y1 + b * x1, b


GREASES: Dict[str, Grease] = {
    'grease_a': Grease(
        'grease_a', 'Grease A: general-purpose aerospace grease (ester base oil)',
        density=0.92, anchors=((-40.0, 1100.0), (20.0, 27.0))),
    'grease_b': Grease(
        'grease_b', 'Grease B: low-temperature grease (silicone base oil)',
        density=0.97, anchors=((-40.0, 300.0), (20.0, 100.0))),
}


def viscosity(grease: str, temperature_c: float) -> float:
    """Dynamic base-oil viscosity η in mPa·s at ``temperature_c`` (°C).

    Raises
    ------
    KeyError
        If ``grease`` is not in :data:`GREASES`.
    """
    g = GREASES[grease]
    a, b = g.walther_coefficients()
    y = a - b * math.log10(temperature_c + CELSIUS_TO_KELVIN)
    nu = 10.0 ** (10.0 ** y) - 0.7
    return g.density * nu


def damping_multiplier(grease: str, temperature_c: float, damping_share: float,
                       reference_temperature_c: float = 20.0) -> float:
    """Damping multiplier m(T) = (1 − w) + w·η(T)/η(T_ref); 1 for ``'none'``."""
    if grease == 'none':
        return 1.0
    ratio = viscosity(grease, temperature_c) / viscosity(grease, reference_temperature_c)
    return (1.0 - damping_share) + damping_share * ratio


def calibrated_damping_share(grease: str = 'grease_a', temperature_c: float = -40.0,
                             multiplier: float = 5.0,
                             reference_temperature_c: float = 20.0) -> float:
    """Solve m(T) = ``multiplier`` for the lubricant share w.

    From (1 − w) + w·r = m with r = η(T)/η(T_ref): w = (m − 1)/(r − 1).
    The article's Grease A case (5× at −40 °C) gives w ≈ 0.10.
    """
    r = viscosity(grease, temperature_c) / viscosity(grease, reference_temperature_c)
    return (multiplier - 1.0) / (r - 1.0)
