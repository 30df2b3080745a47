r"""The article's Tables 1–3 (and its stiffness study) as computed tables on the nominal gear.

The article states its results as words ("Minimal", "Significant", "> 15°").
Here every cell is a number from a simulation of the nominal gear
(:data:`~swg_actuator.model.parameters.PRESETS` ``article_nominal``) under a
stated test condition.  The conditions are fixed module constants, shown next
to every table, and chosen for physical reasons (given with each), not to hit
the article's words:

``SINE``
    Setpoint sine 0.05 rad (2.9°) at 1 Hz, default controller (cascade P–PI,
    motor-encoder feedback, velocity feed-forward, 1 kHz) -- a fin-actuator
    style tracking test well inside the 10 Hz velocity loop and the 33 Hz mesh
    mode.  Used for phase lag, amplitude ratio and waveform distortion
    (Tables 1, 2, 3 and stiffness).
``OPEN_SINE``
    Motor torque sine 0.5 N·m at 1 Hz, open loop: the gear's own transmission
    of a sinusoidal drive (the article's "drop in output amplitude"); the
    amplitude ratio is 20·log10(θ_o/T_m) in dB re 1 rad/(N·m).
``SINE_10``
    Setpoint sine 0.01 rad at 10 Hz, default controller: phase lag near the
    loop's bandwidth, where stiffness matters (article section 3).
``STEP_PP``
    Step 0.2 rad, proportional cascade (K_p = 40 1/s, K_v = 20 N·m·s/rad,
    K_i = 0).  Rigid-body closed loop
    :math:`J s^2 + (f + K_v)s + K_v K_p` with J = J_i + J_o = 1.69 kg·m² and
    f = f_i + f_o = 64 N·m·s/rad gives ζ = (f + K_v)/(2\sqrt{J K_v K_p}) ≈ 1.14
    nominal, 0.71 at 0.5× and 4.6 at 5× damping: the loop's damping comes from
    the gear, which is the premise of the article's Table 1.  The 0.2 rad step
    makes the 2 % band (4 mrad) wider than the backlash (2.3 mrad), so the
    output's free travel inside the gap does not decide the settling time.
``STEP_PPI``
    The same step with the default P–PI controller, for contrast: its
    integrator winds up against viscous drag during the move, so *more*
    damping gives *more* overshoot -- the opposite of the article's Table 1.
``STATIC``
    Step 0.01 rad against a constant 10 N·m load (an aerodynamic hinge
    moment), default controller.  The motor encoder cannot see the gear, so
    the integrator puts the motor exactly on target and the output rests
    β + T_l/K behind it: the static positioning error.
``LIMIT_CYCLE``
    Step 0.01 rad, output-encoder feedback with integral action (K_p = 20 1/s,
    K_v = 20 N·m·s/rad, K_i = 50 N·m/rad).  This is the classical backlash
    limit-cycle setting: with the output measured, the integrator keeps
    pushing the motor across the gap.  The default gains are unstable with
    output feedback (the non-collocated 33 Hz mesh mode saturates the motor
    even at zero backlash), so the output loop is detuned to about 1.2 Hz
    bandwidth; at 2β = 0 it settles without oscillation.  With motor-side
    feedback and viscous friction only, backlash does not self-oscillate.
``FREE``
    Free vibration of the loaded mesh (open loop, 50 N·m load balanced by
    the motor, teeth in contact throughout): natural frequency and damping
    ratio from a decay fit.
``CHIRP``
    Setpoint chirp 0.01 rad, 0.5→60 Hz in 8 s, default controller: −3 dB
    bandwidth and resonance peak of the servo loop.

Lubricant (Table 3): damping multiplier :math:`m(T) = (1-w) + w\,\eta(T)/\eta(T_{ref})`
of :mod:`swg_actuator.model.lubricant`, applied to C, f_m and f_o.
"""

from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from swg_actuator.model.lubricant import viscosity
from swg_actuator.model.parameters import ARCMIN, preset
from swg_actuator.study.bode import linear_response
from swg_actuator.study.figures import TestCondition
from swg_actuator.study.runner import format_value, run_variants, SweepResult
from swg_actuator.study.variants import expand, parse_vary

