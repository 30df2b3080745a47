"""``sweep``: parametric studies of the gear, in parallel, faster than real time.

Examples::

    sweep --vary damping=0.5x,1x,5x --test sine --frequency 1 --amplitude 0.05
    sweep --vary gear.backlash=0:0.005:6 --test step --amplitude 0.01 --out out/backlash
    sweep --vary lubricant=grease_a,grease_b --vary temperature=-40,20,70 --out out/grease
    sweep --vary gear.stiffness=1x,4x --test chirp --bode --out out/stiffness
    sweep --test sine --open-loop --amplitude 0.5 --bode --out out/plant
    sweep article --out out/article          (or: sweep --article)

Every ``--vary`` is ``NAME=VALUES`` (values, multiples ``0.5x``, ranges
``START:STOP:COUNT``; see :mod:`swg_actuator.study.variants`); several form
a product.  Results: a table on stdout, and with ``--out DIR`` a CSV, a
Markdown table and PNG plots.  Bad input: one line on stderr, exit status 2.
"""

import argparse
import math
import os
import sys
import tempfile
import time
from typing import List, Optional

import numpy as np

from swg_actuator.model.parameters import PRESETS
from swg_actuator.schema import ParameterError
from swg_actuator.study.figures import KINDS, TestCondition
from swg_actuator.study.variants import (count_variants, expand, MAX_VARIANTS,
                                         parse_assignment, parse_vary, VariantError)

__all__ = ['main', 'build_parser', 'parse_frequencies']

#: Figures plotted against the first varied parameter, per test kind.
_PLOTTED = {
    'sine': ('phase_lag_deg', 'amplitude_ratio_db', 'flattening_torque'),
    'step': ('overshoot_pct', 'settling_time', 'static_error', 'limit_cycle_amplitude'),
    'chirp': ('bandwidth_hz', 'peak_db'),
    'free': ('natural_frequency_hz', 'damping_ratio'),
}
_MAX_BODE_CURVES = 8


class _UsageError(Exception):
    """Bad command-line input (reported in one line, exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``sweep``."""
    p = _Parser(prog='sweep', description=__doc__.split('\n\n')[0],
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('command', nargs='?', choices=('article',),
                   help="'article': regenerate the article's Tables 1–3")
    p.add_argument('--article', action='store_true', help='same as the article subcommand')
    p.add_argument('--vary', action='append', default=[], metavar='NAME=VALUES',
                   help='parameter variation (repeatable; several form a product)')
    p.add_argument('--preset', default='article_nominal', choices=sorted(PRESETS),
                   help='base gear parameter set (default article_nominal)')
    p.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                   help='fix a gear parameter of the base set (repeatable)')
    p.add_argument('--test', default='sine', choices=KINDS, help='test kind (default sine)')
    p.add_argument('--amplitude', type=float, default=None,
                   help='setpoint amplitude rad (closed loop), motor torque N·m (open loop), '
                        'load N·m (free); default 0.05 rad / 0.5 N·m / 50 N·m')
    p.add_argument('--frequency', type=float, default=1.0,
                   help='sine frequency / chirp start frequency, Hz (default 1)')
    p.add_argument('--chirp-end', type=float, default=50.0, help='chirp end frequency, Hz')
    p.add_argument('--chirp-duration', type=float, default=5.0, help='chirp length, s')
    p.add_argument('--duration', type=float, default=None,
                   help='simulated time per run, s (default per test kind)')
    p.add_argument('--dt', type=float, default=1e-3, help='control period, s (default 1e-3)')
    p.add_argument('--open-loop', action='store_true',
                   help='apply the waveform as motor torque (no controller)')
    p.add_argument('--controller', action='append', default=[], metavar='NAME=VALUE',
                   help='controller parameter, e.g. velocity.ki=0 (repeatable)')
    p.add_argument('--feedback', choices=('motor', 'output'), default=None,
                   help='controller feedback (shortcut for --controller feedback=...)')
    p.add_argument('--load', type=float, default=0.0, help='constant load torque, N·m')
    p.add_argument('--bode', action='store_true',
                   help='also compute a Bode plot (stepped sine, or the chirp itself with '
                        '--test chirp) for up to 8 variants, linear curve overlaid')
    p.add_argument('--bode-frequencies', default='0.5:60:14', metavar='F0:F1:N',
                   help='stepped-sine frequencies: N log-spaced from F0 to F1 Hz, or a list')
    p.add_argument('--workers', type=int, default=None,
                   help='worker processes (default: all cores; 1 = in-process)')
    p.add_argument('--out', default=None, metavar='DIR', help='write CSV, Markdown and PNGs')
    p.add_argument('--no-plots', action='store_true', help='with --out: no PNGs')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--allow-large', action='store_true',
                   help=f'run more than {MAX_VARIANTS} variants')
    return p


def _refuse(option: str, value: float, why: str, allowed: str) -> _UsageError:
    return _UsageError(f'{option} = {value:g} refused: {why}, allowed {allowed}')


