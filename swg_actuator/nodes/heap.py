"""The recorder's C heap (glibc malloc) as figures: in use, kept free, mmapped.

analyzer_node adds them to its *recorder* status in ``/diagnostics`` (and so to its
own bag), so a long recording shows what its native memory does; bench/bench_soak.py
reads them back per minute.

What they showed, measured on 2026-12-15 on a 2-core machine:

* The recorder's resident memory follows its reader queues' high-water mark.  Fast
  DDS keeps a reader's sample memory pooled at the largest backlog it has seen (up to
  ``MAX_QUEUE`` samples per topic); in a 1-hour soak the heap in use was 44.0–44.7
  MiB at the end of every minute from 22 to 49 but one (46.5), and rose to 49.7 MiB in
  the one 16-s span in which the recorder fell up to 5.4 s behind, where it stayed.
* Its live heap does not grow with the peers that die: heaptrack showed 0.56 MiB
  more in use after 60 restarts of a peer than after 15.
* glibc's own remedies were tried and are not used: two arenas
  (``mallopt(M_ARENA_MAX, 2)``) with a ``malloc_trim(0)`` every 30 s (5.3 ms median)
  kept malloc's claim on the system within 0.9 MiB over 77 peer restarts, but in the
  hour the recorder's 99th-percentile lag behind the loop went from 20 to 269 ms and
  that 5.4-s backlog lost 1671 states.

Empty on a C library other than glibc ≥ 2.33 (no ``mallinfo2``).
"""

import ctypes
import ctypes.util
import time
from typing import Dict

__all__ = ['heap_bytes', 'heap_values', 'trim', 'HeapTrimmer', 'TRIM_EVERY_S']

#: Seconds between two trims of the recorder's heap.
TRIM_EVERY_S = 30.0


class _MallInfo2(ctypes.Structure):
    """``struct mallinfo2`` (glibc ≥ 2.33): every field a size_t, in bytes or counts."""

    _fields_ = [(n, ctypes.c_size_t) for n in (
        'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks',
        'uordblks', 'fordblks', 'keepcost')]


def _glibc(name, restype):
    """Return glibc's function ``name`` (ctypes), None where there is none."""
    try:
        fn = getattr(ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6'), name)
    except (OSError, AttributeError):
        return None
    fn.restype = restype
    return fn


_MALLINFO2 = _glibc('mallinfo2', _MallInfo2)
_MALLOC_TRIM = _glibc('malloc_trim', ctypes.c_int)


def heap_bytes() -> Dict[str, int]:
    """Return malloc's figures (bytes): ``in_use``, ``free`` (kept inside arenas), ``mmapped``.

    ``in_use + free`` is what malloc holds from the system besides its mmapped blocks.
    """
    if _MALLINFO2 is None:
        return {}
    m = _MALLINFO2()
    return {'in_use': int(m.uordblks), 'free': int(m.fordblks), 'mmapped': int(m.hblkhd)}


def heap_values() -> Dict[str, float]:
    """Return :func:`heap_bytes` as diagnostics values (MiB, 2 decimals)."""
    return {f'heap {k} MiB': round(v / 2**20, 2) for k, v in heap_bytes().items()}


def trim() -> bool:
    """Hand every arena's wholly free pages back to the system (glibc's malloc_trim, pad 0).

    glibc otherwise gives back only the top of the main heap: pages freed inside an
    arena (a thread's, or below a live block) stay resident.  Returns whether any
    memory was released (False where there is no glibc).
    """
    return bool(_MALLOC_TRIM(ctypes.c_size_t(0))) if _MALLOC_TRIM is not None else False


class HeapTrimmer:
    """Trim the heap every ``every_s`` seconds (steady clock) and report malloc's figures.

    :meth:`poll` is cheap when no trim is due; call it from a timer of the node's
    executor, never from a loop thread (a trim takes each arena's lock in turn).
    """

    def __init__(self, every_s: float = TRIM_EVERY_S, clock=time.monotonic):
        self._every = float(every_s)
        self._clock = clock
        self._next = clock() + self._every
        self.trims = 0
        self.last_ms = 0.0         # duration of the latest trim

    def poll(self) -> None:
        """Trim if due."""
        now = self._clock()
        if now < self._next:
            return
        self._next = now + self._every
        t0 = time.perf_counter()
        trim()
        self.last_ms = (time.perf_counter() - t0) * 1e3
        self.trims += 1

    def values(self) -> Dict[str, float]:
        """Return :func:`heap_values` with the trim count and the latest trim's ms."""
        out = heap_values()
        if out:
            out.update({'heap trims': self.trims, 'heap last trim ms': round(self.last_ms, 2)})
        return out
