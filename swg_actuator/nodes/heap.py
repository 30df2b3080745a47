"""The recorder's C heap (glibc malloc) as figures: in use, kept free, mmapped.

analyzer_node adds them to its *recorder* status in ``/diagnostics`` (and so to its
own bag), so a long recording shows what its native memory does; bench/bench_soak.py
reads them back per minute.

What they showed, measured on 2026-12-15 on a 2-core machine:

* The recorder's resident memory followed its reader queues' high-water mark.  Fast
  DDS kept a reader's sample memory pooled at the largest backlog it had seen (up to
  ``MAX_QUEUE`` samples per topic); in a 1-hour soak the heap in use was 44.0–44.7
  MiB at the end of every minute from 22 to 49 but one (46.5), and rose to 49.7 MiB in
  the one 16-s span in which the recorder fell up to 5.4 s behind, where it stayed.
  The recorder's readers now hold ``RECORD_DEPTH`` samples from their creation
  (``swg_actuator/nodes/fastdds.py``), so a backlog up to that depth adds only the
  payload bytes of slots used for the first time.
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
from typing import Dict

__all__ = ['heap_bytes', 'heap_values']


class _MallInfo2(ctypes.Structure):
    """``struct mallinfo2`` (glibc ≥ 2.33): every field a size_t, in bytes or counts."""

    _fields_ = [(n, ctypes.c_size_t) for n in (
        'arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks',
        'uordblks', 'fordblks', 'keepcost')]


def _mallinfo2():
    """Return glibc's ``mallinfo2`` as a ctypes function, None where there is none."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
        fn = libc.mallinfo2
    except (OSError, AttributeError):
        return None
    fn.restype = _MallInfo2
    return fn


_MALLINFO2 = _mallinfo2()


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
