"""``analyze_bag``: offline servo-loop analysis of a recorded rosbag2 MCAP bag.

Reads the bag without ROS, lists its topics, decodes every message, and when the loop
topics are present prints the figures (sine: phase lag, gain, across-gear lag, THD,
flattening; step: rise, overshoot, settling, error; limit cycle), writes JSON and PNG
plots. Exit status: 0 done (also when the bag has no loop topics — it says so), 2 bad
input (missing/empty/truncated/non-MCAP bag, bad option, unwritable output).
"""

import argparse
import json
from pathlib import Path
import sys

import numpy as np

from ..analysis.latency import latency_stats, period_stats
from ..analysis.loop import _active, analyze_loop, classify_setpoint, sine_figures
from ..analysis.online import DEFAULT_WINDOW_PERIODS
from ..bag.reader import BagError, BagReader

__all__ = ['main', 'load_loop', 'LoopData', 'lag_over_time', 'run']


class LoopData:
    """Arrays extracted from the setpoint and joint_states topics of a bag.

    Attributes
    ----------
    t0_ns : int
        Common time origin (first stamp, ns); all ``t_*`` are seconds after it.
    t_sp, sp : ndarray
        Setpoint stamps (s) and θ_ref (rad).
    t_js, theta_m, theta_o, torque_m, torque_g : ndarray
        joint_states stamps (s), θ_m, θ_o (rad), T_m (Nm motor side), T_g (Nm output).
    sp_log_ns, sp_stamp_ns, js_log_ns, js_stamp_ns : ndarray of int
        MCAP log times and header stamps (ns) for latency figures.
    """


def _index(names, joint, fallback):
    try:
        return list(names).index(joint)
    except ValueError:
        return fallback


def load_loop(reader, setpoint_topic, state_topic, output_joint='output_joint',
              input_joint='input_joint'):
    """Extract :class:`LoopData` from a bag, plus the per-topic decoded counts.

    Every message of every topic is decoded (so a damaged message anywhere is reported),
    but only the two loop topics are kept.

    Returns
    -------
    tuple of (LoopData or None, dict)
        None when either loop topic is absent.
    """
    sp_name = reader.resolve(setpoint_topic)
    js_name = reader.resolve(state_topic)
    sp, js = [], []
    decoded = {name: 0 for name in reader.topics}
    for m in reader.messages():
        decoded[m.topic] += 1
        if m.topic == sp_name:
            msg = m.message
            i = _index(msg.name, output_joint, 0)
            if len(msg.position) > i:
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                sp.append((stamp, m.log_time_ns, msg.position[i]))
        elif m.topic == js_name:
            msg = m.message
            io = _index(msg.name, output_joint, 1)
            ii = _index(msg.name, input_joint, 0)
            if len(msg.position) > max(io, ii):
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                eff = msg.effort if len(msg.effort) > max(io, ii) else (np.nan, np.nan)
                js.append((stamp, m.log_time_ns, msg.position[ii], msg.position[io],
                           eff[ii] if len(eff) > ii else np.nan,
                           eff[io] if len(eff) > io else np.nan))
    if sp_name is None or js_name is None or len(sp) < 2 or len(js) < 2:
        return None, decoded
    sp_a = np.array(sp, dtype=object)
    js_a = np.array(js, dtype=object)
    d = LoopData()
    d.sp_stamp_ns = sp_a[:, 0].astype(np.int64)
    d.sp_log_ns = sp_a[:, 1].astype(np.int64)
    d.js_stamp_ns = js_a[:, 0].astype(np.int64)
    d.js_log_ns = js_a[:, 1].astype(np.int64)
    d.t0_ns = int(min(d.sp_stamp_ns.min(), d.js_stamp_ns.min()))
    o_sp = np.argsort(d.sp_stamp_ns, kind='stable')
    o_js = np.argsort(d.js_stamp_ns, kind='stable')
    d.t_sp = (d.sp_stamp_ns[o_sp] - d.t0_ns) * 1e-9
    d.sp = sp_a[o_sp, 2].astype(float)
    d.t_js = (d.js_stamp_ns[o_js] - d.t0_ns) * 1e-9
    d.theta_m = js_a[o_js, 2].astype(float)
    d.theta_o = js_a[o_js, 3].astype(float)
    d.torque_m = js_a[o_js, 4].astype(float)
    d.torque_g = js_a[o_js, 5].astype(float)
    return d, decoded


def lag_over_time(d, frequency, ratio, window_periods=DEFAULT_WINDOW_PERIODS,
                  step_periods=1.0):
    """Phase lags over sliding windows (the online analyzer's figure, offline).

    Returns
    -------
    list of dict
        ``{'t': window end (s), 'phase_lag_deg', 'gear_lag_deg', 'amplitude_ratio_db'}``.
    """
    out = []
    width = window_periods / frequency
    step = step_periods / frequency
    t_end = d.t_sp[0] + width
    while t_end <= min(d.t_sp[-1], d.t_js[-1]) + 1e-9:
        s_sp = (d.t_sp >= t_end - width * 1.05) & (d.t_sp <= t_end)
        s_js = (d.t_js >= t_end - width * 1.05) & (d.t_js <= t_end)
        r = sine_figures(d.t_sp[s_sp], d.sp[s_sp], d.t_js[s_js], d.theta_o[s_js], frequency,
                         theta_m=d.theta_m[s_js], ratio=ratio)
        if r is not None:
            out.append({'t': float(t_end), 'phase_lag_deg': r.phase_lag_deg,
                        'gear_lag_deg': r.gear_lag_deg,
                        'amplitude_ratio_db': r.amplitude_ratio_db})
        t_end += step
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
        ax.plot(t, [x['gear_lag_deg'] for x in lags], 's-', label='across gear θ_m/i → θ_o')
        ax.set_xlabel('window end (s)')
        ax.set_ylabel('phase lag (deg)')
        ax.legend()
        fig.tight_layout()
        fig.savefig(out_dir / 'phase_lag.png', dpi=110)
        plt.close(fig)
        written.append('phase_lag.png')
    if np.any(np.isfinite(d.torque_g)):
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        ax.plot((d.theta_m / ratio - d.theta_o) * 1e3, d.torque_g, lw=0.6)
        ax.set_xlabel('θ_m/i − θ_o (mrad)')
        ax.set_ylabel('transmitted torque T_g (Nm)')
        ax.set_title('torque–deflection loop')
        fig.tight_layout()
        fig.savefig(out_dir / 'torque_deflection.png', dpi=110)
        plt.close(fig)
        written.append('torque_deflection.png')
    if result.steps:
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