__all__ = ['SINE', 'OPEN_SINE', 'SINE_10', 'STEP_PP', 'STEP_PPI', 'STATIC', 'LIMIT_CYCLE',
           'FREE', 'CHIRP',
           'ArticleTable', 'ArticleStudy', 'run_article', 'DAMPING_LEVELS',
           'BACKLASH_LEVELS', 'STIFFNESS_LEVELS', 'GREASE_TEMPERATURES']

SINE = TestCondition(kind='sine', amplitude=0.05, frequency=1.0)
OPEN_SINE = TestCondition(kind='sine', amplitude=0.5, frequency=1.0, mode='open_loop')
SINE_10 = TestCondition(kind='sine', amplitude=0.01, frequency=10.0)
STEP_PP = TestCondition(kind='step', amplitude=0.2, duration=3.0,
                        controller={'position.kp': 40.0, 'velocity.kp': 20.0,
                                    'velocity.ki': 0.0})
STEP_PPI = TestCondition(kind='step', amplitude=0.2, duration=3.0)
STATIC = TestCondition(kind='step', amplitude=0.01, duration=3.0, load_torque=10.0)
LIMIT_CYCLE = TestCondition(kind='step', amplitude=0.01, duration=6.0,
                            controller={'feedback': 'output', 'position.kp': 20.0,
                                        'velocity.kp': 20.0, 'velocity.ki': 50.0})
FREE = TestCondition(kind='free', amplitude=50.0)
CHIRP = TestCondition(kind='chirp', amplitude=0.01, frequency=0.5, chirp_end_frequency=60.0,
                      chirp_duration=8.0)

#: Levels of the article's study.
DAMPING_LEVELS = (0.5, 1.0, 5.0)
#: Backlash 2β as multiples of the nominal 8 arcmin ("≈0" is exactly 0: a limit cycle's
#: amplitude scales with β, so any finite value gives a proportionally small cycle).
BACKLASH_LEVELS = (0.0, 1.0, 2.0)
STIFFNESS_LEVELS = (1.0, 4.0)
GREASE_TEMPERATURES = (-40.0, 20.0, 70.0)


@dataclass
class ArticleTable:
    """One computed table: header, rows of numbers, and the conditions it was run under."""

    title: str
    header: List[str]
    rows: List[List[Any]]
    conditions: List[str]
    note: str = ''

    def to_markdown(self) -> str:
        """Markdown: title, the test conditions, the table, the note."""
        out = [f'### {self.title}', '']
        out += [f'- {c}' for c in self.conditions]
        out += ['', '| ' + ' | '.join(self.header) + ' |', '|' + '---|' * len(self.header)]
        out += ['| ' + ' | '.join(format_value(x) for x in r) + ' |' for r in self.rows]
        if self.note:
            out += ['', self.note]
        return '\n'.join(out) + '\n'

    def column(self, name: str) -> List[Any]:
        """Values of the column whose header starts with ``name``."""
        k = next(i for i, h in enumerate(self.header) if h.startswith(name))
        return [r[k] for r in self.rows]


@dataclass
class ArticleStudy:
    """All computed tables plus the sweeps behind them (for plots and tests).

    ``bode`` holds the closed-loop Bode curves of the stiffness study (one
    :class:`~swg_actuator.study.transfer.BodeData` per level, the linear curve
    attached), taken from the chirp runs of the table: plotting runs nothing.
    """

    tables: Dict[str, ArticleTable]
    sweeps: Dict[str, SweepResult] = field(default_factory=dict)
    bode: List[Any] = field(default_factory=list)

    def to_markdown(self) -> str:
        """All tables, in article order."""
        return '\n'.join(t.to_markdown() for t in self.tables.values())

    def plot(self, outdir: str) -> List[str]:
        """Write the study's PNG figures into ``outdir``; return the paths."""
        from swg_actuator.study import plots
        return plots.article_figures(self, outdir)


def _variants(spec: str, base: Dict[str, Any]):
    return expand([parse_vary(spec)], base)


def _run(spec_or_variants, test, base, executor, progress, desc) -> SweepResult:
    variants = (_variants(spec_or_variants, base) if isinstance(spec_or_variants, str)
                else spec_or_variants)
    return run_variants(variants, test, executor=executor, workers=1, progress=progress,
                        desc=desc)


