"""Benchmark of the gear integrator: accuracy, speed against scipy, sweep throughput, start-up.

Run from the repository root::

    .venv/bin/python bench/bench_integrator.py            # full table (≈1–2 min)
    .venv/bin/python bench/bench_integrator.py --quick    # 2 s runs, 200 variants

Rows:

1. Single run, ``article_nominal`` (with backlash), 10 s closed-loop sine
   (0.05 rad, 1 Hz; controller at 1 kHz).  The swg_actuator kernel
   (:func:`swg_actuator.scenario.simulate`, best of 5) against scipy's
   ``solve_ivp(method='LSODA', rtol=1e-8, atol=1e-10)`` on the same
   zero-order-hold loop (one ``solve_ivp`` call per control period, the
   compiled ``dynamics.rhs_auto`` as its right-hand side, so scipy gets the
   fastest right-hand side available).  Both are compared with the
   event-located reference (:mod:`swg_actuator.reference`, DOP853,
   rtol 1e-11).  Real-time factor RTF = simulated s / wall s.
2. Sweep: 1000 parameter variants (damping × backlash × stiffness) of a 2 s
   closed-loop sine through :func:`swg_actuator.scenario.simulate_many` on 2
   worker processes (its default pool when the machine has 2 cores); wall
   time includes starting the pool and loading the numba cache in it.
3. Start-up: a fresh interpreter until its first ``GearSimulator.step`` has
   returned (what sim_node pays), and until the first ``simulate`` row
   (batch tools), with the warm numba cache and with an empty one
   (``NUMBA_CACHE_DIR`` set to a new temporary directory).

Goals (issue 2): RTF ≥ 1000, ≥ 100× LSODA at equal or better accuracy,
sweep ≥ 1000 simulated s per wall s.  Only measured numbers are printed.
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.integrate import solve_ivp

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from swg_actuator.control import law  # noqa: E402
from swg_actuator.control.parameters import (  # noqa: E402
    CONTROLLER_SCHEMA, gains_vector, SETPOINT_SCHEMA, setpoint_vector)
from swg_actuator.control.signals import signal_value  # noqa: E402
from swg_actuator.model import dynamics as dyn  # noqa: E402
from swg_actuator.model.parameters import preset, to_vector  # noqa: E402
from swg_actuator.reference import simulate_reference  # noqa: E402
from swg_actuator.scenario import Scenario, simulate, simulate_many  # noqa: E402

__all__ = ['lsoda_closed_loop', 'main']


def _lsoda_rhs(t, y, p, t_in, t_load):
    return dyn.rhs_auto(y, p, t_in, t_load)


def lsoda_closed_loop(values, scenario, rtol=1e-8, atol=1e-10):
    """Output angle θ_o(t_k) of ``scenario`` via solve_ivp LSODA, one call per period.

    Same timing as :func:`swg_actuator.scenario.simulate`: the command from
    the state at t_k is held over [t_k, t_k + dt].  No event location: LSODA
    steps across the contact-law kinks with its own error control.
    """
    p = to_vector(values)
    ctrl_values = {'gear_ratio': values['gear.ratio'],
                   'torque_limit': values['motor.torque_limit']}
    ctrl_values.update(scenario.controller)
    gains = gains_vector(CONTROLLER_SCHEMA.validate(ctrl_values))
    sig = setpoint_vector(SETPOINT_SCHEMA.validate(scenario.setpoint))
    ctrl = law.new_controller_state()
    dt = scenario.dt
    n = int(round(scenario.duration / dt))
    i = p[dyn.P_RATIO]
    tlim = p[dyn.P_TLIM]
    x = np.zeros(dyn.N_STATE)
    out = np.empty(n + 1)
    for k in range(n + 1):
        t = k * dt
        ref, vref = signal_value(sig, t)
        fb, fbv = law.feedback(gains, i * x[dyn.X_TI], i * x[dyn.X_WI], x[dyn.X_TO],
                               x[dyn.X_WO])
        tm = min(max(law.controller_update(ctrl, gains, ref, vref, fb, fbv, dt), -tlim), tlim)
        out[k] = x[dyn.X_TO]
        if k < n:
            sol = solve_ivp(_lsoda_rhs, (t, t + dt), x, method='LSODA', rtol=rtol, atol=atol,
                            args=(p, tm * i, scenario.load_torque))
            x = sol.y[:, -1].copy()
            if sol.status != 0:
                raise RuntimeError(sol.message)
            # The kernel resets the Dahl state in the gap; z stays 0 here (T_h = 0).
    return out


def _best_of(fn, repeats):
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def single_run(duration):
    """Row 1: RTF and error of the kernel and of LSODA against the reference."""
    values = preset('article_nominal')
    sc = Scenario(duration=duration, dt=1e-3,
                  setpoint={'waveform': 'sine', 'amplitude': 0.05, 'frequency': 1.0})
    fast = simulate(values, sc)                           # warm-up (loads the cache)
    wall_fast = _best_of(lambda: simulate(values, sc), 5)
    t0 = time.perf_counter()
    ref = simulate_reference(values, sc)
    wall_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    lsoda = lsoda_closed_loop(values, sc)
    wall_lsoda = time.perf_counter() - t0
    err_fast = np.abs(fast.output_angle - ref.output_angle).max()
    err_lsoda = np.abs(lsoda - ref.output_angle).max()
    return {'duration': duration, 'wall_fast': wall_fast, 'wall_lsoda': wall_lsoda,
            'wall_ref': wall_ref, 'err_fast': err_fast, 'err_lsoda': err_lsoda,
            'events': ref.stats['events'], 'substeps': fast.stats['substeps']}


def sweep(n_variants, duration, workers=2):
    """Row 2: simulated seconds per wall second over ``n_variants`` parameter sets."""
    base = preset('article_nominal')
    rng = np.random.default_rng(0)
    variants = [dict(base, **{
        'gear.mesh_damping': float(rng.uniform(0.5, 25.0)),
        'gear.backlash': float(rng.uniform(0.0, 16.0)) * np.pi / 180 / 60,
        'gear.stiffness': float(rng.uniform(2.5e3, 4e4))}) for _ in range(n_variants)]
    sc = Scenario(duration=duration, dt=1e-3, record_every=10,
                  setpoint={'waveform': 'sine', 'amplitude': 0.05, 'frequency': 2.0})
    t0 = time.perf_counter()
    if workers == os.cpu_count():
        # The default path: simulate_many's own process pool over all cores,
        # chunks of 8 (an explicit executor gets chunksize 1 from
        # simulate_many, one IPC round trip per variant).
        out = simulate_many(variants, sc)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            out = simulate_many(variants, sc, executor=pool)
    wall = time.perf_counter() - t0
    assert len(out) == n_variants and all(np.isfinite(tr.data).all() for tr in out)
    return {'variants': n_variants, 'duration': duration, 'wall': wall,
            'throughput': n_variants * duration / wall}


_STARTUP = r'''
import time
t_start = float({t_launch!r})
import numpy as np
{body}
print(time.time() - t_start)
'''
_BODY_SIM = '''from swg_actuator.model.simulator import GearSimulator
sim = GearSimulator()
sim.step(0.1, 0.0, 1e-3)'''
_BODY_BATCH = '''from swg_actuator.scenario import Scenario, simulate
simulate(None, Scenario(duration=1e-3, dt=1e-3))'''


def _startup(body, cache_dir=None):
    env = dict(os.environ)
    if cache_dir is not None:
        env['NUMBA_CACHE_DIR'] = cache_dir
    t_launch = time.time()
    code = _STARTUP.format(t_launch=t_launch, body=body)
    res = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env, check=True,
                         capture_output=True, text=True)
    return float(res.stdout.strip().splitlines()[-1])


def startup():
    """Row 3: process start → first integrated step, warm and cold numba cache."""
    out = {}
    for label, body in (('GearSimulator.step', _BODY_SIM), ('scenario.simulate', _BODY_BATCH)):
        _startup(body)                                     # make sure the cache is warm
        warm = min(_startup(body) for _ in range(3))
        with tempfile.TemporaryDirectory(prefix='numba-cold-') as d:
            cold = _startup(body, cache_dir=d)
        out[label] = (warm, cold)
    return out


def main(argv=None):
    """Print the benchmark table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs (smoke test)')
    args = ap.parse_args(argv)
    duration = 2.0 if args.quick else 10.0
    n_variants = 200 if args.quick else 1000

    print(f'python {sys.version.split()[0]}, {os.cpu_count()} cores, '
          f'load average {os.getloadavg()[0]:.2f}')
    r = single_run(duration)
    rtf_fast = r['duration'] / r['wall_fast']
    rtf_lsoda = r['duration'] / r['wall_lsoda']
    print(f'\n1. article_nominal, {duration:g} s closed-loop sine 0.05 rad 1 Hz, dt = 1 ms '
          f'({r["events"]:.0f} located regime switches in the reference)')
    print(f'   {"integrator":<34} {"wall s":>9} {"RTF":>9} {"max|θo err| rad":>16}')
    print(f'   {"swg_actuator kernel (RK4+events)":<34} {r["wall_fast"]:9.4f} {rtf_fast:9.0f} '
          f'{r["err_fast"]:16.2e}')
    print(f'   {"scipy LSODA rtol 1e-8, ZOH":<34} {r["wall_lsoda"]:9.2f} {rtf_lsoda:9.2f} '
          f'{r["err_lsoda"]:16.2e}')
    print(f'   {"reference DOP853 rtol 1e-11+events":<34} {r["wall_ref"]:9.2f} '
          f'{r["duration"] / r["wall_ref"]:9.2f} {"0 (defines it)":>16}')
    print(f'   speed ratio kernel/LSODA = {r["wall_lsoda"] / r["wall_fast"]:.0f}x, '
          f'accuracy ratio = {r["err_lsoda"] / r["err_fast"]:.0f}x better')
    ratio_ok = r['wall_lsoda'] / r['wall_fast'] >= 100 and r['err_fast'] <= r['err_lsoda']
    print(f'   goals: RTF >= 1000: {"met" if rtf_fast >= 1000 else "MISSED"}; '
          f'>= 100x LSODA at <= its error: {"met" if ratio_ok else "MISSED"}')

    s = sweep(n_variants, 2.0)
    print(f'\n2. sweep: {s["variants"]} variants x {s["duration"]:g} s through simulate_many '
          f'on 2 processes (record_every=10)')
    print(f'   wall {s["wall"]:.2f} s incl. pool start -> {s["throughput"]:.0f} simulated s per '
          f'wall s; goal >= 1000: {"met" if s["throughput"] >= 1000 else "MISSED"}')

    st = startup()
    print('\n3. start-up: process start -> first integrated step')
    print(f'   {"path":<22} {"warm cache s":>13} {"cold cache s":>13}')
    for label, (warm, cold) in st.items():
        print(f'   {label:<22} {warm:13.2f} {cold:13.2f}')


if __name__ == '__main__':
    main()
