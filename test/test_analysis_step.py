"""Step figures against the closed-form second-order step response."""

import numpy as np
import pytest
from scipy.optimize import brentq

from swg_actuator.analysis.step import find_steps, step_metrics


def second_order(t, zeta, wn):
    """Return the unit step of ωn²/(s² + 2ζωn s + ωn²), 0 < ζ < 1."""
    wd = wn * np.sqrt(1 - zeta ** 2)
    phi = np.arccos(zeta)
    return 1 - np.exp(-zeta * wn * t) / np.sqrt(1 - zeta ** 2) * np.sin(wd * t + phi)


@pytest.mark.parametrize('zeta', [0.2, 0.5, 0.7])
def test_second_order_step_vs_closed_form(zeta):
    wn = 20.0                     # rad/s
    t = np.arange(0.0, 4.0, 1e-4)
    y0, height = 0.3, 0.5         # step 0.3 → 0.8 rad, from t_step = 0.5 s
    t_step = 0.5
    tt = np.concatenate([np.arange(0.0, t_step, 1e-4), t_step + t])
    yy = np.concatenate([np.full(int(round(t_step / 1e-4)), y0),
                         y0 + height * second_order(t, zeta, wn)])
    r = step_metrics(tt, yy, t_step=t_step, initial=y0, target=y0 + height)
    # closed forms / root finding on the analytic response
    os_ref = 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2))
    wd = wn * np.sqrt(1 - zeta ** 2)
    t10 = brentq(lambda s: second_order(s, zeta, wn) - 0.1, 1e-9, np.pi / wd)
    t90 = brentq(lambda s: second_order(s, zeta, wn) - 0.9, 1e-9, np.pi / wd)
    # settling: the last extremum t_k = kπ/ωd outside the band is followed by the crossing
    k = int(np.floor(-np.log(0.02) / (zeta * wn) * wd / np.pi))
    while np.exp(-zeta * wn * k * np.pi / wd) <= 0.02:
        k -= 1
    e = lambda s: abs(second_order(s, zeta, wn) - 1) - 0.02  # noqa: E731
    ts_ref = brentq(e, k * np.pi / wd, (k + 0.5) * np.pi / wd)
    assert r.overshoot_pct == pytest.approx(os_ref, abs=0.01)           # % points
    assert r.rise_time == pytest.approx(t90 - t10, abs=2e-5)            # s
    assert r.settling_time == pytest.approx(ts_ref, abs=2e-4)           # s
    assert abs(r.steady_state_error) < 1e-6
    assert ts_ref <= -np.log(0.02 * np.sqrt(1 - zeta ** 2)) / (zeta * wn)  # envelope bound


def test_steady_state_error_and_unsettled_record():
    t = np.linspace(0, 5, 5001)
    r = step_metrics(t, 0.95 * (1 - np.exp(-3 * t)), target=1.0)
    assert r.steady_state_error == pytest.approx(0.05, abs=1e-4)
    assert r.overshoot_pct < 1e-3        # monotone: only the tail-mean final value above 0
    ramp = step_metrics(t, t)          # never settles: still rising at the end
    assert not ramp.settled


def test_find_steps_on_square_setpoint():
    t = np.arange(0, 4, 1e-3)
    sp = np.where((t % 2) < 1, 0.0, 0.5)
    jumps = find_steps(t, sp)
    assert [round(j[0], 3) for j in jumps] == [1.0, 2.0, 3.0]
    assert [(j[1], j[2]) for j in jumps] == [(0.0, 0.5), (0.5, 0.0), (0.0, 0.5)]
