"""A dead reader's removal and sim_node's write period, with its event thread's priorities.

A reliable reader SIGKILLed stays matched to sim_node's writers until its lease runs
out (about 20 s); then Fast DDS's event thread drops it from each writer, holding the
writer's lock, which the loop's next write also takes.  sim_node gives that thread
SCHED_FIFO one below its loop's (``swg_actuator/nodes/loop_thread.py``,
``middleware_priority``); this bench measures what that changes, side by side in one
run on one machine state.

Starts sim_node, controller_node and setpoint_node (1 kHz) and ``--hogs`` busy
processes (a loaded machine: the inversion needs a preempted thread) in an isolated
domain.  Each cycle starts ``--readers`` reliable joint_states readers (processes
with the nodes' Fast DDS profile), SIGKILLs them together once matched, and waits
until the probe's graph no longer holds them.  Cycles take these settings of
sim_node's event thread in turn:

* ``shipped``: as sim_node set it (SCHED_FIFO one below ``thread_priority``: 49);
* ``equal``: SCHED_FIFO at the loop's own priority (50);
* ``normal``: SCHED_OTHER, as before sim_node raised it.

This bench sets each with ``os.sched_setscheduler`` on the thread.

Per cycle, the worst period between sim_node's writes (the DDS source timestamps of
its joint_states, taken by the loop thread's write, as bench_soak does) in the
``--window`` s centred on the moment the probe saw the readers leave, and in a window
of the same length mid-way between the kill and that moment (no removal: the
machine's noise at that load).  Reported per setting: the median and the worst over
the cycles, and the ratios of the removal medians to the shipped setting's.

Run: ``.venv/bin/python bench/bench_removal.py`` (12 cycles, about 6 minutes)
"""

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.context import Context

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_soak import _Probe, _start, isolated_run  # noqa: E402
from swg_actuator.nodes.fastdds import configure_fastdds  # noqa: E402
from swg_actuator.nodes.loop_thread import (MIDDLEWARE_THREADS,  # noqa: E402
                                            middleware_priority, threads_named)

__all__ = ['main', 'run', 'worst_period_ms', 'SETTINGS']

#: The settings of sim_node's event thread, in the order the cycles take them.
SETTINGS = ('shipped', 'equal', 'normal')
#: A reader as a recorder is one: reliable, volatile, deep, in a process of its own
#: with the nodes' Fast DDS profile (UDP: a SIGKILLed shared-memory peer can leave a
#: port locked).  It prints 'matched' once it has a writer.
_READER = """
import time
from swg_actuator.nodes.fastdds import configure_fastdds
configure_fastdds(reader_queues=True)
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('removal_reader_{i}')
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
node.create_subscription(JointState, '/joint_states', lambda m: None, qos)
said = False
while True:
    rclpy.spin_once(node, timeout_sec=0.05)
    if not said and node.count_publishers('/joint_states'):
        print('matched', flush=True)
        said = True
"""
_HOG = 'while True: pass'


def _event_threads(pid):
    """Return the tids of process ``pid``'s middleware threads (MIDDLEWARE_THREADS)."""
    return [tid for tid, _ in threads_named(MIDDLEWARE_THREADS, f'/proc/{pid}/task')]


def _set_event_threads(pid, setting, priority):
    """Put sim_node's event threads to ``setting``; return their (policy, priority)."""
    got = []
    for tid in _event_threads(pid):
        if setting == 'normal':
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        else:
            level = priority if setting == 'equal' else middleware_priority(priority)
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(level))
        got.append((os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority))
    return got


def worst_period_ms(source_ns, t0_ns, t1_ns):
    """Return the longest interval (ms) between consecutive writes ending in [t0, t1).

    ``source_ns``: the writes' source timestamps (ns), in arrival order; sorted here
    (a reliable repair can arrive late).  NaN when the window holds fewer than two.
    """
    s = np.sort(np.asarray(source_ns, dtype=np.int64))
    lo, hi = np.searchsorted(s, [t0_ns, t1_ns])
    lo = max(lo, 1)
    if hi <= lo:
        return float('nan')
    return float(np.max(s[lo:hi] - s[lo - 1:hi - 1])) / 1e6


