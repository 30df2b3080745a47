"""Run many variants through a ``concurrent.futures`` executor and collect a table.

Each work item is ``(gear values, TestCondition)`` and the work function is
:func:`swg_actuator.study.figures.evaluate`, a pure function, so any executor
with ``submit`` works: the default :class:`~concurrent.futures.ProcessPoolExecutor`,
a thread pool, or a Dask/Ray ``concurrent.futures`` adapter passed from Python.
Items are submitted in chunks (one future per chunk) to keep the per-item
overhead of a process pool small compared with a ~10 ms simulation.
"""

from concurrent.futures import as_completed, Executor, ProcessPoolExecutor
import csv
from dataclasses import dataclass, field
import math
import os
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

from swg_actuator.study.figures import evaluate, FIGURE_UNITS, RunFigures, RunResult
from swg_actuator.study.figures import TestCondition
from swg_actuator.study.variants import Variant

#: Below this many variants the default is to run in-process (see run_variants).
_AUTO_PARALLEL = 16

__all__ = ['SweepResult', 'run_variants', 'test_for', 'format_value', 'single_thread_blas']


def test_for(variant: Variant, test: TestCondition) -> TestCondition:
    """The test of one variant: controller and excitation overrides applied."""
    kw = {}
    if variant.controller:
        ctrl = dict(test.controller)
        ctrl.update(variant.controller)
        kw['controller'] = ctrl
    kw.update(variant.test)
    return test.with_overrides(**kw) if kw else test


def single_thread_blas() -> bool:
    """Limit the already-loaded OpenBLAS of this process to one thread.

    Why: the pool already runs one simulation per core; the least-squares
    fits of the analysis (a few thousand rows, ≤ 21 columns) gain nothing
    from BLAS threads, and N processes × N BLAS threads on N cores made a
    sweep 2–3× slower (measured).  ``OPENBLAS_NUM_THREADS`` only works before
    numpy is imported, so this calls ``*openblas_set_num_threads*`` of every
    loaded OpenBLAS through ctypes (Linux: found via /proc/self/maps).

    Returns
    -------
    bool
        True if at least one OpenBLAS was limited.
    """
    import ctypes
    done = False
    try:
        with open('/proc/self/maps') as fh:
            libs = {line.split()[-1] for line in fh
                    if 'openblas' in line.lower() and '.so' in line}
    except OSError:
        return False
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ('scipy_openblas_set_num_threads64_', 'scipy_openblas_set_num_threads',
                    'openblas_set_num_threads64_', 'openblas_set_num_threads'):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn(1)
                done = True
                break
    return done


def _run_chunk(items):
    """Evaluate a list of (values, test, keep_trace) items (top level: picklable)."""
    return [evaluate(v, t, keep) for v, t, keep in items]


@dataclass
class SweepResult:
    """Variants, their figures and traces, and the test they ran under.

    Attributes
    ----------
    variants : list of Variant
    results : list of RunResult
    test : TestCondition
    wall_s : float
        Wall time of the whole sweep (s).
    workers : int
        Number of worker processes used (1 = serial, 0 = external executor).
    """

    variants: List[Variant]
    results: List[RunResult]
    test: TestCondition
    wall_s: float = 0.0
    workers: int = 1
    columns: Sequence[str] = field(default_factory=tuple)

    @property
    def varied(self) -> List[str]:
        """Names of the varied parameters (label columns)."""
        names: List[str] = []
        for v in self.variants:
            for k in v.label:
                if k not in names:
                    names.append(k)
        return names

    def figure_columns(self) -> List[str]:
        """Figure columns that hold at least one finite value (or ``columns`` if set)."""
        if self.columns:
            return list(self.columns)
        cols = []
        for name in RunFigures.names():
            if name in ('wall_s',):
                continue
            if any(_finite(getattr(r.figures, name)) for r in self.results):
                cols.append(name)
        return cols

    def rows(self) -> List[Dict[str, Any]]:
        """One dict per variant: varied values then figures."""
        out = []
        cols = self.figure_columns()
        for v, r in zip(self.variants, self.results):
            row = {k: v.label.get(k) for k in self.varied}
            row.update({c: getattr(r.figures, c) for c in cols})
            out.append(row)
        return out

    def column(self, name: str) -> List[Any]:
        """Return one column over the variants: a varied parameter or a figure."""
        return [row[name] for row in self.rows()]

    def _header(self) -> List[str]:
        return self.varied + [f'{c} ({FIGURE_UNITS[c]})' if FIGURE_UNITS.get(c) else c
                              for c in self.figure_columns()]

    def to_csv(self, path: str) -> None:
        """Write the table as CSV (full precision, empty cell for NaN)."""
        with open(path, 'w', newline='') as fh:
            w = csv.writer(fh)
            w.writerow(self._header())
            for row in self.rows():
                w.writerow(['' if isinstance(x, float) and not math.isfinite(x) else x
                            for x in row.values()])

    def to_markdown(self, title: str = '') -> str:
        """Markdown table with the test condition stated above it."""
        lines = []
        if title:
            lines += [f'### {title}', '']
        lines += [f'Test condition: {self.test.describe()}.', '']
        head = self._header()
        lines.append('| ' + ' | '.join(head) + ' |')
        lines.append('|' + '---|' * len(head))
        for row in self.rows():
            lines.append('| ' + ' | '.join(format_value(x) for x in row.values()) + ' |')
        return '\n'.join(lines) + '\n'

    def to_text(self) -> str:
        """Aligned plain-text table for the terminal."""
        head = self._header()
        body = [[format_value(x) for x in row.values()] for row in self.rows()]
        widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h)
                  for i, h in enumerate(head)]
        fmt = '  '.join('{:>%d}' % w for w in widths)
        lines = [fmt.format(*head)] + [fmt.format(*r) for r in body]
        return '\n'.join(lines)

    def simulated_seconds(self) -> float:
        """Total simulated time of all runs (s)."""
        return float(sum(r.figures.simulated_s for r in self.results))


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def format_value(x: Any) -> str:
    """Table cell text: 4 significant digits, '–' for NaN/None."""
    if x is None:
        return '–'
    if isinstance(x, bool):
        return 'yes' if x else 'no'
    if isinstance(x, float):
        if not math.isfinite(x):
            return '–'
        if x == 0.0:
            return '0'
        return f'{x:.4g}'
    return str(x)


