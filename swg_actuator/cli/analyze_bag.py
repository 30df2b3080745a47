"""``analyze_bag``: offline servo-loop analysis of a recorded rosbag2 MCAP bag.

Reads the bag without ROS, lists its topics, decodes every message (undecodable messages
and damaged chunks are skipped and counted per topic), and when the loop topics are present
prints the figures (sine: phase lag, gain, across-gear lag, THD, flattening; step: rise,
overshoot, settling, error; limit cycle), writes JSON and PNG plots.

A bag that spans parameter changes (recorded ``/parameter_events``) or a gap in the
joint_states stamps (a restart) is split into segments, each analysed on its own (settle
periods skipped after each change), and printed as a table instead of one figure mixing
regimes. The gear ratio i of the across-gear lag θ_m/i comes from ``--ratio``, else from
the bag (``gear.ratio`` in /parameter_events, else the ``ratio`` analyzer_node reported in
/diagnostics); the tool says which, and without one it leaves that figure out.

Exit status: 0 done (also when the bag has no loop topics — it says so), 2 bad input
(missing/empty/truncated/non-MCAP bag, bad metadata.yaml, bad option, joint names not in
the bag, a record too short for the analysis asked, unwritable output), one line on stderr.
"""

import argparse
import json
import math
from pathlib import Path
import sys
import tempfile

import numpy as np

from ..analysis.latency import latency_stats, period_stats
from ..analysis.loop import active_part, analyze_loop, classify_setpoint, sine_figures
from ..analysis.online import DEFAULT_WINDOW_PERIODS
from ..analysis.segments import log_to_stamp, parameter_changes, split_segments, stamp_gaps
from ..bag.loop_record import JOINT_STATE, load_loop, LoopData, read_loop, usable_ratio
from ..bag.reader import BagError, BagReader

__all__ = ['main', 'read_loop', 'load_loop', 'LoopData', 'lag_over_time', 'run',
           'check_options', 'build_parser']


#: Message count from which the progress bar is shown even when stderr is no terminal
#: (about 3 minutes of the loop's topics at 1 kHz: a read that takes tens of seconds).
LONG_BAG_MESSAGES = 500_000
#: Bounds of the options given in periods of the excitation.
MAX_PERIODS = 10_000.0
#: Most lag-over-time windows computed; the step grows beyond this (a long bag at a high
#: excitation frequency would otherwise fit tens of thousands of windows).
MAX_LAG_WINDOWS = 2000


def lag_over_time(d, frequency, ratio, window_periods=DEFAULT_WINDOW_PERIODS,
                  step_periods=1.0, t_start=None, t_end=None):
    """Phase lags over sliding windows (the online analyzer's figure, offline).

    Only the fundamental is fitted: over whole periods the harmonics are orthogonal to it,
    so lag and gain are the same as with the harmonics in the model, at a fifth of the
    cost (a 9-minute bag at 1 Hz: 540 windows).

    Parameters
    ----------
    d : LoopData
    frequency : float
        Excitation frequency (Hz), > 0.
    ratio : float or None
        Gear ratio i for the across-gear lag (None: not computed).
    window_periods, step_periods : float
        Window width and step in periods (> 0); the step grows so that at most
        :data:`MAX_LAG_WINDOWS` windows are fitted.
    t_start, t_end : float, optional
        Part of the record to cover (s); windows never cross these bounds.

    Returns
    -------
    list of dict
        ``{'t': window end (s), 'phase_lag_deg', 'gear_lag_deg', 'amplitude_ratio_db'}``.
    """
    if not (frequency > 0 and window_periods > 0 and step_periods > 0):
        raise ValueError(f'lag_over_time needs frequency, window_periods and step_periods '
                         f'> 0, got {frequency}, {window_periods}, {step_periods}')
    out = []
    if d.t_sp.size < 2 or d.t_js.size < 2:
        return out
    lo = max(d.t_sp[0], d.t_js[0]) if t_start is None else t_start
    hi = min(d.t_sp[-1], d.t_js[-1]) if t_end is None else t_end
    width = window_periods / frequency
    step = max(step_periods / frequency, (hi - lo - width) / MAX_LAG_WINDOWS)
    t_win = lo + width
    while t_win <= hi + 1e-9:
        w0 = max(lo, t_win - width * 1.05)
        a_sp = np.searchsorted(d.t_sp, w0, side='left')
        a_js = np.searchsorted(d.t_js, w0, side='left')
        b_sp = np.searchsorted(d.t_sp, t_win, side='right')
        b_js = np.searchsorted(d.t_js, t_win, side='right')
        r = sine_figures(d.t_sp[a_sp:b_sp], d.sp[a_sp:b_sp], d.t_js[a_js:b_js],
                         d.theta_o[a_js:b_js], frequency, theta_m=d.theta_m[a_js:b_js],
                         ratio=ratio, harmonics=1)
        if r is not None:
            out.append({'t': float(t_win), 'phase_lag_deg': r.phase_lag_deg,
                        'gear_lag_deg': r.gear_lag_deg,
                        'amplitude_ratio_db': r.amplitude_ratio_db})
        t_win += step
    return out