def _with_linear(data, values, test, label):
    """Label a chirp run's transfer estimate and attach the linear curve over its band."""
    data.label = label
    if data.frequency_hz.size:
        dense = np.logspace(np.log10(data.frequency_hz[0]),
                            np.log10(data.frequency_hz[-1]), 400)
        data.linear = linear_response(values, dense, test.mode, test.controller, test.dt)
    return data


def _levels(xs: Sequence[float]) -> str:
    return ','.join(f'{x:g}x' for x in xs)


def run_article(executor: Optional[Executor] = None, workers: Optional[int] = None,
                progress: bool = False, base: Optional[Dict[str, Any]] = None,
                which: Sequence[str] = ('damping', 'backlash', 'stiffness', 'grease')
                ) -> ArticleStudy:
    """Compute the article's tables on the nominal gear.

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Shared by all sweeps; default a ProcessPoolExecutor of ``workers``.
    workers : int, optional
        Processes of the default executor (1 = run in this process).
    progress : bool
        tqdm progress bars on stderr.
    base : dict, optional
        Gear parameters the study starts from; default ``article_nominal``.
    which : sequence of str
        Subset of ``'damping'``, ``'backlash'``, ``'stiffness'``, ``'grease'``.

    Returns
    -------
    ArticleStudy
    """
    base = dict(base) if base is not None else preset('article_nominal')
    own = None
    if executor is None and (workers is None or workers > 1):
        own = executor = ProcessPoolExecutor(max_workers=workers)
    tables: Dict[str, ArticleTable] = {}
    sweeps: Dict[str, SweepResult] = {}
    bode = []

    def go(key, spec, test):
        sweeps[key] = _run(spec, test, base, executor, progress, key)
        return sweeps[key]

    try:
        if 'damping' in which:
            spec = 'damping=' + _levels(DAMPING_LEVELS)
            s, pp, ppi, ol = (go('damping_sine', spec, SINE), go('damping_step', spec, STEP_PP),
                              go('damping_step_ppi', spec, STEP_PPI),
                              go('damping_open_loop', spec, OPEN_SINE))
            rows = []
            for k, (a, b, c, d) in enumerate(zip(s.results, pp.results, ppi.results,
                                                 ol.results)):
                fa, fb, fc, fd = a.figures, b.figures, c.figures, d.figures
                rows.append([f'{DAMPING_LEVELS[k]:g}×', fa.phase_lag_deg,
                             fa.amplitude_ratio_db, fd.amplitude_ratio_db, fb.overshoot_pct,
                             fb.settling_time, fb.rise_time, fc.overshoot_pct,
                             fc.settling_time])
            tables['damping'] = ArticleTable(
                'Table 1 — viscous damping (C, f_m, f_o scaled together)',
                ['damping', 'phase lag (deg)', 'amplitude ratio (dB)',
                 'open-loop θ_o/T_m (dB re rad/(N·m))', 'overshoot P–P (%)',
                 'settling 2 % P–P (s)', 'rise 10–90 % P–P (s)',
                 'overshoot P–PI (%)', 'settling 2 % P–PI (s)'],
                rows,
                [f'sine: {SINE.describe()}', f'open loop: {OPEN_SINE.describe()}',
                 f'step P–P: {STEP_PP.describe()}',
                 f'step P–PI: {STEP_PPI.describe()}'],
                'The P–PI columns show the controller effect described in '
                'swg_actuator.study.article: integral action reverses the overshoot trend.')
        if 'backlash' in which:
            spec = 'gear.backlash=' + _levels(BACKLASH_LEVELS)
            st, s, lc = (go('backlash_static', spec, STATIC), go('backlash_sine', spec, SINE),
                         go('backlash_limit_cycle', spec, LIMIT_CYCLE))
            rows = []
            for k, (a, b, c) in enumerate(zip(st.results, s.results, lc.results)):
                fa, fb, fc = a.figures, b.figures, c.figures
                bl = st.variants[k].gear['gear.backlash']
                rows.append([f'{BACKLASH_LEVELS[k]:g}× ({bl / ARCMIN:.3g} arcmin)',
                             fa.static_error, fb.flattening_torque, fb.thd_output,
                             fb.phase_lag_deg, 'yes' if fc.limit_cycle == 1.0 else 'no',
                             fc.limit_cycle_amplitude, fc.limit_cycle_frequency])
            tables['backlash'] = ArticleTable(
                'Table 2 — backlash 2β',
                ['backlash', 'static error (rad)', 'torque zero-crossing flattening (1)',
                 'THD output (1)', 'phase lag (deg)', 'limit cycle',
                 'limit-cycle amplitude (rad)', 'limit-cycle frequency (Hz)'],
                rows,
                [f'static error: {STATIC.describe()}', f'waveform: {SINE.describe()}',
                 f'limit cycle: {LIMIT_CYCLE.describe()}'],
                'Static error = setpoint − output at rest; expected β + T_l/K with '
                'motor-side feedback.')
        if 'stiffness' in which:
            spec = 'gear.stiffness=' + _levels(STIFFNESS_LEVELS)
            fr, s, s10, ch = (go('stiffness_free', spec, FREE), go('stiffness_sine', spec, SINE),
                              go('stiffness_sine_10', spec, SINE_10),
                              go('stiffness_chirp', spec, CHIRP))
            rows = []
            fn0 = fr.results[0].figures.natural_frequency_hz
            for k, (a, b, e, c) in enumerate(zip(fr.results, s.results, s10.results,
                                                 ch.results)):
                fa, fb, fe, fc = a.figures, b.figures, e.figures, c.figures
                rows.append([f'{STIFFNESS_LEVELS[k]:g}×', fa.natural_frequency_hz,
                             fa.natural_frequency_hz / fn0, fa.fn_linear_hz, fa.damping_ratio,
                             fb.phase_lag_deg, fe.phase_lag_deg, fc.bandwidth_hz, fc.peak_db,
                             fc.peak_hz])
            tables['stiffness'] = ArticleTable(
                'Stiffness study (article section 3)',
                ['stiffness K', 'natural frequency, simulated (Hz)', 'ratio to 1×',
                 'formula √(K(J_i+J_o)/(J_i J_o)) (Hz)', 'damping ratio (1)',
                 'phase lag 1 Hz (deg)', 'phase lag 10 Hz (deg)',
                 'servo −3 dB bandwidth (Hz)', 'servo peak (dB)',
                 'peak at (Hz)'],
                rows,
                [f'natural frequency: {FREE.describe()}', f'phase lag 1 Hz: {SINE.describe()}',
                 f'phase lag 10 Hz: {SINE_10.describe()}',
                 f'bandwidth and peak: {CHIRP.describe()}; bandwidth = first frequency 3 dB '
                 'below the lowest-frequency gain, peak relative to it'])
            bode = [_with_linear(r.response, v.gear, CHIRP, f'K ×{k:g}')
                    for k, v, r in zip(STIFFNESS_LEVELS, ch.variants, ch.results)]
        if 'grease' in which:
            variants = expand([parse_vary('lubricant=grease_a,grease_b'),
                               parse_vary('temperature=' + ','.join(
                                   f'{t:g}' for t in GREASE_TEMPERATURES))], base)
            s = go('grease_sine', variants, SINE)
            ol = go('grease_open_loop', variants, OPEN_SINE)
            # A 5 °C grid for the plot: three points per grease hide where Grease A's
            # lag takes off.
            go('grease_curve', expand([parse_vary('lubricant=grease_a,grease_b'),
                                       parse_vary('temperature=-40:70:23')], base), SINE)
            rows = []
            for v, r, o in zip(s.variants, s.results, ol.results):
                f = r.figures
                g, temp = v.gear['lubricant'], v.gear['temperature']
                rows.append([g.replace('grease_', 'Grease ').title(),
                             temp, viscosity(g, temp), f.damping_multiplier, f.phase_lag_deg,
                             f.amplitude_ratio_db, o.figures.amplitude_ratio_db])
            tables['grease'] = ArticleTable(
                'Table 3 — lubricant and temperature',
                ['lubricant', 'temperature (°C)', 'base-oil viscosity (mPa·s)',
                 'damping multiplier (1)', 'phase lag (deg)', 'amplitude ratio (dB)',
                 'open-loop θ_o/T_m (dB re rad/(N·m))'],
                rows,
                [f'sine: {SINE.describe()}', f'open loop: {OPEN_SINE.describe()}',
                 'damping multiplier m(T) = (1 − w) + w·η(T)/η(20 °C), w calibrated on '
                 'Grease A at −40 °C = 5× (swg_actuator.model.lubricant)'])
    finally:
        if own is not None:
            own.shutdown()
    return ArticleStudy(tables, sweeps, bode)
