"""The recorder's malloc figures (swg_actuator.nodes.heap) against what a process did.

Malloc's state is per process, so the case runs its own interpreter and allocates
through malloc itself: 200 MiB in 64 KiB blocks (below the mmap threshold, so from the
arena), then frees all but the last, which keeps the top of the heap from shrinking.
"""

import json
from pathlib import Path
import subprocess
import sys

import pytest

from swg_actuator.nodes import heap

pytestmark = pytest.mark.skipif(not heap.heap_bytes(), reason='glibc >= 2.33 only')

_SCRIPT = '''
import ctypes, json
from swg_actuator.nodes import heap
libc = ctypes.CDLL('libc.so.6')
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.mallopt(-1, 256 * 1024)     # M_TRIM_THRESHOLD fixed (it adapts to frees otherwise)
libc.mallopt(-3, 1024 * 1024)    # M_MMAP_THRESHOLD fixed: 64 KiB blocks from the arena
out = [heap.heap_bytes()]
blocks = [libc.malloc(65536) for _ in range(3200)]
out.append(heap.heap_bytes())
for b in blocks[:-1]:
    libc.free(b)
out.append(heap.heap_bytes())
print(json.dumps(out))
'''


def test_heap_figures_follow_the_allocations():
    run = subprocess.run([sys.executable, '-c', _SCRIPT], capture_output=True, text=True,
                         timeout=60, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
    start, held, freed = ({k: v / 2**20 for k, v in d.items()} for d in json.loads(run.stdout))
    assert held['in_use'] - start['in_use'] == pytest.approx(200.0, abs=2.0)
    assert freed['in_use'] - start['in_use'] == pytest.approx(0.0, abs=2.0)
    assert freed['free'] - start['free'] == pytest.approx(200.0, abs=2.0)   # kept, not returned


def test_heap_values_are_the_figures_in_mib():
    values = heap.heap_values()
    assert set(values) == {'heap in_use MiB', 'heap free MiB', 'heap mmapped MiB'}
    assert 0.5 < values['heap in_use MiB'] < 10_000.0
