"""Benchmark of sim_node's robot mode under the ros2_control emulation: CPU, jitter, rate.

For each robot (the 6-joint ``urdf/swg_arm.urdf.xacro`` and the one-joint
``test/data/one_joint.urdf``, one after the other in the same run) it starts
sim_node (1 kHz, wall clock) as a real process in an isolated ROS domain and drives
it through test/topic_based_system.py: TopicBasedSystem with the plugin's defaults,
a joint_trajectory_controller streaming a sine on every joint's position interface
and controller_manager's read/update/write loop at ``--cm-rate`` (1000 Hz by default:
swg_arm's controllers.yaml rate and sim_node's).  Over ``--duration`` s it prints:

* sim_node CPU, % of one core, from utime+stime in /proc/<pid>/stat;
* achieved rate: simulated periods per second of wall time (stamp advance over the
  span of the receive times) against the nominal rate;
* p99 period jitter |Δt − 1/rate| from the receive times of consecutive states at the
  TopicBasedSystem emulation (DDS ``received_timestamp``), from their publish times
  (``source_timestamp``) and from the state stamps, and the states that reader missed
  (it is the plugin's best-effort, 5-deep subscription: the only reader of the state
  topic in a ros2_control stack, so the benchmark adds none of its own);
* the load average, since the machine is shared.

Run: ``.venv/bin/python bench/bench_robot_loop.py --duration 10`` (``--publish-lead 0
0.0003``: each robot once per sim_node ``publish_lead``, side by side).
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'test'))

from topic_based_system import (ControllerManagerLoop, hardware_info,  # noqa: E402
                                JointTrajectoryStreamer, TopicBasedSystem, TrajectoryPoint)

__all__ = ['main', 'run_robot']

_HZ = os.sysconf('SC_CLK_TCK')
ROBOTS = {'swg_arm (6 joints)': 'urdf/swg_arm.urdf.xacro',
          'one joint': 'test/data/one_joint.urdf'}


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _HZ


def _sine(n, duration_s, amplitude=0.2, frequency=0.5, step_s=0.05):
    """Trajectory points every ``step_s`` with positions and velocities (JTC cubic)."""
    pts = []
    w = 2 * math.pi * frequency
    for i in range(int(duration_s / step_s) + 1):
        t = i * step_s
        pts.append(TrajectoryPoint(int(t * 1e9),
                                   [amplitude * math.sin(w * t)] * n,
                                   [amplitude * w * math.cos(w * t)] * n))
    return pts


def _p99(x):
    return float(np.percentile(np.abs(x), 99)) if len(x) else float('nan')


def _reliable_reader(topic, domain):
    """Start a reliable 100-deep subscriber of ``topic`` (a recorder's or an echo's QoS).

    Returns a stop function.  It spins in its own context and thread.
    """
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_reliable_reader', context=ctx)
    node.create_subscription(JointState, topic, lambda msg: None,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    thread = threading.Thread(target=lambda: _spin(ex, ctx), daemon=True)
    thread.start()

    def stop():
        rclpy.try_shutdown(context=ctx)
        thread.join(5.0)
        ex.shutdown()
        node.destroy_node()
    return stop


def _spin(ex, ctx):
    try:
        while ctx.ok():
            ex.spin_once(timeout_sec=0.05)
    except Exception:  # noqa: BLE001 - the context was shut down under the wait
        pass


def run_robot(path, duration, rate, cm_rate, domain, warmup=2.0, extra_reader=False,
              publish_lead=None):
    """Run one robot for ``duration`` s and return its figures as a dict.

    ``extra_reader``: one more, reliable reader of the state topic (a recorder's QoS).
    ``publish_lead``: sim_node's ``publish_lead`` (s; None: its default).
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    info = hardware_info(path)
    hw = TopicBasedSystem(info)
    states = hw.state_log = []
    stop_reader = _reliable_reader(hw.states_topic, domain) if extra_reader else None
    sim = subprocess.Popen([sys.executable, '-m', 'swg_actuator.nodes.sim_node', '--ros-args',
                            '--log-level', 'warn', '-p', f'robot_description:={path}',
                            '-p', f'rate:={rate}']
                           + ([] if publish_lead is None
                              else ['-p', f'publish_lead:={publish_lead!r}']),
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    cm = None

    def wait_until(pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise RuntimeError(f'timed out waiting for {what}')
            time.sleep(0.01)
    try:
        jtc = JointTrajectoryStreamer(hw)
        jtc.set_trajectory(_sine(len(info.joints), duration + warmup + 5.0))
        cm = ControllerManagerLoop(hw, jtc, cm_rate, domain_id=domain)
        cm.start(wait_for_graph=60.0)   # sim_node's topics matched (it has started)
        wait_until(lambda: states, 30.0, f'states from sim_node ({path})')
        time.sleep(warmup)
        first = len(states)
        cpu0 = _cpu_seconds(sim.pid)
        w0 = time.monotonic()
        time.sleep(duration)
        wall = time.monotonic() - w0
        cpu = (_cpu_seconds(sim.pid) - cpu0) / wall
        last = len(states)
        sent, cycles = len(cm.sent), len(cm.cycles)
        if cm.error is not None:
            raise RuntimeError(f'the controller_manager loop failed: {cm.error!r}')
    finally:
        if cm is not None:
            cm.stop()
        if stop_reader is not None:
            stop_reader()
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(8.0)
        except subprocess.TimeoutExpired:
            sim.kill()
    st = np.array(states[first:last], dtype=np.int64)
    period_ns = 1e9 / rate
    per_stamp = np.round(np.diff(st[:, 0]) / period_ns)   # 1 unless the reader missed one
    steps = (st[-1, 0] - st[0, 0]) / period_ns
    achieved = steps / ((st[-1, 2] - st[0, 2]) * 1e-9)

    def jitter(col):
        return (np.diff(st[:, col]) - period_ns * per_stamp) * 1e-6
    return {
        'robot': path, 'joints': len(info.joints), 'duration_s': wall,
        'publish_lead_s': publish_lead,
        'extra_reliable_reader': extra_reader,
        'sim_node_cpu_percent': 100.0 * cpu,
        'rate_hz': achieved, 'rate_error_percent': 100.0 * (achieved - rate) / rate,
        'missed_by_the_plugin_subscription': int(np.sum(per_stamp - 1)),
        'jitter_p99_ms_receive': _p99(jitter(2)),
        'jitter_p99_ms_publish': _p99(jitter(1)),
        'jitter_p50_p999_ms_publish': [float(np.percentile(np.abs(jitter(1)), q))
                                       for q in (50, 99.9)],
        'jitter_p99_ms_stamp': _p99((np.diff(st[:, 0]) - period_ns * per_stamp) * 1e-6),
        'cm_rate_hz': cm_rate, 'cm_cycles': cycles, 'commands_sent': sent,
        'skipped_writes': hw.skipped,
    }


def main(argv=None):
    """Command-line entry: run both robots and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=1000.0, help='sim_node rate (Hz)')
    ap.add_argument('--cm-rate', type=int, default=1000, help='controller_manager rate (Hz)')
    ap.add_argument('--extra-reader', action='store_true',
                    help='also run each robot with one more, reliable reader of its state '
                         'topic (a recorder or ros2 topic echo), side by side')
    ap.add_argument('--publish-lead', type=float, nargs='+', metavar='S',
                    help='run each robot once per sim_node publish_lead value (s), side by '
                         'side (default: once, with sim_node\'s default)')
    ap.add_argument('--json', help='also write the figures to this file')
    args = ap.parse_args(argv)
    if args.duration <= 0.0 or args.rate <= 0.0 or args.cm_rate <= 0:
        print(f'duration = {args.duration}, rate = {args.rate}, cm-rate = {args.cm_rate} '
              'refused: all must be positive', file=sys.stderr)
        return 2
    bad_lead = [x for x in args.publish_lead or () if not 0.0 <= x < 1.0 / args.rate]
    if bad_lead:
        print(f'publish-lead = {bad_lead[0]!r} refused: allowed 0 <= S < 1/rate = '
              f'{1.0 / args.rate:g} s', file=sys.stderr)
        return 2
    domain = (os.getpid() % 100) + 1
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = {'load_average_before': os.getloadavg(), 'robots': {}}
    leads = args.publish_lead or [None]
    for label, path in ROBOTS.items():
        for lead in leads:
            name = label if lead is None else f'{label}, publish_lead {lead:g} s'
            out['robots'][name] = run_robot(path, args.duration, args.rate, args.cm_rate,
                                            domain, publish_lead=lead)
            if args.extra_reader:
                out['robots'][name + ' + reliable reader'] = run_robot(
                    path, args.duration, args.rate, args.cm_rate, domain,
                    extra_reader=True, publish_lead=lead)
    out['load_average_after'] = os.getloadavg()
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        with open(args.json, 'w') as f:
            f.write(text + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