def _plots(d, result, lags, ratio, out_dir):
    """Write traces.png, phase_lag.png, torque_deflection.png (and steps.png)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(d.t_sp, d.sp, label='setpoint θ_ref')
    ax.plot(d.t_js, d.theta_o, label='output θ_o')
    if ratio:
        ax.plot(d.t_js, d.theta_m / ratio, '--', label=f'motor θ_m / {ratio:g}')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('angle (rad)')
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / 'traces.png', dpi=110)
    plt.close(fig)
    written.append('traces.png')
    if lags:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        t = [x['t'] for x in lags]
        ax.plot(t, [x['phase_lag_deg'] for x in lags], 'o-', label='setpoint → output')
        if ratio:
            ax.plot(t, [x['gear_lag_deg'] for x in lags], 's-',
                    label='across gear θ_m/i → θ_o')
        ax.set_xlabel('window end (s)')
        ax.set_ylabel('phase lag (deg)')
        ax.legend()
        fig.tight_layout()
        fig.savefig(out_dir / 'phase_lag.png', dpi=110)
        plt.close(fig)
        written.append('phase_lag.png')
    if ratio and np.any(np.isfinite(d.torque_g)):
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        ax.plot((d.theta_m / ratio - d.theta_o) * 1e3, d.torque_g, lw=0.6)
        ax.set_xlabel('θ_m/i − θ_o (mrad)')
        ax.set_ylabel('transmitted torque T_g (Nm)')
        ax.set_title('torque–deflection loop')
        fig.tight_layout()
        fig.savefig(out_dir / 'torque_deflection.png', dpi=110)
        plt.close(fig)
        written.append('torque_deflection.png')
    if result is not None and result.steps:
        fig, ax = plt.subplots(figsize=(7, 4))
        result.steps[-1].plot(ax)
        fig.tight_layout()
        fig.savefig(out_dir / 'steps.png', dpi=110)
        plt.close(fig)
        written.append('steps.png')
    return written


def _fmt(v, unit='', spec='.4g'):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return '—'
    return f'{v:{spec}} {unit}'.rstrip()


def _print_analysis(result, out):
    rows = [('waveform', result.waveform)]
    s = result.sine
    if s is not None:
        rows += [('frequency', _fmt(s.frequency_hz, 'Hz')),
                 ('periods analysed', _fmt(s.periods, '', '.0f')),
                 ('phase lag setpoint→output', _fmt(s.phase_lag_deg, 'deg', '.3f')),
                 ('amplitude ratio', _fmt(s.amplitude_ratio_db, 'dB', '.3f')),
                 ('across-gear lag θ_m/i→θ_o', _fmt(s.gear_lag_deg, 'deg', '.3f')),
                 ('THD output', _fmt(100 * s.thd_output, '%', '.3f')),
                 ('THD torque', _fmt(None if s.thd_torque is None else 100 * s.thd_torque,
                                     '%', '.3f')),
                 ('zero-crossing flattening T_g', _fmt(s.flattening_torque, '', '.3f'))]
    for k, st in enumerate(result.steps):
        rows += [(f'step {k + 1} at t={st.t_step:.3f} s', f'{st.initial:.4g} → {st.target:.4g}'),
                 ('  rise time 10–90 %', _fmt(st.rise_time * 1e3, 'ms', '.2f')),
                 ('  overshoot', _fmt(st.overshoot_pct, '%', '.2f')),
                 ('  settling time 2 %', _fmt(st.settling_time * 1e3, 'ms', '.1f')),
                 ('  steady-state error', _fmt(st.steady_state_error, 'rad', '.3g'))]
    lc = result.limit_cycle
    if lc is not None:
        rows += [('limit cycle', 'detected' if lc.detected else 'not detected'),
                 ('  amplitude', _fmt(lc.amplitude, 'rad', '.3g')),
                 ('  frequency', _fmt(lc.frequency, 'Hz', '.4g'))]
    width = max(len(r[0]) for r in rows)
    for name, val in rows:
        print(f'  {name:<{width}}  {val}', file=out)


class _UsageError(Exception):
    """Bad command-line input (one line, exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(message)


def _refuse(option, value, why, allowed):
    return _UsageError(f'{option} = {value:g} refused: {why}, allowed {allowed}')


def check_options(args):
    """Refuse out-of-range options in one line (``--name = value refused: why, allowed``)."""
    if args.ratio is not None:
        r = args.ratio
        if not math.isfinite(r):
            raise _refuse('--ratio', r, 'must be finite', _RATIO_RANGE)
        if not 1.0 <= abs(r) <= 1000.0:
            raise _refuse('--ratio', r, 'is out of range', _RATIO_RANGE)
    f = args.frequency
    if not math.isfinite(f) or f < 0 or f > 10_000:
        raise _refuse('--frequency', f, 'must be 0 (estimate) or an excitation frequency',
                      '0 or (0, 10000] Hz')
    w = args.window_periods
    if not math.isfinite(w) or not 1.0 <= w <= 1000.0:
        raise _refuse('--window-periods', w, 'is not a window width', '[1, 1000] periods')
    st = args.settle_periods
    if not math.isfinite(st) or not 0.0 <= st <= MAX_PERIODS:
        raise _refuse('--settle-periods', st, 'is not a transient length',
                      f'[0, {MAX_PERIODS:g}] periods')
    for opt, path in (('--json', args.json), ('--plots', args.plots)):
        if path:
            _check_writable(opt, Path(path), is_dir=opt == '--plots')


_RATIO_RANGE = '[-1000, -1] or [1, 1000] (gear.ratio i, signed)'


def _check_writable(option, path, is_dir):
    """Refuse an output path that cannot be written, before the (long) read starts.

    Permission bits say nothing to root, so a temporary file is really created (and
    removed) in the target directory; ``--plots`` creates its directory now.
    """
    if path.exists() and path.is_dir() != is_dir:
        what = 'a directory' if path.is_dir() else 'a file'
        raise _UsageError(f'{option} = {path} refused: it is {what}')
    target = path if is_dir else path.parent
    try:
        if is_dir:
            target.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=target):
            pass
    except OSError as exc:
        raise _UsageError(f'{option} = {path} refused: cannot write into {target} '
                          f'({exc.strerror or exc})') from None


