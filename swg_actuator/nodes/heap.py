"""The recorder's C heap (glibc malloc): two arenas, free pages handed back, its figures.

Why.  A recorder that runs for hours beside the loop while other readers die and
restart (bench/bench_soak.py: one SIGKILLed every 30 s) grew its resident memory by
2.7–5 MiB/h, in native memory: its Python heap stayed flat (tracemalloc), and the live
heap did not grow with the deaths either (heaptrack: 0.56 MiB more live after 60
restarts of a peer than after 15).  What grew was free space inside malloc's arenas.
Each death and restart makes the middleware's threads allocate a burst of discovery
data (proxies of the peer's ~40 endpoints) and free it 20 s later, interleaved with
the long-lived samples of six 1 kHz topics; glibc gives each contending thread an
arena of its own (up to 8 per core) and keeps pages freed inside an arena resident.
Two measures, both glibc's own:

* :func:`limit_arenas` (``mallopt(M_ARENA_MAX, 2)``) before any thread starts: the
  middleware's threads share two arenas instead of filling up to sixteen;
* :func:`trim` (``malloc_trim(0)``) now and then: every arena's wholly free pages go
  back to the system (``madvise(MADV_DONTNEED)``), not only the top of the main heap.

In a churn test (a peer killed every ~10 s, 35 minutes), the recorder with both kept
its RSS flat where the plain one kept rising: figures in docs/analysis.md, measured
on 2026-12-15 on a 2-core machine.

Nothing is done on a C library other than glibc, or when the user chose the arena
count (``MALLOC_ARENA_MAX`` or a ``glibc.malloc.arena_max`` tunable).  Dask's
nanny sets ``MALLOC_TRIM_THRESHOLD_`` for its workers for the same reason.
"""

import ctypes
import ctypes.util
import os
import time
from typing import Dict, Optional

__all__ = ['limit_arenas', 'trim', 'heap_bytes', 'HeapKeeper', 'ARENAS', 'TRIM_EVERY_S']

#: Arenas the recorder's threads share (glibc's default cap is 8 per core).
ARENAS = 2
#: Seconds between two trims of the recorder's heap.
TRIM_EVERY_S = 30.0
_M_ARENA_MAX = -8          # <malloc.h>


class _MallInfo2(ctypes.Structure):
    """``struct mallinfo2`` (glibc ≥ 2.33): every field a size_t, in bytes or counts."""

    _fields_ = [(n, ctypes.c_size_t) for n in (
        'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks',
        'uordblks', 'fordblks', 'keepcost')]


def _glibc():
    """Return glibc as a ctypes library, None on another C library."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
    except (OSError, AttributeError):
        return None
    return libc


_LIBC = _glibc()


def limit_arenas(arenas: int = ARENAS, env=None) -> Optional[str]:
    """Cap malloc's arenas at ``arenas``; return what was done (None: nothing).

    Call before the first thread starts: threads that already have an arena keep it.
    """
    env = os.environ if env is None else env
    if _LIBC is None:
        return None
    if 'MALLOC_ARENA_MAX' in env or 'arena_max' in env.get('GLIBC_TUNABLES', ''):
        return None                        # the user's choice
    if not _LIBC.mallopt(_M_ARENA_MAX, int(arenas)):
        return None
    return f'malloc arenas capped at {arenas}'


def trim() -> bool:
    """Return every arena's wholly free pages to the system; True if any were."""
    return bool(_LIBC is not None and _LIBC.malloc_trim(0))


def heap_bytes() -> Dict[str, int]:
    """Return malloc's figures (bytes): ``in_use``, ``free`` (kept inside arenas), ``mmapped``.

    Empty on a C library other than glibc ≥ 2.33 (no ``mallinfo2``).
    """
    fn = getattr(_LIBC, 'mallinfo2', None) if _LIBC is not None else None
    if fn is None:
        return {}
    fn.restype = _MallInfo2
    m = fn()
    return {'in_use': int(m.uordblks), 'free': int(m.fordblks), 'mmapped': int(m.hblkhd)}


class HeapKeeper:
    """Trim the heap every ``every_s`` seconds (steady clock) and report malloc's figures.

    :meth:`poll` is cheap when no trim is due; call it from a timer of the node's
    executor (a trim takes each arena's lock in turn, so not from a loop thread).
    """

    def __init__(self, every_s: float = TRIM_EVERY_S, clock=time.monotonic):
        self._every = float(every_s)
        self._clock = clock
        self._next = clock() + self._every
        self.trims = 0
        self.released = 0          # trims that handed pages back
        self.last_ms = 0.0         # duration of the latest trim

    def poll(self):
        """Trim if due."""
        now = self._clock()
        if now < self._next:
            return
        self._next = now + self._every
        t0 = time.perf_counter()
        self.released += trim()
        self.last_ms = (time.perf_counter() - t0) * 1e3
        self.trims += 1

    def values(self) -> Dict[str, float]:
        """Return diagnostics values: heap in use, kept free, mmapped (MiB); trims."""
        b = heap_bytes()
        if not b:
            return {}
        return {'heap in_use MiB': round(b['in_use'] / 2**20, 2),
                'heap free MiB': round(b['free'] / 2**20, 2),
                'heap mmapped MiB': round(b['mmapped'] / 2**20, 2),
                'heap trims': self.trims, 'heap last trim ms': round(self.last_ms, 2)}
