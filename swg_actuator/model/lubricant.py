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
with that ``w`` Grease B's multiplier at −40 °C comes out at the article's 1.2×;
that is a consequence of the assumed 100 mPa·s at 20 °C, not a prediction (50
mPa·s would give 1.5×, 150 mPa·s 1.1×).

Catalog-calibrated no-load running torque.  The drag a strain-wave gear's grease
puts on the motor shaft is the catalog's *no-load running torque* T_NL, which
grows with speed and falls with temperature.  It follows Palmgren's law for
lubricant drag in rolling contacts, M₀ ∝ (ν·n)^(2/3)::

    T_NL(T, n) = T_NL,ref · (ν(T)/ν(T_ref) · n/n_ref)^(2/3)       n_ref = 2000 rpm

calibrated on the catalog's efficiency at rated torque (Harmonic Drive CSF/CSG,
sizes 17–65, ratio 80/100, 24 points at −10…40 °C and 500…3500 rpm; values and
source in docs/catalog.md), read as a constant meshing efficiency η_m in series
with the no-load torque::

    T_m = T_R/(|i|·η_m) + T_NL(T, n),      η(T, n) = (T_R/|i|)/T_m

Three numbers are fitted (:func:`fit_catalog_efficiency`): η_m = 0.890, the
no-load torque at 20 °C and 2000 rpm c = T_NL,ref/(T_R/|i|) = 0.263 (so the
no-load torque scales with the size's rated torque, which is what one curve for
sizes 17–65 implies), and the base-oil viscosity ratio ν(−10 °C)/ν(20 °C) = 10.2,
which sets the Walther law of ``hd_grease`` (the vendor's standard grease the
curves were measured with; its absolute viscosity, 60 mm²/s at 20 °C, is assumed:
only ratios enter, and 30 or 200 mm²/s change the fit by less than 0.1 %).  The
fit reproduces all 24 points within 1.7 % (:func:`catalog_efficiency`).
"""

from dataclasses import dataclass
import math
from typing import Dict

__all__ = ['Grease', 'GREASES', 'viscosity', 'damping_multiplier',
           'calibrated_damping_share', 'CELSIUS_TO_KELVIN', 'NO_LOAD_EXPONENT',
           'NO_LOAD_REFERENCE_SPEED', 'CATALOG_MESH_EFFICIENCY', 'CATALOG_NO_LOAD_SHARE',
           'no_load_torque', 'catalog_efficiency', 'fit_catalog_efficiency']

CELSIUS_TO_KELVIN = 273.15
#: Palmgren's exponent of lubricant drag, M₀ ∝ (ν·n)^(2/3).
NO_LOAD_EXPONENT = 2.0 / 3.0
#: Input speed (rpm) at which the no-load torque T_NL,ref is given (the catalog's rated speed).
NO_LOAD_REFERENCE_SPEED = 2000.0
#: Meshing efficiency η_m fitted to the catalog efficiency curves (fit_catalog_efficiency).
CATALOG_MESH_EFFICIENCY = 0.8902
#: No-load torque at 20 °C and 2000 rpm over T_R/|i|, fitted with CATALOG_MESH_EFFICIENCY.
CATALOG_NO_LOAD_SHARE = 0.2632
#: Base-oil viscosity of hd_grease at 20 °C (mm²/s, assumed) and the fitted ratio to −10 °C.
_HD_NU_20 = 60.0
_HD_RATIO_M10 = 10.21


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
    # Anchors: the assumed 60 mm²/s at 20 °C and the fitted ratio 10.21 at −10 °C
    # (mineral base oil, density 0.88); see the module docstring.
    'hd_grease': Grease(
        'hd_grease', 'Strain-wave gear grease, Walther law fitted to the catalog efficiency '
        'curves (mineral base oil)',
        density=0.88, anchors=((-10.0, 0.88 * _HD_NU_20 * _HD_RATIO_M10),
                               (20.0, 0.88 * _HD_NU_20))),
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


def no_load_torque(reference_torque: float, grease: str, temperature_c: float,
                   speed_rpm: float, reference_temperature_c: float = 20.0) -> float:
    """No-load running torque T_NL (N·m at the motor shaft) at a temperature and input speed.

    T_NL = T_NL,ref·(ν(T)/ν(T_ref)·|n|/n_ref)^(2/3), n_ref = 2000 rpm; ``reference_torque``
    is T_NL,ref (N·m) at T_ref and n_ref; ``grease`` ``'none'`` keeps ν(T)/ν(T_ref) = 1.
    """
    r = 1.0
    if grease != 'none':
        r = viscosity(grease, temperature_c) / viscosity(grease, reference_temperature_c)
    return reference_torque * (r * abs(speed_rpm) / NO_LOAD_REFERENCE_SPEED) ** NO_LOAD_EXPONENT


def catalog_efficiency(temperature_c: float, speed_rpm: float,
                       mesh_efficiency: float = CATALOG_MESH_EFFICIENCY,
                       no_load_share: float = CATALOG_NO_LOAD_SHARE,
                       grease: str = 'hd_grease') -> float:
    """Efficiency at rated torque of the catalog model: 1/(1/η_m + c·(ν_r·n/n_ref)^(2/3)).

    From T_m = T_R/(|i|η_m) + T_NL with T_NL = c·(T_R/|i|)·(ν_r·n/n_ref)^(2/3) and
    η = (T_R/|i|)/T_m: independent of the size, as the catalog's one curve for sizes 17–65.

    Examples
    --------
    >>> round(catalog_efficiency(20.0, 2000.0), 3)     # catalog graph: 0.72
    0.721
    """
    share = no_load_share * (no_load_torque(1.0, grease, temperature_c, speed_rpm))
    return 1.0 / (1.0 / mesh_efficiency + share)


def fit_catalog_efficiency(points, nu_20: float = _HD_NU_20):
    """Fit (η_m, c, ν(−10 °C)/ν(20 °C)) to efficiency points ((T °C, n rpm, η), ...).

    Least squares on log η of :func:`catalog_efficiency` with a Walther law through
    ν(20 °C) = ``nu_20`` (mm²/s, only ratios matter) and ν(−10 °C); returns the three
    numbers and the largest relative error over the points.
    """
    from scipy.optimize import least_squares     # only the fit needs scipy

    def model(x, t, n):
        eta_m, c, ratio = x
        g = Grease('fit', '', 1.0, ((-10.0, nu_20 * ratio), (20.0, nu_20)))
        a, b = g.walther_coefficients()
        nu = 10.0 ** (10.0 ** (a - b * math.log10(t + CELSIUS_TO_KELVIN))) - 0.7
        return 1.0 / (1.0 / eta_m + c * (nu / nu_20 * n / NO_LOAD_REFERENCE_SPEED)
                      ** NO_LOAD_EXPONENT)

    def residuals(x):
        return [math.log(model(x, t, n) / eta) for t, n, eta in points]
    sol = least_squares(residuals, [0.9, 0.2, 8.0], bounds=([0.5, 0.0, 1.0], [1.0, 5.0, 1e3]))
    worst = max(abs(math.exp(r) - 1.0) for r in sol.fun)
    return float(sol.x[0]), float(sol.x[1]), float(sol.x[2]), worst
