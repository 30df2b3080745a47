"""Benchmark of the real-time servo loop: rate, jitter, CPU share, loop latency.

Starts sim_node (1 kHz, wall clock), controller_node and setpoint_node (sine) as real
processes in an isolated ROS domain, records for ``--duration`` s with a probe node
and prints (and with ``--json`` writes) the figures:

* achieved publish rate of joint_states (states per second of stamp time, read
  after the probe has caught up, so probe lag does not count);
* period jitter: the DDS source timestamp of each state (the instant sim_node
  published it) minus the previous one, minus the nominal period; p50/p99 of |·|;
  also the lateness of each publication after its state time t_k;
* CPU share of each node process, from utime+stime in /proc/<pid>/stat;
* loop latency: state k published → command for k published (controller reaction,
  one DDS hop plus the law), command → state k+1 published (the command takes
  effect), and setpoint published → first state computed with it.

Run: ``.venv/bin/python bench/bench_loop.py --duration 10``
"""

import argparse
import bisect
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from swg_actuator.analysis.latency import stamp_to_ns

__all__ = ['main']

_HZ = os.sysconf('SC_CLK_TCK')


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _HZ


def _start(module, args, env):
    cmd = [sys.executable, '-m', f'swg_actuator.nodes.{module}', '--ros-args',
           '--log-level', 'warn', *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)


def run(duration=10.0, rate=1000.0, warmup=2.0):
    """Run the loop for ``duration`` s and return the figures as a dict."""
    domain = (os.getpid() % 100) + 1
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    qos = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
    states, commands, setpoints = [], [], []

    def subscribe_states():
        return node.create_subscription(
            JointState, '/joint_states', lambda m, i: states.append(
                (stamp_to_ns(m.header.stamp), i['source_timestamp'])), qos)
    state_sub = subscribe_states()
    resubscribed = 0
    node.create_subscription(JointState, '/joint_commands', lambda m, i: commands.append(
        (stamp_to_ns(m.header.stamp), i['source_timestamp'])), qos)
    node.create_subscription(JointState, '/setpoint', lambda m, i: setpoints.append(
        i['source_timestamp']), qos)
    procs = {
        'sim_node': _start('sim_node', ['-p', f'rate:={rate}'], env),
        'controller_node': _start('controller_node', ['-p', f'rate:={rate}'], env),
        'setpoint_node': _start('setpoint_node', ['-p', f'rate:={rate}', '-p',
                                                  'amplitude:=0.1'], env),
    }

    def spin_until(pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise SystemExit(f'bench_loop: no {what} within {timeout:g} s '
                                 f'(probe got {len(states)} joint_states, {len(commands)} '
                                 f'joint_commands, {len(setpoints)} setpoints)')
            ex.spin_once(timeout_sec=0.01)
    try:
        # commands answer states: the loop runs once they come.  The probe's own
        # joint_states are waited for too: once its reader got none in 30 s while the
        # controller's did (a reader Fast DDS matched and never delivered to, as
        # analyzer_node's SilenceWatch handles): after 10 s of commands without states
        # a new reader is made, as there.
        spin_until(lambda: commands and setpoints, 30.0, 'loop start')
        for _ in range(2):
            t_quiet = time.monotonic() + 10.0
            spin_until(lambda: states or time.monotonic() > t_quiet, 11.0, 'joint_states')
            if states:
                break
            node.destroy_subscription(state_sub)
            state_sub = subscribe_states()
            resubscribed += 1
        spin_until(lambda: states, 10.0, 'joint_states after a new subscription')
        t_end = time.monotonic() + warmup
        spin_until(lambda: time.monotonic() > t_end, warmup + 1, 'warm-up end')
        cpu0 = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
        w0 = time.monotonic()
        first = len(states)
        s0 = states[-1][0]
        t_end = time.monotonic() + duration
        spin_until(lambda: time.monotonic() > t_end, duration + 1, 'run end')
        wall = time.monotonic() - w0
        cpu = {n: (_cpu_seconds(p.pid) - cpu0[n]) / wall for n, p in procs.items()}
        s1 = s0 + int(duration * 0.9e9)
        spin_until(lambda: states[-1][0] >= s1, 20.0, 'last joint_states')
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(8.0)
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

    st = np.array([s for s in states[first:] if s0 <= s[0] < s1], dtype=np.int64)
    span = (s1 - s0) * 1e-9
    period_ns = 1e9 / rate
    src = st[:, 1].astype(float)
    jitter = np.abs(np.diff(src) - period_ns * np.diff(st[:, 0]) / period_ns) * 1e-6
    lateness = (st[:, 1] - st[:, 0]) * 1e-6
    by_stamp = {int(s): int(t) for s, t in st}
    reaction, effect = [], []
    for stamp, t_cmd in commands:
        t_state = by_stamp.get(stamp)
        t_next = by_stamp.get(stamp + int(round(period_ns)))
        if t_state is not None:
            reaction.append((t_cmd - t_state) * 1e-6)
        if t_next is not None and t_cmd < t_next:
            effect.append((t_next - t_cmd) * 1e-6)
    sp = sorted(setpoints)
    state_times = np.sort(st[:, 1])
    sp_to_state = []
    for stamp, t_cmd in commands:
        j = bisect.bisect_left(sp, t_cmd) - 1        # latest setpoint before the command
        k = np.searchsorted(state_times, t_cmd)      # first state published after it
        if j >= 0 and k < len(state_times) and stamp in by_stamp:
            sp_to_state.append((state_times[k] - sp[j]) * 1e-6)
    out = {
        'duration_s': wall, 'nominal_rate_hz': rate,
        'publish_rate_hz': len(st) / span,
        'rate_error_percent': 100.0 * (len(st) / span - rate) / rate,
        'jitter_p50_ms': float(np.percentile(jitter, 50)),
        'jitter_p99_ms': float(np.percentile(jitter, 99)),
        'lateness_p50_ms': float(np.percentile(lateness, 50)),
        'lateness_p99_ms': float(np.percentile(lateness, 99)),
        'cpu_share': cpu,
        'state_to_command_p50_ms': float(np.median(reaction)) if reaction else None,
        'command_to_state_p50_ms': float(np.median(effect)) if effect else None,
        'setpoint_to_state_p50_ms': float(np.median(sp_to_state)) if sp_to_state else None,
        'commands_in_time_share': len(effect) / max(len(reaction), 1),
        'load_average': os.getloadavg(),
        'probe_resubscribed': resubscribed,
        'executor': os.environ.get('SWG_EXECUTOR', 'single'),
    }
    return out


def main(argv=None):
    """Command-line entry: run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--json', help='also write the figures to this file')
    args = ap.parse_args(argv)
    out = run(args.duration, args.rate)
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        with open(args.json, 'w') as f:
            f.write(text + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
