"""The machine witness: a stall of its process is seen, with its length and time."""

import os
import signal
import time

from swg_actuator.loop.witness import MachineWitness, read_stalls


def test_a_stopped_witness_reports_the_stall_with_its_length(tmp_path):
    # SIGSTOP for 150 ms stands for a freeze of the machine (what the witness is for)
    with MachineWitness(path=str(tmp_path / 'w.txt')) as w:
        deadline = time.monotonic() + 60.0
        while not w.ready() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert w.ready(), 'the witness did not start'
        time.sleep(0.05)
        t0 = time.time_ns()
        os.kill(w._proc.pid, signal.SIGSTOP)
        time.sleep(0.15)
        os.kill(w._proc.pid, signal.SIGCONT)
        deadline = time.monotonic() + 30.0
        while not [s for s in w.stalls() if s[1] > 100e6] and time.monotonic() < deadline:
            time.sleep(0.05)
    long = [s for s in w.stalls() if s[1] > 100e6]
    assert long, w.stalls()
    end, length = long[0]
    assert 140e6 <= length < 2e9
    assert t0 < end < t0 + 2_000_000_000
    assert w.worst_ms() >= 140.0
    assert (end, length) in read_stalls(w.path)     # the file holds what was reported


def test_unreadable_lines_are_skipped(tmp_path):
    p = tmp_path / 'w.txt'
    p.write_text('1797000000000000000 5000000\nTraceback (most recent call last):\n12 x\n')
    assert read_stalls(p) == [(1797000000000000000, 5000000)]
