"""Benchmark: a 1000-variant sweep on 2 worker processes.

Run::

    .venv/bin/python bench/bench_sweep.py [--workers 2] [--variants 1000]

Varies backlash × damping × temperature (10 × 10 × 10 by default) under the
article's sine test (0.05 rad at 1 Hz, default controller, 5.2 s simulated per
run) and prints variants per wall second and simulated seconds per wall second.
Worker start-up (imports, loading the compiled kernels) is included.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from swg_actuator.study.article import SINE  # noqa: E402
from swg_actuator.study.runner import run_variants  # noqa: E402
from swg_actuator.study.variants import expand, parse_vary  # noqa: E402


def main():
    """Run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--variants', type=int, default=1000,
                    help='rounded to a cube n³ of backlash × damping × temperature')
    args = ap.parse_args()
    from swg_actuator.study.runner import single_thread_blas
    single_thread_blas()
    n = max(2, round(args.variants ** (1.0 / 3.0)))
    variants = expand([parse_vary(f'gear.backlash=0:0.005:{n}'),
                       parse_vary(f'damping=0.5:5:{n}'),
                       parse_vary(f'temperature=-40:70:{n}')])
    t0 = time.perf_counter()
    res = run_variants(variants, SINE, workers=args.workers, keep_trace=False, progress=True)
    wall = time.perf_counter() - t0
    sim = res.simulated_seconds()
    print(f'{len(variants)} variants on {args.workers} workers: {wall:.2f} s wall, '
          f'{len(variants) / wall:.1f} variants/s, {sim:.0f} s simulated, '
          f'{sim / wall:.0f} simulated s per wall s')


if __name__ == '__main__':
    main()
