"""Benchmark of the multi-joint kernel: cost per simulator period against the joint count.

Run from the repository root::

    .venv/bin/python bench/bench_joints.py            # ≈ 20 s
    .venv/bin/python bench/bench_joints.py --quick    # ≈ 5 s

For 1, 2, 6 and 12 joints of the same gear (``article_nominal``, and the
catalog-like ``catalog_piecewise``: piecewise stiffness, hysteresis, ripple,
transmission error, Coulomb friction), every joint in CSP with its drive
(4 drive updates per 1 ms period) tracking a 1 Hz, 0.05 rad sine (phase shifted
per joint), one :func:`swg_actuator.model.joints.advance_joints` call per period
is timed on its own (``perf_counter_ns``; the command update is outside the
timed region).  The configurations are measured side by side: each round times
one block of periods of every configuration in turn, so they share the
machine's load; the table gives the median over all rounds.

Columns: median µs per period (the whole robot), µs per joint-period, the ratio
to n × the 1-joint cost of the same gear (issue 8: linear or better means
ratio ≤ 1), and the mesh integrator's RK4 substeps per joint-period (the work
the kernel does; equal across n when the joints are alike).  The last column,
``RobotSimulator.step``, is the same period through the Python stepping API
(what sim_node and batch runs pay per period, the call overhead included).
"""

import argparse
import math
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from swg_actuator.control import drive  # noqa: E402
from swg_actuator.model import joints as kernel  # noqa: E402
from swg_actuator.model.parameters import preset  # noqa: E402
from swg_actuator.robot.simulator import RobotSimulator  # noqa: E402
from swg_actuator.robot.spec import JointSpec, RobotSpec, validate_joint  # noqa: E402

__all__ = ['JOINT_COUNTS', 'GEARS', 'make_robot', 'main']

JOINT_COUNTS = (1, 2, 6, 12)
GEARS = ('article_nominal', 'catalog_piecewise')
H = 1e-3
AMPLITUDE, FREQUENCY = 0.05, 1.0


def make_robot(gear: str, n: int) -> RobotSimulator:
    """Return a robot of ``n`` identical ``gear`` joints in CSP (position commands)."""
    values = validate_joint(preset(gear))
    joints = tuple(JointSpec(f'joint_{j + 1}', values, ('position',)) for j in range(n))
    return RobotSimulator(RobotSpec(f'{n}x{gear}', joints))


class _Case:
    """One configuration: its robot, its timing samples and its period counter."""

    def __init__(self, gear, n):
        self.gear, self.n = gear, n
        self.sim = make_robot(gear, n)
        self.phase = np.arange(n) * (2.0 * math.pi / max(n, 1))
        self.k = 0
        self.kernel_ns = []
        self.step_ns = []

    def _command(self):
        t = self.k * H
        self.sim.U[:, drive.U_POSITION] = AMPLITUDE * np.sin(
            2.0 * math.pi * FREQUENCY * t + self.phase)

    def block(self, periods):
        """Time ``periods`` kernel calls, then as many RobotSimulator.step calls."""
        s = self.sim
        for _ in range(periods):
            self._command()
            t0 = time.perf_counter_ns()
            kernel.advance_joints(s.X, s.P, s.D, s.S, s.U, s.L, H, s.stats, s.applied)
            self.kernel_ns.append(time.perf_counter_ns() - t0)
            s.time += H
            self.k += 1
        for _ in range(periods):
            self._command()
            t0 = time.perf_counter_ns()
            s.step(H)
            self.step_ns.append(time.perf_counter_ns() - t0)
            self.k += 1

    def substeps_per_joint_period(self):
        return self.sim.stats[:, 0].sum() / (self.n * self.k)


def measure(rounds, periods):
    """Run every case side by side; return the cases with their samples."""
    cases = [_Case(g, n) for g in GEARS for n in JOINT_COUNTS]
    for c in cases:                      # compile / load the cache, leave the transient
        c.block(200)
        c.kernel_ns.clear()
        c.step_ns.clear()
    for _ in range(rounds):
        for c in cases:
            c.block(periods)
    return cases


def main(argv=None):
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='fewer rounds (smoke test)')
    args = ap.parse_args(argv)
    rounds, periods = (5, 200) if args.quick else (20, 500)
    print(f'python {sys.version.split()[0]}, {os.cpu_count()} cores, '
          f'load average {os.getloadavg()[0]:.2f}; {rounds} rounds x {periods} periods '
          f'per configuration, h = {H * 1e3:g} ms, drive at 4 kHz')
    cases = measure(rounds, periods)
    one = {c.gear: np.median(c.kernel_ns) / 1e3 for c in cases if c.n == 1}
    print(f'\n{"gear":<18} {"joints":>6} {"µs/period":>10} {"p90":>7} {"µs/joint":>9} '
          f'{"ratio to n x 1":>15} {"RK4 sub/joint":>14} {"step() µs":>10}')
    worst = 0.0
    for c in cases:
        med = np.median(c.kernel_ns) / 1e3
        p90 = np.percentile(c.kernel_ns, 90) / 1e3
        ratio = med / (c.n * one[c.gear])
        worst = max(worst, ratio)
        print(f'{c.gear:<18} {c.n:>6} {med:10.2f} {p90:7.2f} {med / c.n:9.2f} '
              f'{ratio:15.3f} {c.substeps_per_joint_period():14.1f} '
              f'{np.median(c.step_ns) / 1e3:10.2f}')
    print(f'\nlinear or better (every ratio <= 1.05): {"met" if worst <= 1.05 else "MISSED"} '
          f'(largest ratio {worst:.3f})')


if __name__ == '__main__':
    main()