def _wait(predicate, timeout, step=0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return False


def _start_readers(n, env, out, cycle):
    """Start ``n`` readers; return [(process, its log file, the log's path)]."""
    procs = []
    for i in range(n):
        path = out / f'reader_{cycle:02d}_{i}.log'
        log = open(path, 'w')
        procs.append((subprocess.Popen([sys.executable, '-c', _READER.format(i=i)], env=env,
                                       stdout=log, stderr=subprocess.STDOUT), log, path))
    return procs


def _matched(procs):
    # Read through a file of its own: the child's shares the offset of ``log``.
    return all('matched' in path.read_text() for _, _, path in procs)


def run(cycles=12, readers=4, hogs=2, window=2.0, priority=50, out_dir=None,
        progress=print):
    """Run ``cycles`` kill-and-removal cycles (the settings in turn); return the figures.

    A cycle whose readers do not match, or are not removed, in time ends the run:
    ``failure`` says which and why, and the cycles before it are kept.
    """
    domain, env, out, log = isolated_run(out_dir, 'swg_removal_', 101)
    configure_fastdds(reader_queues=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('removal_probe', context=ctx)
    probe = _Probe(node)
    probe.loop.start()
    procs = {'sim_node': _start('sim_node', ['-p', f'thread_priority:={priority}'], env, log),
             'controller_node': _start('controller_node', [], env, log),
             'setpoint_node': _start('setpoint_node', ['-p', 'amplitude:=0.05'], env, log)}
    hog_procs, group, rows, failure = [], [], [], None
    try:
        if not _wait(lambda: probe.source_ns, 60.0):
            raise RuntimeError('no joint_states from sim_node within 60 s')
        sim = procs['sim_node'].pid
        if not _wait(lambda: _event_threads(sim), 10.0):
            raise RuntimeError(f'sim_node has no thread named {MIDDLEWARE_THREADS}')
        hog_procs = [subprocess.Popen([sys.executable, '-c', _HOG]) for _ in range(hogs)]
        for c in range(cycles):
            setting = SETTINGS[c % len(SETTINGS)]
            base = node.count_subscribers('/joint_states')      # the loop's own readers
            sched = _set_event_threads(sim, setting, priority)
            group = _start_readers(readers, env, out, c)
            if not (_wait(lambda: _matched(group), 60.0)
                    and _wait(lambda: node.count_subscribers('/joint_states') >= base + readers,
                              30.0)):
                failure = f'cycle {c + 1}: the {readers} readers did not match in 90 s'
                break
            time.sleep(2.0)
            for p, _, _ in group:
                p.send_signal(signal.SIGKILL)
            kill_ns = time.time_ns()
            for p, f, _ in group:
                p.wait()
                f.close()
            if not _wait(lambda: node.count_subscribers('/joint_states') <= base, 60.0, 0.005):
                failure = (f'cycle {c + 1}: the dead readers were not removed in 60 s '
                           f'({node.count_subscribers("/joint_states")} readers of '
                           f'joint_states, {base} before they started)')
                break
            removal_ns = time.time_ns()
            time.sleep(window / 2 + 0.5)        # the window's second half, and repairs
            half = int(window / 2 * 1e9)
            mid_ns = (kill_ns + removal_ns) // 2
            with probe.lock:
                source = list(probe.source_ns)
            row = {'cycle': c, 'setting': setting, 'event_threads': sched,
                   'removal_after_kill_s': round((removal_ns - kill_ns) / 1e9, 2),
                   'removal_ms': worst_period_ms(source, removal_ns - half, removal_ns + half),
                   'baseline_ms': worst_period_ms(source, mid_ns - half, mid_ns + half)}
            rows.append(row)
            progress(f'cycle {c + 1}/{cycles} {setting}: removal {row["removal_after_kill_s"]} s '
                     f'after the kill, worst period {row["removal_ms"]:.2f} ms '
                     f'(baseline {row["baseline_ms"]:.2f} ms)')
            with probe.lock:                     # keep the probe's memory bounded
                del probe.source_ns[:-5000]
                del probe.stamps[:-5000]
    finally:
        for p in hog_procs + [p for p, _, _ in group]:
            if p.poll() is None:
                p.kill()
                p.wait()
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(20.0)
            except subprocess.TimeoutExpired:
                p.kill()
        probe.loop.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        log.close()
    return {'cycles': cycles, 'readers': readers, 'hogs': hogs, 'window_s': window,
            'priority': priority, 'rows': rows, 'settings': _figures(rows),
            'failure': failure}


def _figures(rows):
    out = {}
    for setting in SETTINGS:
        mine = [r for r in rows if r['setting'] == setting]
        if not mine:
            continue
        rem = np.array([r['removal_ms'] for r in mine])
        bas = np.array([r['baseline_ms'] for r in mine])
        out[setting] = {'cycles': len(mine),
                        'removal_median_ms': float(np.nanmedian(rem)),
                        'removal_worst_ms': float(np.nanmax(rem)),
                        'baseline_median_ms': float(np.nanmedian(bas)),
                        'baseline_worst_ms': float(np.nanmax(bas)),
                        'removals_over_5ms': int(np.sum(rem > 5.0))}
    for setting in SETTINGS[1:]:
        if setting in out and 'shipped' in out:
            out[f'ratio_{setting}_to_shipped'] = (out[setting]['removal_median_ms']
                                                  / out['shipped']['removal_median_ms'])
    return out


def summary(res):
    """Return the figures as a small table (text)."""
    lines = [f'{res["readers"]} readers SIGKILLed per cycle beside {res["hogs"]} busy '
             f'processes; worst sim write period in {res["window_s"]:g} s windows (ms)',
             f'{"event thread":<12} {"cycles":>6} {"removal med":>11} {"worst":>7} '
             f'{"> 5 ms":>6} {"baseline med":>12} {"worst":>7}']
    for setting in SETTINGS:
        f = res['settings'].get(setting)
        if f:
            lines.append(f'{setting:<12} {f["cycles"]:>6} {f["removal_median_ms"]:>11.2f} '
                         f'{f["removal_worst_ms"]:>7.2f} {f["removals_over_5ms"]:>6} '
                         f'{f["baseline_median_ms"]:>12.2f} {f["baseline_worst_ms"]:>7.2f}')
    for setting in SETTINGS[1:]:
        ratio = res['settings'].get(f'ratio_{setting}_to_shipped')
        if ratio is not None:
            lines.append(f'removal median, {setting} / shipped: {ratio:.2f}')
    return '\n'.join(lines)


def main(argv=None):
    """Parse arguments, run the cycles, print (and with --json write) the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--cycles', type=int, default=12,
                    help='kill-and-removal cycles, the settings in turn (a multiple of 3)')
    ap.add_argument('--readers', type=int, default=4, help='readers SIGKILLed per cycle')
    ap.add_argument('--hogs', type=int, default=2, help='busy processes beside the loop')
    ap.add_argument('--window', type=float, default=2.0, help='window length (s)')
    ap.add_argument('--priority', type=int, default=50, help="sim_node's thread_priority")
    ap.add_argument('--out', default=None, help='directory for the logs')
    ap.add_argument('--json', default=None, help='write the figures here')
    args = ap.parse_args(argv)
    if not (args.cycles >= 3 and args.cycles % len(SETTINGS) == 0 and 1 <= args.readers <= 20
            and 0 <= args.hogs <= 8 and 0 < args.window <= 5 and 1 <= args.priority <= 99):
        print(f'bench_removal: --cycles {args.cycles} / --readers {args.readers} / --hogs '
              f'{args.hogs} / --window {args.window} / --priority {args.priority} refused: '
              'need a multiple of 3 cycles, 1-20 readers, 0-8 hogs, '
              '0 < window <= 5 s, priority 1-99', file=sys.stderr)
        return 2
    try:
        res = run(args.cycles, args.readers, args.hogs, args.window, args.priority, args.out)
    except (RuntimeError, PermissionError) as exc:
        print(f'bench_removal: {exc}', file=sys.stderr)
        return 1
    print(summary(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    if res['failure']:
        print(f'bench_removal: stopped after {len(res["rows"])} cycles: {res["failure"]}',
              file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
