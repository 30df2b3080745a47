"""Demo: the whole servo loop as real ROS 2 processes for ~10 s, then a summary.

Starts sim_node (the article's nominal gear), controller_node, setpoint_node (a
sine) and, when it is installed, analyzer_node (which records an MCAP bag and
publishes ``analysis/phase_lag``) in an isolated ROS domain, watches the loop with a
probe node, stops everything with SIGINT and prints tracking error, phase lag,
real-time factor and the bag path.  Exits non-zero with a message if the loop
did not come up or a node died.

Run: ``make demo`` or ``python -m swg_actuator.cli.demo [--duration 10]``.
"""

import argparse
import importlib
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np

__all__ = ['main', 'fit_sine', 'phase_lag_deg']

NODES = ('sim_node', 'controller_node', 'setpoint_node')


def fit_sine(t, y, frequency):
    """Least-squares fit y ≈ a·sin ωt + b·cos ωt + c; return (amplitude, phase rad).

    Examples
    --------
    >>> t = np.linspace(0.0, 2.0, 2001)
    >>> amp, ph = fit_sine(t, 0.3 * np.sin(2 * np.pi * t - 0.2), 1.0)
    >>> round(amp, 6), round(ph, 6)
    (0.3, -0.2)
    """
    w = 2.0 * math.pi * frequency
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return math.hypot(a, b), math.atan2(b, a)


def phase_lag_deg(t, reference, response, frequency):
    """Phase lag of ``response`` behind ``reference`` (degrees, positive = lagging)."""
    _, p_ref = fit_sine(t, reference, frequency)
    _, p_out = fit_sine(t, response, frequency)
    return math.degrees((p_ref - p_out + math.pi) % (2.0 * math.pi) - math.pi)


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


def main(argv=None):
    """Run the demo; return the process exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0, help='seconds of loop (10)')
    ap.add_argument('--frequency', type=float, default=1.0, help='sine frequency, Hz (1)')
    ap.add_argument('--amplitude', type=float, default=0.05, help='sine amplitude, rad')
    ap.add_argument('--preset', default='article_nominal', help='config/<preset>.yaml')
    ap.add_argument('--no-analyzer', action='store_true', help='do not start analyzer_node')
    args = ap.parse_args(argv)

    domain = (os.getpid() % 100) + 1
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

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
    names = list(NODES)
    if not args.no_analyzer and _analyzer_available():
        names.append('analyzer_node')
        node_args['analyzer_node'] = ['-p', f'bag_path:={bag}']
    print(f'demo: ROS_DOMAIN_ID={domain}, starting {", ".join(names)}'
          + (f' with {preset.name}' if preset else ' (schema defaults = article nominal)'),
          flush=True)

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    probe = rclpy.create_node('swg_demo_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    states, setpoints, lags, rtf = [], [], [], []

    def stamp(m):
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    loop_subs = [
        probe.create_subscription(JointState, '/joint_states', lambda m: states.append(
            (stamp(m), m.position[1], m.effort[0])), qos),
        probe.create_subscription(JointState, '/setpoint', lambda m: setpoints.append(
            (stamp(m), m.position[0])), qos)]
    probe.create_subscription(Float64, '/analysis/phase_lag', lambda m: lags.append(m.data), 10)

    def on_diag(arr):
        for st in arr.status:
            if st.name == 'sim_node: loop':
                kv = {v.key: v.value for v in st.values}
                rtf.append((float(kv['real_time_factor']), int(kv['overruns'])))
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)

    logs = {n: open(log_dir / f'{bag.name}_{n}.log', 'w') for n in names}
    procs = {n: subprocess.Popen(
        [sys.executable, '-m', f'swg_actuator.nodes.{n}', '--ros-args', *node_args[n]],
        env=env, stdout=logs[n], stderr=subprocess.STDOUT) for n in names}

    def dead():
        return [n for n, p in procs.items() if p.poll() is not None]

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end or dead():
                return False
            ex.spin_once(timeout_sec=0.02)
        return True
    code = 0
    try:
        if not spin_until(lambda: any(s[2] != 0.0 for s in states) and setpoints, 60.0):
            code = _fail('the loop did not close within 60 s (no motor torque or setpoint); '
                         f'dead nodes: {dead() or "none"}; logs in {log_dir}/')
        else:
            print(f'demo: loop closed, running {args.duration:g} s ...', flush=True)
            if 'analyzer_node' in procs:
                # The recorder has it all; on 2 cores a fifth process taking every
                # 1 kHz message costs the loop its margin (overruns, command stalls).
                for sub in loop_subs:
                    probe.destroy_subscription(sub)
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
    return _summary(args, states, setpoints, lags, rtf,
                    bag if 'analyzer_node' in procs else None)


def _from_bag(bag):
    """(states, setpoints) as the probe would have collected them, read from the bag."""
    from swg_actuator.bag.reader import BagReader

    def stamp(m):
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    states, setpoints = [], []
    with BagReader(bag) as reader:
        for m in reader.messages(topics=['/joint_states', '/setpoint']):
            msg = m.message
            if m.topic == '/joint_states':
                states.append((stamp(msg), msg.position[1], msg.effort[0]))
            else:
                setpoints.append((stamp(msg), msg.position[0]))
    return sorted(states), sorted(setpoints)


def _summary(args, states, setpoints, lags, rtf, bag):
    if bag is not None and bag.exists():
        states, setpoints = _from_bag(bag)
    st = np.array(states)
    sp = np.array(setpoints)
    # After start_delay and one period, counted from when both streams exist (the
    # setpoint may start well before sim_node is up).
    start = max(sp[0, 0], st[0, 0]) + 0.5 + 1.0 / args.frequency
    keep = st[:, 0] >= start
    if keep.sum() < 100:
        return _fail('too few joint_states after the start of the sine')
    t, out = st[keep, 0], st[keep, 1]
    ref = np.interp(t, sp[:, 0], sp[:, 1])
    err = ref - out
    lag = phase_lag_deg(t - t[0], ref, out, args.frequency)
    print('demo: results')
    source = 'in the bag' if bag is not None and bag.exists() else 'received'
    print(f'  joint_states {source:<10s} {len(st)} ({len(st) / (st[-1, 0] - st[0, 0]):.0f} /s)')
    print(f'  tracking error          RMS {np.sqrt(np.mean(err ** 2)):.3e} rad, '
          f'max {np.max(np.abs(err)):.3e} rad (sine {args.amplitude:g} rad, '
          f'{args.frequency:g} Hz)')
    print(f'  phase lag (sine fit)    {lag:.2f} deg')
    if lags:
        print(f'  analyzer phase lag      {lags[-1]:.2f} deg (analysis/phase_lag)')
    if rtf:
        print(f'  real-time factor        {rtf[-1][0]:.3f} (overruns {rtf[-1][1]})')
    if bag is not None:
        print(f'  bag                     {bag}' + ('' if bag.exists() else ' (not written!)'))
    if np.max(np.abs(err)) > 2.0 * abs(args.amplitude):
        return _fail('the output did not follow the setpoint')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