def _positive(args, option: str, lo: float, hi: float, unit: str) -> None:
    value = getattr(args, option.lstrip('-').replace('-', '_'))
    if value is None:
        return
    if not math.isfinite(value):
        raise _refuse(option, value, 'must be finite', f'[{lo:g}, {hi:g}] {unit}')
    if not lo <= value <= hi:
        raise _refuse(option, value, 'is out of range', f'[{lo:g}, {hi:g}] {unit}')


def check_options(args) -> None:
    """Refuse numeric options that cannot make a run, in one line, before any simulation.

    ``--dt 0`` used to divide by zero, ``--load nan`` to give NaN states and then a fit
    error, a duration shorter than the sine's start delay and settling time an empty
    analysis window.
    """
    _positive(args, '--dt', 1e-5, 0.1, 's')
    _positive(args, '--frequency', 1e-3, 1e3, 'Hz')
    _positive(args, '--chirp-end', 1e-3, 1e3, 'Hz')
    _positive(args, '--chirp-duration', 1e-3, 1e4, 's')
    _positive(args, '--duration', 1e-3, 1e5, 's')
    for option, value, unit in (('--load', args.load, 'N·m'),
                                ('--amplitude', args.amplitude, 'rad or N·m')):
        if value is not None and not (math.isfinite(value) and abs(value) <= 1e6):
            raise _refuse(option, value, 'must be finite', f'[-1e6, 1e6] {unit}')
    if args.chirp_end is not None and args.chirp_end <= args.frequency and args.test == 'chirp':
        raise _UsageError(f'--chirp-end = {args.chirp_end:g} refused: must be above the '
                          f'start frequency --frequency {args.frequency:g} Hz')
    if args.test in ('sine', 'chirp') and max(args.frequency, args.chirp_end) >= 0.5 / args.dt:
        f = max(args.frequency, args.chirp_end) if args.test == 'chirp' else args.frequency
        if f >= 0.5 / args.dt:
            raise _UsageError(f'frequency {f:g} Hz refused: not below the Nyquist frequency '
                              f'of the control rate, 1/(2 dt) = {0.5 / args.dt:g} Hz')


