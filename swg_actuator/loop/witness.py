"""What the machine did to every process: a bare sleep loop in a process of its own (no ROS).

A real-time loop that wakes late cannot tell on its own whether something it depends
on held it (a lock, the interpreter lock, a middleware call) or the whole machine
stopped.  :class:`MachineWitness` runs :data:`SCRIPT`, a process that only sleeps
1 ms at a time and prints each wake-up more than 2 ms late as ``<system ns> <late
ns>``: a stall it shares happened to every process.  The 2-core test machine freezes
every 120 s, for up to 196 ms, longer than sim_node's ``max_catch_up`` (0.1 s): 28
freezes above 50 ms in a 1-hour soak,
measured on 2026-12-15 on a 2-core machine.  A run that must not slip checks the
witness first.

Use::

    with MachineWitness() as w:
        run_the_loop()
    if w.worst_ms() > 50.0:
        ...                 # the whole machine stopped during the run
"""

import subprocess
import sys
import tempfile
import time
from typing import List, Tuple

__all__ = ['SCRIPT', 'MachineWitness', 'read_stalls']

#: The witness: 1 ms sleeps; a wake-up more than 2 ms late is printed (system ns, ns late),
#: after a first line ``ready``.
SCRIPT = '''
import time
print('ready', flush=True)
last = time.monotonic_ns()
while True:
    time.sleep(0.001)
    now = time.monotonic_ns()
    if now - last > 3_000_000:
        print(time.time_ns(), now - last - 1_000_000, flush=True)
    last = now
'''


def read_stalls(path) -> List[Tuple[int, int]]:
    """Return the witness's stalls from its output file as (end, length) ns pairs."""
    rows = []
    with open(path, encoding='ascii', errors='replace') as f:
        for line in f:
            parts = line.split()
            if len(parts) == 2 and parts[0].isdigit() and parts[1].isdigit():
                rows.append((int(parts[0]), int(parts[1])))
    return rows


class MachineWitness:
    """Run the witness process while the ``with`` block runs; its stalls afterwards.

    Parameters
    ----------
    path : str, optional
        Where the witness writes (default: a temporary file, removed with the object).
    """

    def __init__(self, path=None):
        self._tmp = None if path else tempfile.NamedTemporaryFile(
            'w', prefix='swg_witness_', suffix='.txt')
        self.path = path or self._tmp.name
        self._out = None
        self._proc = None
        self.start_ns = 0

    def start(self) -> 'MachineWitness':
        """Start the witness process."""
        self._out = open(self.path, 'w')
        self._proc = subprocess.Popen([sys.executable, '-c', SCRIPT], stdout=self._out)
        self.start_ns = time.time_ns()
        return self

    def stop(self) -> None:
        """Stop it (its output stays readable)."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            self._out.close()
            self._proc = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False

    def ready(self) -> bool:
        """Return True once the witness runs its loop."""
        with open(self.path, encoding='ascii', errors='replace') as f:
            return f.readline().startswith('ready')

    def stalls(self) -> List[Tuple[int, int]]:
        """Return (end, length) ns of every stall the witness saw in the block."""
        return [s for s in read_stalls(self.path) if s[0] >= self.start_ns]

    def worst_ms(self) -> float:
        """Return the longest stall (ms; 0 if none)."""
        return max((n for _, n in self.stalls()), default=0) * 1e-6
