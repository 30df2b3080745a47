"""Demo: the whole servo loop as real ROS 2 processes for ~10 s, then a summary.

First compiles (a first run, ~30 s) or loads the nodes' numba kernels
(:mod:`swg_actuator.jit_warm`), then starts sim_node (the article's nominal gear),
controller_node, setpoint_node (a sine) and, when it is installed, analyzer_node
(which records an MCAP bag and publishes ``analysis/phase_lag``) in the user's
``ROS_DOMAIN_ID`` (else an isolated domain, 1..100 from the pid), watches the loop
with a probe node, stops everything with SIGINT and prints tracking error, phase
lag, real-time factor and the bag path.  Exits non-zero with a message if the nodes
did not come up, the loop did not close or a node died.

Run: ``make demo`` or ``python -m swg_actuator.cli.demo [--duration 10]``.
"""

import argparse
import importlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np

from swg_actuator.analysis.latency import stamp_to_ns
from swg_actuator.analysis.online import DEFAULT_WINDOW_PERIODS
from swg_actuator.model.parameters import preset, PRESETS
from swg_actuator.stamps import text_to_ns

__all__ = ['main']

NODES = ('sim_node', 'controller_node', 'setpoint_node')
#: What the demo's bag holds (analyzer_node's ``topics``): the two streams its figures
#: are fitted from, the nodes' /diagnostics and parameter changes, and the online lag.
#: ``--topics all`` records every loop topic (analyzer_node's default): seven 1 kHz
#: streams.  Measured on 2026-12-23 on a 2-core machine: with all of them the four nodes
#: and the recorder took both cores and the bag of a 30-s run lacked 40–55 % of its
#: joint_states (every one counted in its metadata); with these, none in 30.8 s.
DEMO_TOPICS = ('joint_states', 'setpoint', '/diagnostics', '/parameter_events',
               'analysis/phase_lag')
#: Topics the summary reads back from the bag.
NEEDED_TOPICS = ('joint_states', 'setpoint')


