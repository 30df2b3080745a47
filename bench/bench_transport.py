"""Cost of one 1 kHz JointState write to a reader in another process: UDPv4 vs shared memory.

The nodes run Fast DDS without its shared-memory transport
(:mod:`swg_actuator.nodes.fastdds`: a reader SIGKILLed while it holds a port's mutex
blocks the port's writers for good).  This measures what that costs the writer, the
two transports side by side in one run, alternating (``--rounds`` of each):

* a writer process, set up as sim_node is (``configure_fastdds``; ``SWG_FASTDDS_SHM=1``
  for shared memory), publishes a pre-serialized two-joint JointState at 1 kHz to a
  reliable, volatile, 1000-deep topic and times each ``publish`` (perf_counter);
* a reader process, set up the same way, takes them on a wait set, as the loop
  threads do.

Reports per transport the median and p99 of the write time over all rounds, and the
writer's CPU share (one core = 100 %).  Isolated domain, LOCALHOST discovery.

Run: ``.venv/bin/python bench/bench_transport.py --rounds 3 --writes 5000``
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

_SETUP = r'''
import sys
sys.path.insert(0, sys.argv[1])
from swg_actuator.nodes.fastdds import configure_fastdds
setup = configure_fastdds()
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
rclpy.init()
'''

_READER = _SETUP + r'''
import time
node = rclpy.create_node('transport_reader')
sub = node.create_subscription(JointState, 'transport_bench', lambda m: None, QOS, raw=True)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
'''

_WRITER = _SETUP + r'''
import json, time
from rclpy.serialization import serialize_message
node = rclpy.create_node('transport_writer')
pub = node.create_publisher(JointState, 'transport_bench', QOS)
end = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.01)
msg = JointState(name=['input_joint', 'output_joint'], position=[0.1, 0.2],
                 velocity=[0.3, 0.4], effort=[0.5, 0.6])
raw = serialize_message(msg)
n = int(sys.argv[2])
times = []
t_next = time.monotonic()
cpu0 = time.process_time(); wall0 = time.monotonic()
for k in range(n):
    t_next += 1e-3
    t = time.perf_counter()
    pub.publish(raw)
    times.append(time.perf_counter() - t)
    d = t_next - time.monotonic()
    if d > 0:
        time.sleep(d)
cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
print(json.dumps({'times_us': [x * 1e6 for x in times], 'cpu': cpu,
                  'shared_memory': setup.shared_memory, 'matched': pub.get_subscription_count()}))
'''


def _round(shm, writes, env):
    env = dict(env)
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    if shm:
        env['SWG_FASTDDS_SHM'] = '1'
    else:
        env.pop('SWG_FASTDDS_SHM', None)
    reader = subprocess.Popen([sys.executable, '-c', _READER, str(ROOT), str(writes / 1000 + 40)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, '-c', _WRITER, str(ROOT), str(writes)], env=env,
                             capture_output=True, text=True, timeout=writes / 1000 + 60)
    finally:
        reader.kill()
        reader.wait()
    if out.returncode != 0:
        raise SystemExit(f'bench_transport: writer failed: {out.stderr.strip()[-400:]}')
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if res['shared_memory'] != shm or res['matched'] < 1:
        raise SystemExit(f'bench_transport: writer set up wrong: {res["shared_memory"]=}, '
                         f'matched {res["matched"]}')
    return res


def main(argv=None):
    """Entry point; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rounds', type=int, default=3, help='rounds of each transport (≥ 1)')
    ap.add_argument('--writes', type=int, default=5000, help='writes per round (≥ 100)')
    ap.add_argument('--json', default=None, help='write the figures here')
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.writes < 100:
        ap.error(f'--rounds {args.rounds} / --writes {args.writes} refused: need ≥ 1 / ≥ 100')
    env = dict(os.environ, ROS_DOMAIN_ID=str(os.getpid() % 100 + 1),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONPATH=str(ROOT))
    runs = {'udpv4': [], 'shared memory': []}
    for r in range(args.rounds):
        for name, shm in (('udpv4', False), ('shared memory', True)):
            print(f'round {r + 1}/{args.rounds}: {name} ...', file=sys.stderr, flush=True)
            runs[name].append(_round(shm, args.writes, env))
    figures = {}
    print(f'JointState write to one reader in another process, 1 kHz, {args.rounds} x '
          f'{args.writes} writes each')
    print(f'{"transport":>14} {"median us":>10} {"p99 us":>8} {"writer CPU %":>13}')
    for name, res in runs.items():
        t = np.concatenate([np.array(x['times_us'][100:]) for x in res])   # after warm-up
        cpu = [100 * x['cpu'] for x in res]
        figures[name] = {'median_us': float(np.median(t)), 'p99_us': float(np.percentile(t, 99)),
                         'cpu_pct': cpu}
        print(f'{name:>14} {np.median(t):10.1f} {np.percentile(t, 99):8.1f} '
              f'{min(cpu):6.1f}-{max(cpu):.1f}')
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
