"""jit_warm compiles what the nodes call at start, with the nodes' argument types.

Specification: numba keeps one compiled version per signature, so a warm-up
with other argument types than a node's would compile something no node
loads, and the node would still compile at start (the demo's first run once
waited 60 s for sim_node, silent, while a cold cache compiled on a busy
machine).  In a fresh interpreter, after :func:`jit_warm.warm`, building the
real sim_node (one gear, and with the packaged arm's robot_description) and
running controller_node's law on its own packed gains adds no signature to
any kernel.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / 'urdf' / 'swg_arm.urdf.xacro'

SCRIPT = r'''
import json, sys
from numba.core.registry import CPUDispatcher
from swg_actuator import jit_warm
import swg_actuator.model.dynamics, swg_actuator.model.joints, swg_actuator.control.law
import swg_actuator.control.drive, swg_actuator.control.signals, swg_actuator.scenario
taken = jit_warm.warm()
mods = [m for n, m in sys.modules.items() if n.startswith('swg_actuator.')]
kernels = {f'{m.__name__}.{k}': v for m in mods for k, v in vars(m).items()
           if isinstance(v, CPUDispatcher)}
def signatures():
    return {name: sorted(map(str, d.signatures)) for name, d in kernels.items()}
before = signatures()
import rclpy
rclpy.init(args=sys.argv[1:])
from swg_actuator.nodes.sim_node import SimNode
from swg_actuator.nodes.controller_node import ControllerNode
from swg_actuator.control import law
from swg_actuator.control.signals import signal_value
sim = SimNode()
ctl = ControllerNode()
fb, fb_vel = law.feedback(ctl.gains, 0.0, 0.0, 0.0, 0.0)
ref, ref_vel = signal_value(ctl.signal, 0.25)
law.controller_update(ctl.law_state, ctl.gains, ref, ref_vel, fb, fb_vel, ctl.dt)
after = signatures()
print(json.dumps({'warmed': [w for w, _ in taken],
                  'new': {n: sorted(set(after[n]) - set(before[n])) for n in after
                          if set(after[n]) - set(before[n])},
                  'kernels': len(kernels)}))
'''


def _run(tmp_path, ros_args):
    env = dict(os.environ, ROS_DOMAIN_ID=str(os.getpid() % 100 + 101),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, '-c', SCRIPT, '--ros-args', *ros_args],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_warm_up_covers_the_gear_nodes(tmp_path):
    out = _run(tmp_path, [])
    assert len(out['warmed']) == 3 and out['kernels'] > 20, out
    assert out['new'] == {}, f'compiled at node start despite the warm-up: {out["new"]}'


def test_the_warm_up_covers_the_robot_sim_node(tmp_path):
    out = _run(tmp_path, ['-p', f'sim_node:robot_description:={ARM}'])
    assert out['new'] == {}, f'compiled at node start despite the warm-up: {out["new"]}'
