"""Run every benchmark in bench/ one after the other (they share 2 cores; never in parallel)."""

from pathlib import Path
import subprocess
import sys

BENCHES = [
    ['bench_integrator.py'],
    ['bench_joints.py'],
    ['bench_sweep.py'],
    ['bench_loop.py', '--duration', '10'],
    ['bench_robot_loop.py', '--duration', '10'],
    ['bench_recorder.py', '--duration', '10', '--rates', '1000'],
    ['bench_soak.py', '--duration', '600'],
    ['bench_removal.py', '--cycles', '18'],
]


def main() -> int:
    """Run each benchmark; return the number that failed."""
    here = Path(__file__).resolve().parent
    failed = 0
    for cmd in BENCHES:
        print(f'\n=== {" ".join(cmd)} ===', flush=True)
        failed += subprocess.call([sys.executable, str(here / cmd[0]), *cmd[1:]]) != 0
    return failed


if __name__ == '__main__':
    sys.exit(main())