def run_variants(variants: Sequence[Variant], test: TestCondition,
                 executor: Optional[Executor] = None, workers: Optional[int] = None,
                 progress: bool = False, keep_trace: bool = True,
                 chunksize: Optional[int] = None, desc: str = 'sweep') -> SweepResult:
    """Evaluate every variant under ``test`` (in parallel) and return the table.

    Parameters
    ----------
    variants : sequence of Variant
        Validated parameter sets (:func:`swg_actuator.study.variants.expand`).
    test : TestCondition
        Test template; each variant's controller/excitation overrides are applied.
    executor : concurrent.futures.Executor, optional
        Where chunks run.  If None, a ProcessPoolExecutor with ``workers``
        processes is created (serial in-process when ``workers`` is 1 or there
        is a single variant).
    workers : int, optional
        Process count for the default executor.  Default: ``os.cpu_count()``
        for 16 variants or more, else 1 -- a fresh worker process costs about
        1.5 s (imports and loading the compiled kernels), more than a dozen
        ~20 ms simulations.
    progress : bool
        Show a tqdm progress bar on stderr.
    keep_trace : bool
        Keep decimated traces for the step-overlay plot.
    chunksize : int, optional
        Items per future; default about 4 chunks per worker, at most 50.
    """
    items = [(v.gear, test_for(v, test), keep_trace) for v in variants]
    n = len(items)
    if workers is None:
        nw = (os.cpu_count() or 1) if n >= _AUTO_PARALLEL else 1
    else:
        nw = workers
    if nw < 1:
        raise ValueError(f'workers = {nw} refused: must be >= 1')
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, desc=desc, unit='run', file=sys.stderr, leave=False)
    t0 = time.perf_counter()
    own = None
    used = 0
    if executor is None and (nw == 1 or n <= 1):
        results = []
        for it in items:
            results.append(evaluate(*it))
            if bar is not None:
                bar.update(1)
        used = 1
    else:
        if executor is None:
            own = executor = ProcessPoolExecutor(max_workers=min(nw, n),
                                                 initializer=single_thread_blas)
            used = min(nw, n)
        size = chunksize or max(1, min(50, math.ceil(n / (4 * max(nw, 1)))))
        chunks = [items[k:k + size] for k in range(0, n, size)]
        try:
            futures = {executor.submit(_run_chunk, c): k for k, c in enumerate(chunks)}
            done: Dict[int, List[RunResult]] = {}
            for fut in as_completed(futures):
                k = futures[fut]
                done[k] = fut.result()
                if bar is not None:
                    bar.update(len(done[k]))
        finally:
            if own is not None:
                own.shutdown()
        results = [r for k in range(len(chunks)) for r in done[k]]
    if bar is not None:
        bar.close()
    return SweepResult(list(variants), results, test, time.perf_counter() - t0, used)
