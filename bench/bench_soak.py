"""Soak of the live loop while a recording analyzer is killed and restarted every 30 s.

Starts sim_node (1 kHz), controller_node, setpoint_node and a recording analyzer_node as
real processes in an isolated domain (as bench/bench_loop.py does), runs for
``--duration`` s (default 600; ``--duration 3600`` for the 1-hour soak) and every
``--kill-every`` s SIGKILLs the analyzer and starts a new one on a new bag.  Reports:

* memory slope per node (MiB/h, least-squares fit of RSS samples from /proc, taken
  every 5 s; the analyzer's over its segments, each fitted on its own);
* recorder loss per bag: joint_states stamps in the bag (after ``recover``) against the
  span of stamps it covers (the sim publishes on a 1 ms grid), the recorder's own
  ``missing_in_gaps`` count from metadata.yaml (custom_data, present once the bag
  closes; a killed analyzer leaves the provisional one) against the gaps found in the bag;
* the sim's worst stall: the largest gap between consecutive joint_states receive
  times seen by an independent probe.

Run: ``.venv/bin/python bench/bench_soak.py --duration 60``
"""

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swg_actuator.bag.reader import BagReader  # noqa: E402
from swg_actuator.bag.recording import header_stamp_ns  # noqa: E402
from swg_actuator.bag.recover import main as recover  # noqa: E402

__all__ = ['main']

_PAGE = os.sysconf('SC_PAGE_SIZE')


def _rss_mib(pid):
    try:
        with open(f'/proc/{pid}/statm') as f:
            return int(f.read().split()[1]) * _PAGE / 2**20
    except OSError:
        return float('nan')


def _start(module, args, env):
    cmd = [sys.executable, '-m', f'swg_actuator.nodes.{module}', '--ros-args',
           '--log-level', 'warn', *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


def _slope_mib_per_h(samples):
    if len(samples) < 3:
        return float('nan')
    t, m = np.array(samples).T
    return float(np.polyfit(t, m, 1)[0] * 3600.0)


def _bag_loss(bag):
    """Return stamps in the bag, the span they cover (1 ms grid), gaps, recorder's count."""
    mcap = next(bag.glob('*.mcap'), None)
    if mcap is None:
        return None
    try:
        r = BagReader(bag)
    except Exception:  # noqa: BLE001 - killed: no footer; salvage it
        with open(os.devnull, 'w') as null:
            old, sys.stdout = sys.stdout, null
            try:
                recover([str(bag)])
            finally:
                sys.stdout = old
        r = BagReader(bag)
    stamps = []
    for m in r.messages(['/joint_states'], decode=False):
        stamps.append(header_stamp_ns(m.data))
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    custom = meta.get('custom_data') or {}
    if not stamps:
        return {'bag': bag.name, 'states': 0}
    st = np.unique(np.array(stamps, dtype=np.int64))
    d = np.diff(st)
    missing_in_bag = int(np.sum(np.maximum(np.round(d / 1e6) - 1, 0)))
    return {'bag': bag.name, 'states': int(len(stamps)), 'unique': int(len(st)),
            'span_states': int(round((st[-1] - st[0]) / 1e6)) + 1,
            'missing_in_bag': missing_in_bag,
            'recorder_missing': custom.get('recorder./joint_states.missing_in_gaps'),
            'recorder_closed': bool(custom)}


def run(duration=600.0, kill_every=30.0, out_dir=None):
    """Run the soak and return the figures as a dict."""
    domain = (os.getpid() % 100) + 1
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(ROOT))
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = Path(out_dir or tempfile.mkdtemp(prefix='swg_soak_'))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('soak_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    recv = []
    node.create_subscription(JointState, '/joint_states', lambda m: recv.append(
        time.monotonic_ns()), QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE))
    procs = {'sim_node': _start('sim_node', ['-p', 'rate:=1000.0'], env),
             'controller_node': _start('controller_node', [], env),
             'setpoint_node': _start('setpoint_node', ['-p', 'amplitude:=0.05'], env)}
    rss = {n: [] for n in procs}
    rss['analyzer_node'] = []
    bags, analyzer, segment = [], None, []
    t0 = time.monotonic()
    try:
        end = t0 + 60.0
        while not recv and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        recv.clear()
        t_start = time.monotonic()
        next_kill = next_rss = t_start
        while time.monotonic() < t_start + duration:
            now = time.monotonic()
            if now >= next_kill:
                if analyzer is not None:
                    analyzer.send_signal(signal.SIGKILL)
                    analyzer.wait()
                    rss['analyzer_node'].append(segment)
                bag = out / f'bag_{len(bags):03d}'
                bags.append(bag)
                analyzer = _start('analyzer_node', ['-p', f'bag_path:={bag}'], env)
                segment = []
                next_kill = now + kill_every
            if now >= next_rss:
                for n, p in procs.items():
                    rss[n].append((now - t_start, _rss_mib(p.pid)))
                segment.append((now - t_start, _rss_mib(analyzer.pid)))
                next_rss = now + 5.0
            ex.spin_once(timeout_sec=0.01)
        published = len(recv)
    finally:
        if analyzer is not None:
            analyzer.send_signal(signal.SIGINT)       # the last bag closes completely
            try:
                analyzer.wait(20.0)
            except subprocess.TimeoutExpired:
                analyzer.kill()
            rss['analyzer_node'].append(segment)
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(10.0)
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    gaps = np.diff(np.array(recv, dtype=np.int64)) * 1e-6 if len(recv) > 1 else np.zeros(1)
    slopes = {n: _slope_mib_per_h(s) for n, s in rss.items() if n != 'analyzer_node'}
    seg = [_slope_mib_per_h(s) for s in rss['analyzer_node'] if len(s) >= 3]
    slopes['analyzer_node'] = float(np.median(seg)) if seg else float('nan')
    return {'duration_s': duration, 'kill_every_s': kill_every,
            'probe_states': published, 'sim_worst_stall_ms': float(gaps.max()),
            'sim_stalls_over_5ms': int(np.sum(gaps > 5.0)),
            'memory_slope_mib_per_h': slopes,
            'rss_last_mib': {n: (s[-1][-1][1] if n == 'analyzer_node' and s and s[-1]
                                 else (s[-1][1] if s and n != 'analyzer_node' else None))
                             for n, s in rss.items()},
            'bags': [b for b in (_bag_loss(b) for b in bags) if b is not None],
            'out_dir': str(out)}


def main(argv=None):
    """Parse arguments, run the soak, print (and with --json write) the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=600.0, help='soak length (s)')
    ap.add_argument('--kill-every', type=float, default=30.0,
                    help='SIGKILL and restart the analyzer every this many s')
    ap.add_argument('--out', default=None, help='directory for the bags')
    ap.add_argument('--json', default=None, help='write the figures here')
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.kill_every > 0):
        print(f'bench_soak: --duration = {args.duration} / --kill-every = {args.kill_every} '
              f'refused: both must be > 0 s', file=sys.stderr)
        return 2
    res = run(args.duration, args.kill_every, args.out)
    print(json.dumps(res, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