def _progress(reader, args):
    """Return a progress wrapper (tqdm on stderr) for a TTY or a long bag, else None."""
    if args.no_progress:
        return None
    tty = sys.stderr.isatty()
    if not tty and reader.message_count < LONG_BAG_MESSAGES:
        return None
    from tqdm import tqdm

    def wrap(it):
        return tqdm(it, total=reader.message_count, unit=' msg', unit_scale=True,
                    desc='reading', file=sys.stderr, leave=False,
                    mininterval=0.5 if tty else 10.0)
    return wrap


def _json_safe(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.generic):
        return _json_safe(v.item())
    return v


def _gear_ratio(args, d, changes_t, t_end):
    """Ratio for a segment ending at ``t_end`` and where it came from."""
    if args.ratio is not None:
        return args.ratio, '--ratio'
    best = None
    for t, c in changes_t:
        if c.name == 'gear.ratio' and c.kind != 'deleted' and usable_ratio(c.value):
            if best is None or t < t_end:
                best = c
    if best is not None:
        return float(best.value), f'/parameter_events: {best.node} gear.ratio'
    if d.analyzer_ratio is not None:
        return d.analyzer_ratio, '/diagnostics: analyzer_node ratio'
    return None, None


def _analyse_segment(d, seg, first, args, ratio):
    """Figures of one segment: a dict row, the LoopResponse (or None) and its lag windows."""
    s_sp = (d.t_sp >= seg.t_start) & (d.t_sp <= seg.t_end)
    s_js = (d.t_js >= seg.t_start) & (d.t_js <= seg.t_end)
    row = {'t_start': seg.t_start, 't_end': seg.t_end, 'cause': seg.cause,
           'changes': [{'node': c.node, 'name': c.name, 'value': c.value, 'kind': c.kind}
                       for c in seg.changes],
           'ratio': ratio, 'samples': [int(s_sp.sum()), int(s_js.sum())]}
    t_sp, sp, t_js = d.t_sp[s_sp], d.sp[s_sp], d.t_js[s_js]
    if t_sp.size < 8 or t_js.size < 8:
        row['skipped'] = (f'too short: {t_sp.size} setpoint and {t_js.size} joint_states '
                          'samples, need at least 8 of each')
        return row, None, []
    waveform, f = classify_setpoint(t_sp, sp, args.frequency)
    row['waveform'] = waveform
    keep_js = np.ones(t_js.size, bool)
    lags = []
    if waveform == 'sine':
        # Leave out the transient: settle periods from the start of the excitation (first
        # segment) or from the change that opened the segment.
        t_from = active_part(t_sp, sp)[0][0] if first else seg.t_start
        t_cut = t_from + args.settle_periods / f
        have = (seg.t_end - t_from) * f
        if (seg.t_end - t_cut) * f < 1.0:
            row['skipped'] = (f'too short: {have:.3g} periods of the {f:.4g} Hz sine '
                              f'({seg.t_end - t_from:.3g} s), need --settle-periods '
                              f'{args.settle_periods:g} + 1 = {args.settle_periods + 1:g}')
            return row, None, []
        keep_sp = t_sp >= t_cut
        keep_js = t_js >= t_cut
        t_sp, sp = t_sp[keep_sp], sp[keep_sp]
        lags = lag_over_time(d, f, ratio, window_periods=args.window_periods,
                             t_start=t_cut, t_end=seg.t_end)
    idx = np.flatnonzero(s_js)[keep_js]
    torque = d.torque_g[idx] if np.all(np.isfinite(d.torque_g[idx])) else None
    result = analyze_loop(t_sp, sp, d.t_js[idx], d.theta_o[idx], theta_m=d.theta_m[idx],
                          torque=torque, ratio=ratio,
                          frequency=f if waveform == 'sine' else None)
    if waveform == 'sine' and result.sine is None:
        row['skipped'] = 'no whole period with both streams after the transient'
    row['analysis'] = result.as_dict()
    return row, result, lags


