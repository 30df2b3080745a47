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
for b in blocks:
    ctypes.memset(b, 1, 65536)       # resident, as samples written into are
out.append(heap.heap_bytes())
for b in blocks[:-1]:
    libc.free(b)
out.append(heap.heap_bytes())
def anon():
    for line in open('/proc/self/status'):
        if line.startswith('RssAnon:'):
            return int(line.split()[1]) * 1024
before = anon()
released = heap.trim()
out.append({'anon_before': before, 'anon_after': anon(), 'released': int(released)})
print(json.dumps(out))
'''


def test_heap_figures_follow_the_allocations():
    run = subprocess.run([sys.executable, '-c', _SCRIPT], capture_output=True, text=True,
                         timeout=60, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
    start, held, freed, trimmed = ({k: v / 2**20 for k, v in d.items()}
                                   for d in json.loads(run.stdout))
    assert held['in_use'] - start['in_use'] == pytest.approx(200.0, abs=2.0)
    assert freed['in_use'] - start['in_use'] == pytest.approx(0.0, abs=2.0)
    assert freed['free'] - start['free'] == pytest.approx(200.0, abs=2.0)   # kept, not returned
    # the trim hands the freed pages inside the heap back: resident memory drops by them
    assert trimmed['released'] > 0
    assert trimmed['anon_before'] - trimmed['anon_after'] == pytest.approx(200.0, abs=10.0)


def test_the_trimmer_trims_when_due_and_reports_it():
    now = [0.0]
    keeper = heap.HeapTrimmer(every_s=30.0, clock=lambda: now[0])
    keeper.poll()
    assert keeper.trims == 0                          # not due yet
    now[0] = 30.0
    keeper.poll()
    keeper.poll()                                     # due once, then 30 s later again
    assert keeper.trims == 1
    now[0] = 59.0
    keeper.poll()
    assert keeper.trims == 1
    now[0] = 60.5
    keeper.poll()
    values = keeper.values()
    assert values['heap trims'] == 2 and values['heap last trim ms'] >= 0.0
    assert {'heap in_use MiB', 'heap free MiB', 'heap mmapped MiB'} <= set(values)


def test_heap_values_are_the_figures_in_mib():
    values = heap.heap_values()
    assert set(values) == {'heap in_use MiB', 'heap free MiB', 'heap mmapped MiB'}
    assert 0.5 < values['heap in_use MiB'] < 10_000.0