def check_out_dir(out: str) -> None:
    """Create ``--out`` and write a probe file in it now, not after the simulations."""
    try:
        os.makedirs(out, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise _UsageError(f'--out = {out} refused: cannot write into it '
                          f'({exc.strerror or exc})') from None


def parse_frequencies(text: str) -> np.ndarray:
    """``F0:F1:N`` (N log-spaced values) or a comma list of frequencies (Hz)."""
    try:
        if ':' in text:
            a, b, n = text.split(':')
            f0, f1, n = float(a), float(b), int(n)
            if not (0 < f0 < f1) or n < 2:
                raise ValueError
            return np.logspace(np.log10(f0), np.log10(f1), n)
        freqs = np.array([float(x) for x in text.split(',')])
        if freqs.size == 0 or np.any(freqs <= 0):
            raise ValueError
        return freqs
    except ValueError:
        raise _UsageError(f'--bode-frequencies {text!r}: expected F0:F1:N with 0 < F0 < F1 '
                          'and N >= 2, or a list of positive frequencies') from None


def _test_from(args) -> TestCondition:
    ctrl = {}
    for a in args.controller:
        name, value = parse_assignment('controller.' + a)
        ctrl[name[len('controller.'):]] = value
    if args.feedback:
        ctrl['feedback'] = args.feedback
    mode = 'open_loop' if args.open_loop else 'closed_loop'
    amp = args.amplitude
    if amp is None:
        amp = 50.0 if args.test == 'free' else (0.5 if args.open_loop else 0.05)
    return TestCondition(kind=args.test, amplitude=amp, frequency=args.frequency, mode=mode,
                         controller=ctrl, load_torque=args.load, duration=args.duration,
                         dt=args.dt, chirp_end_frequency=args.chirp_end,
                         chirp_duration=args.chirp_duration)


def _write(path: str, text: str) -> None:
    with open(path, 'w') as fh:
        fh.write(text)


def _slug(name: str) -> str:
    return name.replace('.', '_').replace('/', '_')


def _run_article(args, out: Optional[str]) -> int:
    from swg_actuator.study.article import run_article
    t0 = time.perf_counter()
    study = run_article(workers=args.workers, progress=not args.no_progress)
    md = study.to_markdown()
    print(md)
    wall = time.perf_counter() - t0
    runs = sum(len(s.results) for s in study.sweeps.values())
    sim = sum(s.simulated_seconds() for s in study.sweeps.values())
    print(f'{runs} runs, {sim:.1f} s simulated in {wall:.2f} s wall', file=sys.stderr)
    if out:
        os.makedirs(out, exist_ok=True)
        _write(os.path.join(out, 'article_tables.md'), md)
        for key, sweep in study.sweeps.items():
            sweep.to_csv(os.path.join(out, f'{key}.csv'))
        if not args.no_plots:
            for p in study.plot(out):
                print(f'wrote {p}', file=sys.stderr)
    return 0


def _run_sweep(args, out: Optional[str]) -> int:
    from swg_actuator.study.runner import run_variants
    base = dict(PRESETS[args.preset])
    for a in args.set:
        name, value = parse_assignment(a)
        if name.startswith(('controller.', 'test.')) or name == 'damping':
            raise _UsageError(f'--set {a!r}: only gear parameters (use --controller, '
                              '--frequency/--amplitude, or --vary damping=...)')
        base[name] = value
    test = _test_from(args)
    if test.kind == 'sine':
        need = test.start_delay + test.settle + 1.0 / test.frequency
        if test.total_duration < need:
            raise _UsageError(f'--duration = {test.total_duration:g} refused: the sine '
                              f'needs start delay {test.start_delay:g} s + settling '
                              f'{test.settle:g} s + one period {1 / test.frequency:g} s, '
                              f'allowed >= {need:g} s')
    varies = [parse_vary(v) for v in args.vary]
    n = count_variants(varies)
    base_test = {'frequency': test.frequency, 'amplitude': test.amplitude}
    variants = expand(varies, base, test.controller, base_test,
                      max_variants=None if args.allow_large else MAX_VARIANTS)
    if n > MAX_VARIANTS:
        print(f'sweep: {n} variants (--allow-large)', file=sys.stderr)
    freqs = parse_frequencies(args.bode_frequencies) if args.bode else None
    if args.workers is not None and args.workers < 1:
        raise _UsageError(f'--workers {args.workers}: must be >= 1')
    result = run_variants(variants, test, workers=args.workers,
                          progress=not args.no_progress, keep_trace=bool(out))
    print(f'# {test.describe()}')
    print(result.to_text())
    print(f'{len(variants)} runs, {result.simulated_seconds():.1f} s simulated in '
          f'{result.wall_s:.2f} s wall on {result.workers} worker(s) '
          f'({result.simulated_seconds() / max(result.wall_s, 1e-9):.0f}× real time)',
          file=sys.stderr)
    if not out:
        if freqs is not None:
            _bode(variants, test, freqs, None, args)
        return 0
    os.makedirs(out, exist_ok=True)
    result.to_csv(os.path.join(out, 'sweep.csv'))
    _write(os.path.join(out, 'sweep.md'), result.to_markdown('Sweep'))
    written = [os.path.join(out, 'sweep.csv'), os.path.join(out, 'sweep.md')]
    if not args.no_plots:
        from swg_actuator.study import plots
        if result.varied:
            x = result.varied[0]
            for fig in _PLOTTED[test.kind]:
                written.append(plots.plot_figure_vs_parameter(
                    result, fig, os.path.join(out, f'{fig}_vs_{_slug(x)}.png')))
        if test.kind in ('step', 'sine', 'free'):
            written.append(plots.plot_steps(result, os.path.join(out, 'responses.png')))
        if freqs is not None or test.kind == 'chirp':
            written.append(_bode(variants, test, freqs, out, args))
    for p in written:
        if p:
            print(f'wrote {p}', file=sys.stderr)
    return 0


def _bode(variants, test, freqs, out, args) -> Optional[str]:
    """Bode of the first variants: from the chirp itself, or by stepped sine."""
    from concurrent.futures import ProcessPoolExecutor
    from swg_actuator.study.bode import chirp_bode, linear_response, stepped_sine_bode
    from swg_actuator.study.runner import test_for
    curves = []
    chosen = variants[:_MAX_BODE_CURVES]
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    pool = (ProcessPoolExecutor(max_workers=workers)
            if workers > 1 and freqs is not None else None)
    try:
        for v in chosen:
            vt = test_for(v, test)
            if freqs is None:
                c = chirp_bode(v.gear, vt, label=v.label_text())
            else:
                c = stepped_sine_bode(v.gear, freqs, vt, executor=pool, label=v.label_text())
            lin = linear_response(v.gear, c.frequency_hz, vt.mode, vt.controller, vt.dt)
            print(f'# Bode {c.label}: f (Hz), |H| (dB), phase (deg), '
                  'linear |H| (dB), linear phase (deg)')
            for k, f in enumerate(c.frequency_hz):
                print(f'{f:9.3f} {c.magnitude_db[k]:8.2f} {c.phase_deg[k]:8.1f} '
                      f'{lin.magnitude_db[k]:8.2f} {lin.phase_deg[k]:8.1f}')
            curves.append(c)
    finally:
        if pool is not None:
            pool.shutdown()
    if out is None:
        return None
    from swg_actuator.study import plots
    return plots.plot_bode(curves, os.path.join(out, 'bode.png'), test.describe())


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad input)."""
    argv = sys.argv[1:] if argv is None else argv
    from swg_actuator.study.runner import single_thread_blas
    single_thread_blas()  # see its docstring: BLAS threads only slow the per-run fits
    try:
        args = build_parser().parse_args(argv)
        check_options(args)
        out = args.out
        if out:
            check_out_dir(out)
        if args.command == 'article' or args.article:
            if args.vary:
                raise _UsageError('--article takes no --vary (its variations are fixed)')
            return _run_article(args, out)
        return _run_sweep(args, out)
    except (_UsageError, VariantError, ParameterError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f'sweep: error: {msg}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
