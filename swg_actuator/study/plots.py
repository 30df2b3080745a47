"""PNG figures of sweeps and of the article study (matplotlib, Agg backend, no display).

* :func:`plot_figure_vs_parameter` -- a figure (e.g. phase lag) against the
  first varied parameter, one line per combination of the others;
* :func:`plot_steps` -- overlaid output traces (step responses) of all variants;
* :func:`plot_bode` -- magnitude and phase of simulated responses with the
  linear analytic two-mass curve overlaid;
* :func:`article_figures` -- the set written by ``sweep --article``.
"""

import os
from typing import Dict, List, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)

from swg_actuator.model.parameters import GEAR_SCHEMA  # noqa: E402
from swg_actuator.study.figures import FIGURE_UNITS  # noqa: E402
from swg_actuator.study.runner import format_value, SweepResult  # noqa: E402

__all__ = ['plot_figure_vs_parameter', 'plot_steps', 'plot_bode', 'article_figures']


def _axis_value(v):
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return str(v)


def plot_figure_vs_parameter(sweep: SweepResult, figure: str, path: str,
                             parameter: str = None) -> str:
    """Plot ``figure`` against ``parameter`` (default: first varied) and save a PNG.

    String parameters (lubricant) are drawn as categories.

    Returns
    -------
    str
        The written path.
    """
    varied = sweep.varied
    if not varied:
        raise ValueError('nothing was varied')
    x_name = parameter or varied[0]
    others = [n for n in varied if n != x_name]
    groups: Dict[str, List] = {}
    for v, r in zip(sweep.variants, sweep.results):
        key = ', '.join(f'{n}={format_value(v.label[n])}' for n in others)
        groups.setdefault(key, []).append((_axis_value(v.label[x_name]),
                                           getattr(r.figures, figure)))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for key, pts in groups.items():
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        if all(isinstance(x, float) for x in xs):
            order = sorted(range(len(xs)), key=lambda k: xs[k])
            xs = [xs[k] for k in order]
            ys = [ys[k] for k in order]
        ax.plot(xs, ys, 'o-', label=key or None)
    unit = FIGURE_UNITS.get(figure, '')
    x_unit = GEAR_SCHEMA[x_name].unit if x_name in GEAR_SCHEMA else ''
    ax.set_xlabel(f'{x_name} ({x_unit})' if x_unit not in ('', '1') else x_name)
    ax.set_ylabel(f'{figure} ({unit})' if unit else figure)
    ax.set_title(sweep.test.describe(), fontsize=8)
    ax.grid(True, alpha=0.3)
    if any(groups):
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_steps(sweep: SweepResult, path: str, max_lines: int = 30) -> str:
    """Overlay the output traces θ_o(t) of all variants (first ``max_lines``) and save."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    first = True
    for v, r in list(zip(sweep.variants, sweep.results))[:max_lines]:
        if r.t.size == 0:
            continue
        if first:
            ax.plot(r.t, r.setpoint, 'k--', lw=0.8, label='setpoint')
            first = False
        ax.plot(r.t, r.output, lw=1.0, label=v.label_text())
    ax.set_xlabel('t (s)')
    ax.set_ylabel('output angle θ_o (rad)')
    ax.set_title(sweep.test.describe(), fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_bode(curves: Sequence, path: str, title: str = '') -> str:
    """Bode magnitude/phase of several :class:`~swg_actuator.study.transfer.BodeData` and save.

    Each curve's attached linear analytic response is drawn as a line in the
    same colour.
    """
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6.5))
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for k, c in enumerate(curves):
        col = colours[k % len(colours)]
        axes[0].semilogx(c.frequency_hz, c.magnitude_db, 'o', ms=3.5, color=col,
                         label=c.label)
        axes[1].semilogx(c.frequency_hz, c.phase_deg, 'o', ms=3.5, color=col)
        if c.linear is not None:
            axes[0].semilogx(c.linear.frequency_hz, c.linear.magnitude_db, '-', lw=1.0,
                             color=col, label=f'{c.label}: linear two-mass')
            axes[1].semilogx(c.linear.frequency_hz, c.linear.phase_deg, '-', lw=1.0,
                             color=col)
    unit = 'rad/rad' if (curves and curves[0].kind == 'closed_loop') else 'rad/(N·m)'
    axes[0].set_ylabel(f'|H| (dB, {unit})')
    axes[1].set_ylabel('phase (deg)')
    axes[1].set_xlabel('frequency (Hz)')
    for ax in axes:
        ax.grid(True, which='both', alpha=0.3)
    axes[0].legend(fontsize=7)
    if title:
        axes[0].set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def article_figures(study, outdir: str) -> List[str]:
    """Write the article study's figures into ``outdir``.

    Phase lag vs damping, overlaid step responses (damping), output traces of
    the backlash limit-cycle test, phase lag vs temperature per grease, and the
    closed-loop Bode (chirp) for 1× and 4× stiffness with the linear curves.
    Only draws: every curve comes from ``study`` (an ArticleStudy), nothing is
    simulated here.
    """
    os.makedirs(outdir, exist_ok=True)
    out = []
    sw = study.sweeps
    if 'damping_sine' in sw:
        out.append(plot_figure_vs_parameter(sw['damping_sine'], 'phase_lag_deg',
                                            os.path.join(outdir, 'phase_lag_vs_damping.png')))
        out.append(plot_steps(sw['damping_step'],
                              os.path.join(outdir, 'step_vs_damping.png')))
    if 'backlash_limit_cycle' in sw:
        out.append(plot_steps(sw['backlash_limit_cycle'],
                              os.path.join(outdir, 'limit_cycle_vs_backlash.png')))
    if 'grease_sine' in sw:
        out.append(plot_figure_vs_parameter(sw.get('grease_curve', sw['grease_sine']),
                                            'phase_lag_deg',
                                            os.path.join(outdir, 'phase_lag_vs_temperature.png'),
                                            parameter='temperature'))
    if study.bode and 'stiffness_chirp' in sw:
        out.append(plot_bode(study.bode, os.path.join(outdir, 'bode_stiffness.png'),
                             sw['stiffness_chirp'].test.describe()))
    return out