def run(args, out=None):
    """Execute the tool for parsed ``args``; returns the JSON-ready report dict."""
    out = sys.stdout if out is None else out
    reader = BagReader(args.bag)
    print(f'bag {reader.path}: {reader.message_count} messages, '
          f'{reader.duration_s:.3f} s', file=out)
    d, decoded = load_loop(reader, args.setpoint_topic, args.state_topic,
                           args.output_joint, args.input_joint)
    width = max([len(n) for n in reader.topics] + [5])
    print(f'  {"topic":<{width}}  {"type":<34} {"count":>8} {"decoded":>8}', file=out)
    for name, t in sorted(reader.topics.items()):
        print(f'  {name:<{width}}  {t.type:<34} {t.count:>8} {decoded.get(name, 0):>8}',
              file=out)
    report = {'bag': str(reader.path), 'message_count': reader.message_count,
              'duration_s': reader.duration_s,
              'topics': {n: {'type': t.type, 'count': t.count, 'decoded': decoded.get(n, 0)}
                         for n, t in reader.topics.items()}}
    if d is None:
        print(f'no loop topics found: need "{args.setpoint_topic}" and "{args.state_topic}" '
              f'(sensor_msgs/JointState); nothing to analyse', file=out)
        report['analysis'] = None
        return report
    waveform, f = classify_setpoint(d.t_sp, d.sp, args.frequency)
    t_sp, sp, t_js = d.t_sp, d.sp, d.t_js
    sel_js = np.ones(t_js.size, bool)
    lags = []
    if waveform == 'sine':
        # leave out the loop's start-up transient: the first settle periods of excitation
        ta, _ = _active(t_sp, sp)
        t_cut = ta[0] + args.settle_periods / f
        s_sp = t_sp >= t_cut
        sel_js = t_js >= t_cut
        t_sp, sp = t_sp[s_sp], sp[s_sp]
        lags = lag_over_time(d, f, args.ratio, window_periods=args.window_periods)
    torque = d.torque_g[sel_js] if np.all(np.isfinite(d.torque_g)) else None
    result = analyze_loop(t_sp, sp, t_js[sel_js], d.theta_o[sel_js],
                          theta_m=d.theta_m[sel_js], torque=torque, ratio=args.ratio,
                          frequency=f if waveform == 'sine' else None)
    print(f'loop analysis ({args.setpoint_topic} → {args.output_joint}, ratio {args.ratio:g}):',
          file=out)
    _print_analysis(result, out)
    report['analysis'] = result.as_dict()
    report['lag_over_time'] = lags
    report['latency'] = {
        'setpoint_stamp_to_log': latency_stats(d.sp_stamp_ns, d.sp_log_ns).as_dict(),
        'joint_states_stamp_to_log': latency_stats(d.js_stamp_ns, d.js_log_ns).as_dict(),
        'joint_states_period': period_stats(np.sort(d.js_stamp_ns)).as_dict(),
    }
    if args.plots:
        written = _plots(d, result, lags, args.ratio, args.plots)
        print(f'plots: {", ".join(str(Path(args.plots) / w) for w in written)}', file=out)
    return report


def build_parser():
    """Return the argument parser of ``analyze_bag``."""
    p = argparse.ArgumentParser(prog='analyze_bag', description=__doc__.split('\n')[0])
    p.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or .mcap file')
    p.add_argument('--setpoint-topic', default='setpoint')
    p.add_argument('--state-topic', default='joint_states')
    p.add_argument('--output-joint', default='output_joint')
    p.add_argument('--input-joint', default='input_joint')
    p.add_argument('--ratio', type=float, default=80.0,
                   help='gear ratio i for θ_m/i (default 80)')
    p.add_argument('--frequency', type=float, default=0.0,
                   help='excitation frequency in Hz (0 = estimate from the setpoint)')
    p.add_argument('--window-periods', type=float, default=DEFAULT_WINDOW_PERIODS,
                   help='window of the lag-over-time figure, in periods (default 5)')
    p.add_argument('--settle-periods', type=float, default=2.0,
                   help='excitation periods skipped at the start as transient (default 2)')
    p.add_argument('--json', metavar='OUT.json', help='write all figures as JSON')
    p.add_argument('--plots', metavar='DIR', help='write PNG plots into DIR')
    return p


def main(argv=None):
    """Entry point of ``analyze_bag``; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.ratio == 0:
        print('analyze_bag: error: --ratio must not be 0', file=sys.stderr)
        return 2
    try:
        report = run(args)
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2, allow_nan=False))
            print(f'json: {args.json}')
    except BagError as exc:
        print(f'analyze_bag: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'analyze_bag: error: {exc.filename or ""}: {exc.strerror or exc}',
              file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
