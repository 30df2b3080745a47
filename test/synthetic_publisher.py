"""Synthetic servo-loop publisher for tests and benchmarks (a separate real process).

Publishes ``setpoint`` and ``joint_states`` (sensor_msgs/JointState) at ``--rate`` Hz
with a known setpoint→output phase lag and across-gear lag::

    θ_ref = A sin(ωt),  θ_o = G·A sin(ωt − φ),  θ_m = i·G·A sin(ωt − φ + φ_g),
    T_g   = K·(θ_m/i − θ_o)

It waits on the graph until ``--subscribers`` subscriptions are matched on both topics,
publishes for ``--duration`` s and prints ``{"setpoint": n, "joint_states": n}`` (JSON).
"""

import argparse
import json
import math
import sys
import time

import rclpy
import rclpy.duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

__all__ = ['signals', 'main']


def signals(t, amplitude=0.2, frequency=1.0, lag_deg=20.0, gear_lag_deg=2.0, gain=0.9,
            ratio=80.0, stiffness=1e4):
    """Return θ_ref, θ_m, θ_o, T_g at time t (s) for the synthetic loop above."""
    w = 2.0 * math.pi * frequency
    ref = amplitude * math.sin(w * t)
    out = gain * amplitude * math.sin(w * t - math.radians(lag_deg))
    mot_out = gain * amplitude * math.sin(w * t - math.radians(lag_deg - gear_lag_deg))
    return ref, ratio * mot_out, out, stiffness * (mot_out - out)


def main(argv=None):
    """Publish the synthetic loop; see the module docstring."""
    p = argparse.ArgumentParser()
    p.add_argument('--rate', type=float, default=1000.0)
    p.add_argument('--duration', type=float, default=4.0)
    p.add_argument('--frequency', type=float, default=2.0)
    p.add_argument('--lag-deg', type=float, default=20.0)
    p.add_argument('--gear-lag-deg', type=float, default=2.0)
    p.add_argument('--subscribers', type=int, default=1)
    p.add_argument('--wait', type=float, default=30.0, help='graph wait timeout (s)')
    p.add_argument('--go-on-stdin', action='store_true',
                   help='after matching, print "matched" and wait for a line on stdin '
                        '(the reader side confirms it has discovered us)')
    args, ros_args = p.parse_known_args(argv)
    rclpy.init(args=ros_args)
    node = Node('synthetic_loop')
    # 5 s of history: a reliable keep_last writer silently overwrites samples a busy
    # reader has not acknowledged yet, so the depth must cover the reader's worst lag
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    pub_sp = node.create_publisher(JointState, 'setpoint', qos)
    pub_js = node.create_publisher(JointState, 'joint_states', qos)
    deadline = time.monotonic() + args.wait
    while (pub_sp.get_subscription_count() < args.subscribers
           or pub_js.get_subscription_count() < args.subscribers):
        if time.monotonic() > deadline:
            print(json.dumps({'error': 'no subscriber matched'}), flush=True)
            return 3
        rclpy.spin_once(node, timeout_sec=0.05)
    if args.go_on_stdin:
        print('matched', flush=True)
        sys.stdin.readline()
    sp = JointState(name=['output_joint'], position=[0.0], velocity=[0.0])
    js = JointState(name=['input_joint', 'output_joint'], position=[0.0, 0.0],
                    velocity=[0.0, 0.0], effort=[0.0, 0.0])
    n = 0
    period = 1.0 / args.rate
    t_start = time.monotonic()
    clock = node.get_clock()
    # a sleep-paced loop keeps the rate exact without an executor's overhead
    while True:
        t_next = t_start + n * period
        now = time.monotonic()
        if t_next - t_start >= args.duration:
            break
        if t_next > now:
            time.sleep(t_next - now)
        stamp = clock.now()
        t = stamp.nanoseconds * 1e-9
        ref, th_m, th_o, tq = signals(t, frequency=args.frequency, lag_deg=args.lag_deg,
                                      gear_lag_deg=args.gear_lag_deg)
        sp.header.stamp = js.header.stamp = stamp.to_msg()
        sp.position[0] = ref
        js.position = [th_m, th_o]
        js.effort = [tq / 80.0, tq]
        pub_sp.publish(sp)
        pub_js.publish(js)
        n += 1
    # reliable DDS: do not exit before every matched reader acknowledged every sample
    pub_sp.wait_for_all_acked(rclpy.duration.Duration(seconds=args.wait))
    pub_js.wait_for_all_acked(rclpy.duration.Duration(seconds=args.wait))
    print(json.dumps({'setpoint': n, 'joint_states': n}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