def _print_segments(rows, out):
    print(f'  {"#":>2} {"start s":>9} {"end s":>9}  {"periods":>7} {"lag deg":>8} '
          f'{"gain dB":>8} {"gear lag":>8}  opened by', file=out)
    for k, r in enumerate(rows, 1):
        s = (r.get('analysis') or {}).get('sine') or {}
        if r.get('skipped'):
            figs = f'{r["skipped"]}'
            print(f'  {k:>2} {r["t_start"]:>9.3f} {r["t_end"]:>9.3f}  {r["cause"]}: {figs}',
                  file=out)
            continue
        if not s:
            print(f'  {k:>2} {r["t_start"]:>9.3f} {r["t_end"]:>9.3f}  '
                  f'{r.get("waveform", "none"):>7} (figures in --json)  {r["cause"]}', file=out)
            continue
        print(f'  {k:>2} {r["t_start"]:>9.3f} {r["t_end"]:>9.3f}  '
              f'{_fmt(s["periods"], "", ".0f"):>7} '
              f'{_fmt(s["phase_lag_deg"], "", ".3f"):>8} '
              f'{_fmt(s["amplitude_ratio_db"], "", ".3f"):>8} '
              f'{_fmt(s["gear_lag_deg"], "", ".3f"):>8}  {r["cause"]}', file=out)


