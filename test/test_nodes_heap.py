"""The recorder's heap measures (swg_actuator.nodes.heap), each checked in a fresh process.

Malloc's state is per process and cannot be undone, so every case runs its own
interpreter; each has a control (the same work without the measure) that shows the
effect the measure is checked for.
"""

from pathlib import Path
import subprocess
import sys

import pytest

from swg_actuator.nodes import heap

pytestmark = pytest.mark.skipif(not heap.heap_bytes(), reason='glibc >= 2.33 only')

# Eight threads allocate at once; malloc_stats() prints one "Arena n:" line per arena.
_ARENAS = '''
import ctypes, sys, threading
from swg_actuator.nodes import heap
if sys.argv[1] == 'capped':
    assert heap.limit_arenas(2, env={}) == 'malloc arenas capped at 2'
libc = ctypes.CDLL('libc.so.6')
libc.malloc.restype = ctypes.c_void_p
start = threading.Barrier(8)
held = []
def work():
    start.wait()
    held.extend(libc.malloc(1000) for _ in range(2000))
threads = [threading.Thread(target=work) for _ in range(8)]
for t in threads:
    t.start()
for t in threads:
    t.join()
libc.malloc_stats()
'''

# 200 MiB in 64 KiB blocks (below the mmap threshold: from the arena), all freed but
# the last, which keeps the heap's top from shrinking on its own.
_TRIM = '''
import ctypes, sys
from swg_actuator.nodes import heap
libc = ctypes.CDLL('libc.so.6')
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.mallopt(-1, 256 * 1024)       # M_TRIM_THRESHOLD: fixed, as it adapts to frees
def anon():
    return int([l.split()[1] for l in open('/proc/self/status')
                if l.startswith('RssAnon')][0]) / 1024
blocks = [libc.malloc(65536) for _ in range(3200)]
for b in blocks:
    ctypes.memset(b, 1, 65536)
for b in blocks[:-1]:
    libc.free(b)
before = anon()
done = heap.trim() if sys.argv[1] == 'trim' else False
print(before, anon(), done, heap.heap_bytes()['free'] / 2**20)
'''


def _run(script, arg):
    out = subprocess.run([sys.executable, '-c', script, arg], capture_output=True, text=True,
                         timeout=60, cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    return out


@pytest.mark.parametrize('mode', ['capped', 'default'])
def test_limit_arenas_caps_the_arenas_threads_get(mode):
    arenas = _run(_ARENAS, mode).stderr.count('Arena ')
    if mode == 'capped':
        assert arenas == 2, arenas
    else:
        assert arenas > 2, arenas       # the control: glibc's own cap is 8 per core


def test_limit_arenas_leaves_the_users_choice():
    assert heap.limit_arenas(2, env={'MALLOC_ARENA_MAX': '4'}) is None
    assert heap.limit_arenas(2, env={'GLIBC_TUNABLES': 'glibc.malloc.arena_max=4'}) is None


@pytest.mark.parametrize('mode', ['trim', 'control'])
def test_trim_hands_free_pages_back(mode):
    before, after, done, free_mib = _run(_TRIM, mode).stdout.split()
    before, after = float(before), float(after)
    assert before > 190.0                 # the freed blocks are still resident
    assert float(free_mib) > 190.0        # ... and counted as free inside the arena
    if mode == 'trim':
        assert done == 'True'
        assert before - after > 190.0, (before, after)
    else:
        assert before - after < 1.0, (before, after)


def test_heap_keeper_trims_when_due_and_reports():
    now = [100.0]
    keeper = heap.HeapKeeper(every_s=30.0, clock=lambda: now[0])
    keeper.poll()
    assert keeper.trims == 0
    now[0] = 130.0
    keeper.poll()
    keeper.poll()                           # not due again until 160 s
    assert keeper.trims == 1
    values = keeper.values()
    assert values['heap trims'] == 1
    assert values['heap in_use MiB'] > 0.0
    assert set(values) == {'heap in_use MiB', 'heap free MiB', 'heap mmapped MiB',
                           'heap trims', 'heap last trim ms'}