def _check_topics(ap, topics):
    """Refuse (argparse error, exit 2) names rclpy does not take, or a list without the loop."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    for t in topics:
        try:
            validate_topic_name(t)
        except InvalidTopicNameException as exc:
            why = str(exc).splitlines()[0].replace('Invalid topic name: ', '').rstrip(':')
            ap.error(f'--topics {t!r} refused: not a ROS topic name ({why})')
    # the nodes run in the root namespace: '/joint_states' is 'joint_states'
    if not set(NEEDED_TOPICS) <= {t.lstrip('/') for t in topics}:
        ap.error(f'--topics {" ".join(topics)} refused: the figures are fitted from '
                 f'{" and ".join(NEEDED_TOPICS)}, which must be among them (or "all")')


def _analyzer_available():
    try:
        importlib.import_module('swg_actuator.nodes.analyzer_node')
    except Exception:   # noqa: BLE001 - any import failure means: run without it
        return False
    return True


def _preset_file(name):
    here = Path(__file__).resolve().parents[2] / 'config' / f'{name}.yaml'
    if here.is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory('swg_actuator')) / 'config' / f'{name}.yaml'
        return share if share.is_file() else None
    except Exception:   # noqa: BLE001 - no ament index outside a ROS install
        return None


def _fail(message):
    print(f'demo: FAILED: {message}', file=sys.stderr, flush=True)
    return 1


#: Seconds for the nodes to come up (their first joint_states and setpoint), waited for
#: as an event.  With the kernels warm (main() warms them first) the loop closed 5.2 s
#: after the start, 8.1 s with two busy processes beside it (measured on 2026-12-22 on
#: a 2-core machine); a cold cache had the nodes compile for ~30 s each, side by side.
STARTUP_TIMEOUT_S = 120.0
#: Seconds from the nodes being up to the first motor torque (the controller's answer).
LOOP_TIMEOUT_S = 30.0
#: Seconds between the lines saying what the demo still waits for.
STARTUP_REPORT_S = 10.0

#: Largest ROS_DOMAIN_ID Fast DDS can map to UDP ports (the ROS 2 documentation's limit).
MAX_DOMAIN_ID = 232


def demo_domain(environ, pid: int) -> int:
    """Return the ROS domain of the demo: the user's ``ROS_DOMAIN_ID`` if set, else 1..100.

    Without a user's domain the demo isolates itself in ``pid % 100 + 1`` (so it does not
    disturb, or see, other nodes on the machine).

    Raises
    ------
    ValueError
        ``ROS_DOMAIN_ID`` set but not an integer in [0, 232].

    Examples
    --------
    >>> demo_domain({'ROS_DOMAIN_ID': '42'}, 7), demo_domain({}, 7)
    (42, 8)
    """
    text = environ.get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return pid % 100 + 1
    try:
        domain = int(text)
    except ValueError:
        domain = -1
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise ValueError(f'ROS_DOMAIN_ID = {text!r} refused: must be an integer, allowed '
                         f'[0, {MAX_DOMAIN_ID}]')
    return domain


def main(argv=None):
    """Run the demo; return the process exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0, help='seconds of loop (10)')
    ap.add_argument('--frequency', type=float, default=1.0, help='sine frequency, Hz (1)')
    ap.add_argument('--amplitude', type=float, default=0.05, help='sine amplitude, rad')
    ap.add_argument('--preset', default='article_nominal', choices=sorted(PRESETS),
                    help='gear preset, config/<preset>.yaml (article_nominal)')
    ap.add_argument('--no-analyzer', action='store_true', help='do not start analyzer_node')
    ap.add_argument('--topics', nargs='+', default=list(DEMO_TOPICS), metavar='TOPIC',
                    help='topics the bag records, or "all" for every loop topic '
                         f'(default: {" ".join(DEMO_TOPICS)})')
    args = ap.parse_args(argv)
    if args.topics != ['all']:
        _check_topics(ap, args.topics)

    try:
        domain = demo_domain(os.environ, os.getpid())
    except ValueError as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return 2
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    env = dict(os.environ, PYTHONUNBUFFERED='1')
    log_dir = Path('swg_bags')
    log_dir.mkdir(exist_ok=True)
    bag = log_dir / time.strftime('demo_%Y%m%d_%H%M%S')
    preset = _preset_file(args.preset)
    sim_args = ['--params-file', str(preset)] if preset else []
    node_args = {
        'sim_node': sim_args,
        'controller_node': [],
        'setpoint_node': ['-p', 'waveform:=sine', '-p', f'amplitude:={args.amplitude}',
                          '-p', f'frequency:={args.frequency}', '-p', 'start_delay:=0.5'],
    }
    # The nodes' kernels first, here: from a cold cache (a first run) they compile for
    # ~30 s of one core, which the nodes would otherwise pay side by side, silently.
    from swg_actuator.jit_warm import COMPILE_NOTICE_S, progress_printer, warm
    taken = warm(progress_printer('demo: kernels of the'), only=('gear', 'controller'))
    if sum(s for _, s in taken) > COMPILE_NOTICE_S:
        print('demo: kernels compiled and cached; later runs load them in about a second',
              flush=True)
    names = list(NODES)
    if not args.no_analyzer and _analyzer_available():
        names.append('analyzer_node')
        node_args['analyzer_node'] = ['-p', f'bag_path:={bag}'] + (
            [] if args.topics == ['all'] else ['-p', f'topics:=[{",".join(args.topics)}]'])
    print(f'demo: ROS_DOMAIN_ID={domain}, starting {", ".join(names)}'
          + (f' with {preset.name}' if preset else ' (schema defaults = article nominal)'),
          flush=True)

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    probe = rclpy.create_node('swg_demo_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    states, setpoints, windows, rtf = [], [], [], []
    recorded = [0]      # joint_states in the bag, from the recorder's diagnostics
    # What the nodes say in /diagnostics (2 Hz): the demo watches the loop there, not
    # on its 1 kHz topics (a fifth process taking every message costs the loop its
    # margin on 2 cores, and a probe that falls behind would see the loop late).
    seen = {'joint_states (sim_node)': False, 'setpoint (setpoint_node)': False,
            'motor torque (controller_node)': False}
    if 'analyzer_node' not in names:        # no bag: the summary needs the streams
        def stamp(m):
            return stamp_to_ns(m.header.stamp)
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        probe.create_subscription(JointState, '/joint_states', lambda m: states.append(
            (stamp(m), m.position[0], m.position[1], m.effort[0])), qos)
        probe.create_subscription(JointState, '/setpoint', lambda m: setpoints.append(
            (stamp(m), m.position[0])), qos)

    def on_diag(arr):
        for st in arr.status:
            kv = {v.key: v.value for v in st.values}
            if st.name == 'sim_node: loop':
                rtf.append((float(kv['real_time_factor']), int(kv['overruns'])))
                seen['joint_states (sim_node)'] |= int(kv['published_joint_states']) > 0
            elif st.name == 'setpoint_node: setpoint':
                seen['setpoint (setpoint_node)'] |= int(kv['published']) > 0
            elif st.name == 'sim_node: command':
                seen['motor torque (controller_node)'] |= (
                    st.message == 'commands arriving'
                    and float(kv.get('motor_command_Nm', 0.0)) != 0.0)
            elif st.name == 'analyzer_node: recorder':
                recorded[0] = int(kv.get('recorded /joint_states', 0))
            elif st.name == 'analyzer_node: analysis' and 'window_end_stamp' in kv:
                # the figure analysis/phase_lag carried, with the window it came from
                windows.append((float(kv['phase_lag_deg']), text_to_ns(kv['window_start_stamp']),
                                text_to_ns(kv['window_end_stamp']), float(kv['frequency_hz']),
                                (int(kv.get('reference_samples', -1)),
                                 int(kv.get('output_samples', -1)))))
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)

    logs = {n: open(log_dir / f'{bag.name}_{n}.log', 'w') for n in names}
    procs = {n: subprocess.Popen(
        [sys.executable, '-m', f'swg_actuator.nodes.{n}', '--ros-args', *node_args[n]],
        env=env, stdout=logs[n], stderr=subprocess.STDOUT) for n in names}

    started = time.monotonic()

    def dead():
        return [n for n, p in procs.items() if p.poll() is not None]

    def spin_until(pred, timeout, waiting=None):
        start = time.monotonic()
        said = start
        while not pred():
            now = time.monotonic()
            if now > start + timeout or dead():
                return False
            if waiting is not None and now - said > STARTUP_REPORT_S:
                said = now
                print(f'demo: {now - start:.0f} s, still waiting for {waiting()}', flush=True)
            ex.spin_once(timeout_sec=0.02)
        return True

    def missing():
        return ' and '.join(what for what, got in seen.items() if not got)

    def up():
        return all(got for what, got in seen.items() if not what.startswith('motor'))
    code = 0
    try:
        if not spin_until(up, STARTUP_TIMEOUT_S, missing):
            code = _fail(f'the nodes did not start within {STARTUP_TIMEOUT_S:g} s (no '
                         f'{missing()}); dead nodes: {dead() or "none"}; logs in {log_dir}/')
        elif not spin_until(lambda: all(seen.values()), LOOP_TIMEOUT_S, missing):
            code = _fail(f'the loop did not close within {LOOP_TIMEOUT_S:g} s of the nodes '
                         'starting (no motor torque); '
                         f'dead nodes: {dead() or "none"}; logs in {log_dir}/')
        else:
            print(f'demo: loop closed {time.monotonic() - started:.1f} s after the start, '
                  f'running {args.duration:g} s ...', flush=True)
            if 'analyzer_node' in procs:
                # The run counts from when the bag has the loop too: on a busy machine
                # the recorder's readers were seen to match 7 s after the probe's.
                spin_until(lambda: recorded[0] > 0, LOOP_TIMEOUT_S,
                           lambda: 'joint_states in the bag (analyzer_node)')
            t_end = time.monotonic() + args.duration
            spin_until(lambda: time.monotonic() > t_end, args.duration + 5)
            if dead():
                code = _fail(f'{", ".join(dead())} died during the run; logs in {log_dir}/')
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for n, p in procs.items():
            try:
                p.wait(15.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                print(f'demo: {n} had to be killed', file=sys.stderr)
            logs[n].close()
        ex.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
    if code:
        return code
    return _summary(args, states, setpoints, windows, rtf,
                    bag if 'analyzer_node' in procs else None)


def _records(states, setpoints, bag):
    """Return (t0_ns, sp_ns, sp, js_ns, θ_m, θ_o) by stamp (ns, rad): bag if any, else probe."""
    if bag is not None and bag.exists():
        from swg_actuator.bag.reader import BagReader
        from swg_actuator.bag.loop_record import load_loop
        with BagReader(bag) as reader:
            d, _ = load_loop(reader, '/setpoint', '/joint_states')
        if d is None:
            return None
        return (d.t0_ns, np.sort(d.sp_stamp_ns), d.sp, np.sort(d.js_stamp_ns), d.theta_m,
                d.theta_o)
    if len(states) < 2 or len(setpoints) < 2:
        return None
    st, sp = sorted(states), sorted(setpoints)
    st_ns = np.array([s[0] for s in st], dtype=np.int64)
    sp_ns = np.array([s[0] for s in sp], dtype=np.int64)
    return (int(min(st_ns[0], sp_ns[0])), sp_ns, np.array([s[1] for s in sp]), st_ns,
            np.array([s[1] for s in st]), np.array([s[2] for s in st]))


def _analyzer_window(window, rec):
    """Fit the bag over the analyzer's last window.

    Returns (lag deg, start s, end s, the bag's fit or None, the analyzer's sample
    counts).  Start and end count from the first joint_states (as the record's length
    does).
    """
    from swg_actuator.analysis.loop import sine_figures, window_cut
    lag, lo, hi, f, counts = window
    _, sp_ns, sp, js_ns, _, theta_o = rec
    sp_in, js_in = window_cut(sp_ns, js_ns, lo, hi, f)
    same = sine_figures((sp_ns[sp_in] - lo) * 1e-9, sp[sp_in], (js_ns[js_in] - lo) * 1e-9,
                        theta_o[js_in], f)
    return lag, (lo - js_ns[0]) * 1e-9, (hi - js_ns[0]) * 1e-9, same, counts


def _samples_note(fit, counts):
    """Say whether the bag's window holds the samples the analyzer fitted.

    A reliable reader gets a lost sample again later: the recorder writes it, but an
    online analysis that ran before it came did without it, so the two fits differ.
    """
    if fit is None or min(counts) < 0:
        return ''
    if (fit.reference_samples, fit.output_samples) == counts:
        return f' (same {counts[0]} setpoint, {counts[1]} joint_states samples)'
    return (f' (the bag holds {fit.reference_samples} setpoint, {fit.output_samples} '
            f'joint_states samples there; the analyzer had {counts[0]}, {counts[1]})')


def _summary(args, states, setpoints, windows, rtf, bag):
    """Print the loop's figures with the analysis core (as ``analyze_bag`` does)."""
    from swg_actuator.analysis.loop import sine_figures
    rec = _records(states, setpoints, bag)
    if rec is None:
        return _fail('no setpoint/joint_states record to analyse')
    t0_ns, sp_ns, sp, js_ns, theta_m, theta_o = rec
    t_sp, t_js = (sp_ns - t0_ns) * 1e-9, (js_ns - t0_ns) * 1e-9
    # Settled part: from when both streams exist (the setpoint may start well before
    # sim_node is up), after the sine's start_delay and two periods of excitation.
    start = max(t_sp[0], t_js[0]) + 0.5 + 2.0 / args.frequency
    # The figures stop where the first stream stops: a recorder that fell behind may
    # hold one topic's last seconds and not the other's (seen on a busy machine).
    end = min(t_sp[-1], t_js[-1])
    keep = (t_js >= start) & (t_js <= end)
    if keep.sum() < 100:
        return _fail('too few joint_states after the start of the sine; run longer '
                     f'(--duration, now {args.duration:g} s)')
    ratio = preset(args.preset)['gear.ratio']
    whole = sine_figures(t_sp[t_sp >= start], sp[t_sp >= start], t_js[keep], theta_o[keep],
                         args.frequency, theta_m=theta_m[keep], ratio=ratio)
    # The bag's last periods, as many as the online analyzer's window holds.
    last = end - DEFAULT_WINDOW_PERIODS / args.frequency
    tail = sine_figures(t_sp[t_sp >= last], sp[t_sp >= last], t_js[t_js >= last],
                        theta_o[t_js >= last], args.frequency)
    err = np.interp(t_js[keep], t_sp, sp) - theta_o[keep]
    print('demo: results')
    source = 'in the bag' if bag is not None and bag.exists() else 'received'
    period = np.diff(t_js)
    gaps = int(np.count_nonzero(period > 2.0 * np.median(period)))
    print(f'  joint_states {source:<10s} {t_js.size} at {1.0 / np.median(period):.0f} Hz, '
          f'{gaps} gap{"s" if gaps != 1 else ""} over {np.ptp(t_js):.1f} s')
    short = t_js[-1] - t_sp[-1]
    if abs(short) > 0.1:
        first, other = ['setpoint', 'joint_states'][::1 if short > 0 else -1]
        print(f'  note                    {first} ends {abs(short):.1f} s before {other} '
              f'{source}; the figures stop there')
    print(f'  tracking error          RMS {np.sqrt(np.mean(err ** 2)):.3e} rad, '
          f'max {np.max(np.abs(err)):.3e} rad (sine {args.amplitude:g} rad, '
          f'{args.frequency:g} Hz)')
    if whole is not None:
        print(f'  phase lag (settled)     {whole.phase_lag_deg:.2f} deg over '
              f'{whole.periods:.0f} periods, gain {whole.amplitude_ratio_db:+.2f} dB, '
              f'across the gear {whole.gear_lag_deg:.3f} deg')
    if tail is not None:
        print(f'  phase lag (last {DEFAULT_WINDOW_PERIODS:g} per.) {tail.phase_lag_deg:.2f} deg')
    if windows:
        # The analyzer's last figure, and the bag fitted over that same window: on a busy
        # machine the recorder trails by seconds and its window ends well before the bag.
        lag, start_s, end_s, same, counts = _analyzer_window(windows[-1], rec)
        print(f'  analyzer phase lag      {lag:.2f} deg over {start_s:.2f}-{end_s:.2f} s '
              '(its last window; analysis/phase_lag)')
        if same is not None:
            print(f'  the bag, that window    {same.phase_lag_deg:.2f} deg'
                  + _samples_note(same, counts))
    if rtf:
        print(f'  real-time factor        {rtf[-1][0]:.3f} (overruns {rtf[-1][1]})')
    if bag is not None:
        print(f'  bag                     {bag}' + ('' if bag.exists() else ' (not written!)'))
    if np.max(np.abs(err)) > 2.0 * abs(args.amplitude):
        return _fail('the output did not follow the setpoint')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