def run(args, out=None):
    """Execute the tool for parsed ``args``; returns the JSON-ready report dict.

    Raises
    ------
    BagError
        Unreadable bag, or a loop record that cannot be analysed as asked (the message
        says what is missing or too short).
    """
    out = sys.stdout if out is None else out
    reader = BagReader(args.bag)
    print(f'bag {reader.path}: {reader.message_count} messages, '
          f'{reader.duration_s:.3f} s', file=out)
    d, decoded = read_loop(reader, args.setpoint_topic, args.state_topic,
                           args.output_joint, args.input_joint,
                           progress=_progress(reader, args))
    width = max([len(n) for n in reader.topics] + [5])
    print(f'  {"topic":<{width}}  {"type":<34} {"count":>8} {"decoded":>8}', file=out)
    for name, t in sorted(reader.topics.items()):
        print(f'  {name:<{width}}  {t.type:<34} {t.count:>8} {decoded.get(name, 0):>8}',
              file=out)
    report = {'bag': str(reader.path), 'message_count': reader.message_count,
              'duration_s': reader.duration_s,
              'topics': {n: {'type': t.type, 'count': t.count, 'decoded': decoded.get(n, 0)}
                         for n, t in reader.topics.items()},
              'undecodable': dict(reader.undecodable),
              'damaged_chunks': list(reader.damaged_chunks)}
    for topic, n in sorted(reader.undecodable.items()):
        print(f'undecodable: {topic}: {n} message{"s" if n != 1 else ""} skipped '
              f'(first: {reader.undecodable_errors[topic]})', file=out)
    for c in reader.damaged_chunks:
        lost = ', '.join(f'{t} {"?" if n is None else n}'
                         for t, n in sorted(c['messages_lost'].items()))
        print(f'damaged chunk at byte {c["offset"]} of {Path(c["file"]).name} skipped '
              f'({c["error"]}); messages lost: {lost or "unknown"}', file=out)
    if d is None:
        have = [t for t in (args.setpoint_topic, args.state_topic) if reader.resolve(t)]
        print(f'no loop topics found: need "{args.setpoint_topic}" and "{args.state_topic}" '
              f'({JOINT_STATE}), the bag has {", ".join(have) or "neither"}; '
              'nothing to analyse', file=out)
        report['analysis'] = None
        return report
    report['skipped_samples'] = dict(d.skipped)
    for why, n in sorted(d.skipped.items()):
        print(f'skipped: {n} {why}', file=out)
    if d.t_sp.size < 8 or d.t_js.size < 8:
        raise BagError(f'loop record too short: {d.t_sp.size} setpoint and {d.t_js.size} '
                       'joint_states samples with the joints, need at least 8 of each')
    lo, hi = max(d.t_sp[0], d.t_js[0]), min(d.t_sp[-1], d.t_js[-1])
    if hi <= lo:
        raise BagError(f'setpoint stamps [{d.t_sp[0]:.3f}, {d.t_sp[-1]:.3f}] s and '
                       f'joint_states stamps [{d.t_js[0]:.3f}, {d.t_js[-1]:.3f}] s do not '
                       'overlap: different clocks (one node on use_sim_time?)')
    nyquist = 0.5 / float(np.median(np.diff(d.t_js)))
    if args.frequency > nyquist:
        raise BagError(f'--frequency = {args.frequency:g} refused: above the Nyquist '
                       f'frequency of {args.state_topic} ({nyquist:.4g} Hz)')
    # Regimes: parameter changes (placed on the stamp axis through joint_states) and gaps.
    changes = parameter_changes(d.parameter_events)
    changes_t = []
    if changes:
        ts = log_to_stamp([c.log_ns for c in changes], d.js_log_ns,
                          (d.js_stamp_ns - d.t0_ns) * 1e-9)
        changes_t = list(zip(ts.tolist(), changes))
    gaps = stamp_gaps(d.t_js)
    segments = split_segments(lo, hi, [(t, c) for t, c in changes_t if c.boundary], gaps)
    rows, results, lags = [], [], []
    for k, seg in enumerate(segments):
        ratio, source = _gear_ratio(args, d, changes_t, seg.t_end)
        row, result, seg_lags = _analyse_segment(d, seg, k == 0, args, ratio)
        row['ratio_source'] = source
        rows.append(row)
        results.append(result)
        lags += seg_lags
    ratio, source = _gear_ratio(args, d, changes_t, hi)
    if source:
        print(f'gear ratio {ratio:g} (from {source})', file=out)
    else:
        print('gear ratio unknown (no gear.ratio in /parameter_events, no analyzer '
              'diagnostics): across-gear lag not computed; give --ratio', file=out)
    report['ratio'] = {'value': ratio, 'source': source}
    report['lag_over_time'] = lags
    report['latency'] = {
        'setpoint_stamp_to_log': latency_stats(d.sp_stamp_ns, d.sp_log_ns).as_dict(),
        'joint_states_stamp_to_log': latency_stats(d.js_stamp_ns, d.js_log_ns).as_dict(),
        'joint_states_period': period_stats(np.sort(d.js_stamp_ns)).as_dict(),
    }
    if len(segments) == 1:
        if rows[0].get('skipped'):
            raise BagError(f'{args.bag}: {rows[0]["skipped"]}')
        result = results[0]
        print(f'loop analysis ({args.setpoint_topic} → {args.output_joint}):', file=out)
        _print_analysis(result, out)
        report['analysis'] = result.as_dict()
    else:
        if all(r.get('skipped') for r in rows):
            raise BagError(f'{args.bag}: no segment can be analysed ({len(rows)} segments '
                           f'between parameter changes and gaps; first: {rows[0]["skipped"]})')
        print(f'loop analysis per segment ({len(rows)} segments between parameter changes '
              f'and gaps; no whole-bag figure, it would mix regimes):', file=out)
        _print_segments(rows, out)
        result = next((r for r in reversed(results) if r is not None), None)
        report['analysis'] = None
    report['segments'] = rows
    if args.plots:
        written = _plots(d, result, lags, ratio, args.plots)
        print(f'plots: {", ".join(str(Path(args.plots) / w) for w in written)}', file=out)
    return report


def build_parser():
    """Return the argument parser of ``analyze_bag``."""
    p = _Parser(prog='analyze_bag', description=__doc__.split('\n')[0])
    p.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or .mcap file')
    p.add_argument('--setpoint-topic', default='setpoint')
    p.add_argument('--state-topic', default='joint_states')
    p.add_argument('--output-joint', default='output_joint')
    p.add_argument('--input-joint', default='input_joint')
    p.add_argument('--ratio', type=float, default=None,
                   help='gear ratio i for θ_m/i (default: gear.ratio recorded in the bag)')
    p.add_argument('--frequency', type=float, default=0.0,
                   help='excitation frequency in Hz (0 = estimate from the setpoint)')
    p.add_argument('--window-periods', type=float, default=DEFAULT_WINDOW_PERIODS,
                   help=f'window of the lag-over-time figure, in periods (default '
                        f'{DEFAULT_WINDOW_PERIODS:g})')
    p.add_argument('--settle-periods', type=float, default=2.0,
                   help='excitation periods skipped as transient at the start and after '
                        'each parameter change (default 2)')
    p.add_argument('--json', metavar='OUT.json', help='write all figures as JSON')
    p.add_argument('--plots', metavar='DIR', help='write PNG plots into DIR')
    p.add_argument('--no-progress', action='store_true',
                   help='no progress bar (shown on a terminal, or for a long bag)')
    return p


def main(argv=None):
    """Entry point of ``analyze_bag``; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        check_options(args)
        report = run(args)
        if args.json:
            Path(args.json).write_text(json.dumps(_json_safe(report), indent=2,
                                                  allow_nan=False))
            print(f'json: {args.json}')
    except (_UsageError, BagError) as exc:
        print(f'analyze_bag: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'analyze_bag: error: {exc.filename or ""}: {exc.strerror or exc}',
              file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
