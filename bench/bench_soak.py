"""Soak of the live loop while a recording reader is killed every 30 s.

Starts sim_node (1 kHz; ``--rate``), controller_node, setpoint_node and two recording analyzers as
real processes in an isolated domain (as bench/bench_loop.py does) and runs for
``--duration`` s (default 600; ``--duration 3600`` for the 1-hour soak):

* ``analyzer_long`` records the whole soak and is never killed; its bag is split into
  files every ``--split-duration`` s (``max_bag_duration``, as rosbag2's
  ``--max-bag-duration``), so its memory slope is the recorder's own, not start-up;
* ``analyzer_killed`` is SIGKILLed every ``--kill-every`` s and started again, on a new
  bag, ``--restart-delay`` s later (so that the window right after a death holds the
  death only, not the start-up of the next process).

Reports:

* memory slope per node (MiB/h, least-squares fit of RSS samples from /proc, every 5 s;
  after the first ``--warmup`` s, so the fit is of the level, not of the start-up), the
  RSS curve of analyzer_long per minute, and CPU per node (share of one core);
* whether analyzer_long's memory levels off: its RSS and anonymous memory
  (``RssAnon``: heaps and stacks, no mapped libraries) fitted over each half of the
  soak, and its malloc figures per minute (heap in use and kept free, from its own
  /diagnostics in its bag: swg_actuator/nodes/heap.py);
* recorder loss per bag: the joint_states the sim published over the bag's span (header
  stamps taken by an independent probe) that the bag (after ``recover`` for a killed
  one) does not hold (a span the sim skipped after a slip is not counted), and the
  recorder's own ``missing_in_gaps`` count from metadata.yaml (custom_data; for a
  killed analyzer ``recover`` takes the counts stored with the last chunk on disk)
  beside it;
* writers that stopped: loop topics of the long-lived bag with fewer than 90 % of its
  joint_states, killed bags with joint_states but none of another loop topic, and
  nodes that did not exit within 10 s of the final SIGINT ("hung");
* the sim's stalls, from the DDS source timestamps of its own joint_states (taken when
  sim_node's loop thread writes; a probe's receive times would add the probe's own
  scheduling): the period between consecutive writes.  The stall attributable to a
  reader's death is the worst period in the ``--window`` s after each kill, compared
  with the worst period in a window of the same length in the middle of each cycle
  (no kill, no start-up near it): machine noise shows in both.  A dead reader reaches
  the sim a second time when its lease runs out and the sim's writers drop it: the
  probe watches the graph for that moment and the window after it counts as a death's
  too.  Noise is not tied to the kill cycle, a death's effect is: the profile of the
  worst period per second since the latest kill shows which.  The worst period and
  the 99th percentile are taken over the soak's span (start-up and shutdown left out),
  with the time the worst one ended; steps of the system clock against the monotonic
  clock (> 1 ms, sampled every 20 ms) are listed, as the source timestamps follow the
  system clock.

Run: ``.venv/bin/python bench/bench_soak.py --duration 600``
"""

import argparse
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import rclpy
from rclpy.context import Context
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swg_actuator.bag.reader import BagError, BagReader  # noqa: E402
from swg_actuator.bag.recording import header_stamp_ns  # noqa: E402
from swg_actuator.bag.recover import main as recover  # noqa: E402
from swg_actuator.nodes.fastdds import configure_fastdds  # noqa: E402
from swg_actuator.loop.witness import MachineWitness  # noqa: E402
from swg_actuator.nodes.recorder_loop import RecorderLoop  # noqa: E402
from swg_actuator.nodes.node_parameters import SIM_NODE_SCHEMA  # noqa: E402

__all__ = ['main', 'run', 'stall_figures', 'silent_topics', 'LOOP_TOPICS']

_PAGE = os.sysconf('SC_PAGE_SIZE')
_TICK = os.sysconf('SC_CLK_TCK')


def _rss_mib(pid):
    try:
        with open(f'/proc/{pid}/statm') as f:
            return int(f.read().split()[1]) * _PAGE / 2**20
    except OSError:
        return float('nan')


def _anon_mib(pid):
    """Anonymous resident memory (MiB): the heaps and stacks, without mapped libraries."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('RssAnon:'):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float('nan')


def _cpu_s(pid):
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK
    except OSError:
        return float('nan')


def _start(module, args, env, log):
    cmd = [sys.executable, '-m', f'swg_actuator.nodes.{module}', '--ros-args',
           '--log-level', 'warn', *args]
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def isolated_run(out_dir, prefix, domain_offset=1):
    """Give this process and its children a ROS domain of their own; open the node log.

    The domain is ``pid % 100 + domain_offset``, discovery on localhost; the nodes'
    output goes to ``nodes.log`` in ``out_dir`` (a new temporary directory named
    ``prefix*`` when None).  Returns (domain, the children's environment, the
    directory, the open log).
    """
    domain = (os.getpid() % 100) + domain_offset
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(ROOT))
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = Path(out_dir or tempfile.mkdtemp(prefix=prefix))
    out.mkdir(parents=True, exist_ok=True)
    return domain, env, out, open(out / 'nodes.log', 'ab')


def _slope_mib_per_h(samples, t_from=0.0):
    pts = [(t, m) for t, m in samples if t >= t_from and m == m]
    if len(pts) < 3:
        return float('nan')
    t, m = np.array(pts).T
    return float(np.polyfit(t, m, 1)[0] * 3600.0)


def _quiet_recover(bag):
    with open(os.devnull, 'w') as null:
        old, sys.stdout = sys.stdout, null
        try:
            recover([str(bag)])
        finally:
            sys.stdout = old


def _read_states(bag):
    """Return (BagReader, header stamps of its joint_states) of a bag; None if no file."""
    if next(bag.glob('*.mcap'), None) is None:
        return None

    def read():
        r = BagReader(bag)
        return r, [header_stamp_ns(m.data)
                   for m in r.messages(['/joint_states'], decode=False)]
    try:
        return read()
    except Exception:  # noqa: BLE001 - killed: no footer; salvage it
        _quiet_recover(bag)
        return read()


def _bag_loss(bag, published, got=False):
    """Return the bag's joint_states against what the sim published over its span.

    ``published`` is the sorted array of header stamps the probe received (the sim's
    states, its slips included: a span the sim skipped is not missing from the bag).
    ``got``: the bag's :func:`_read_states`, if already read.
    """
    if got is False:
        got = _read_states(bag)
    if got is None:
        return None
    r, stamps = got
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    custom = meta.get('custom_data') or {}
    rec = custom.get('recorder./joint_states.missing_in_gaps')
    counts = {t['topic_metadata']['name']: int(t['message_count'])
              for t in meta.get('topics_with_message_count') or []}
    if not stamps:
        # no state at all: every state the sim published while the bag was recorded
        # (its log-time span) is missing, not "nothing to compare"
        t0 = int(meta['starting_time']['nanoseconds_since_epoch'])
        t1 = t0 + int(meta['duration']['nanoseconds'])
        a, b = np.searchsorted(published, [t0, t1 + 1]) if meta['message_count'] else (0, 0)
        return {'bag': bag.name, 'files': len(r.files), 'states': 0, 'unique': 0,
                'published_in_span': int(b - a), 'missing_in_bag': int(b - a),
                'not_seen_by_probe': 0, 'topic_counts': counts,
                'recorder_missing': None if rec is None else int(rec),
                'recorder_lost_total': custom.get('recorder.lost_total'),
                'recorder_silent_s': custom.get('recorder./joint_states.silent_s')}
    st = np.unique(np.array(stamps, dtype=np.int64))
    a, b = np.searchsorted(published, [st[0], st[-1] + 1])
    span = published[a:b]
    missing_in_bag = int(len(span) - np.isin(span, st).sum())
    return {'bag': bag.name, 'files': len(r.files), 'states': int(len(stamps)),
            'unique': int(len(st)), 'published_in_span': int(len(span)),
            'missing_in_bag': missing_in_bag,
            'not_seen_by_probe': int(len(st) - np.isin(st, span).sum()),
            'topic_counts': counts,
            'recorder_missing': None if rec is None else int(rec),
            'recorder_lost_total': custom.get('recorder.lost_total'),
            'recorder_silent_s': custom.get('recorder./joint_states.silent_s')}


def stall_figures(source_ns, kills_ns, kill_every_s, window_s=1.0, stamps_ns=None,
                  published_ns=None, period_ns=1_000_000, span_ns=None, removals_ns=(),
                  witness=()):
    """Return the sim's write periods around kills against windows without kills (ms).

    Parameters
    ----------
    source_ns : array of int
        DDS source timestamps of the sim's joint_states (ns, system clock), any order.
    kills_ns : sequence of int
        System time of each SIGKILL (ns).
    kill_every_s, window_s : float
        Kill period and window length (s).
    stamps_ns : array of int, optional
        The same states' header stamps.  Where the probe missed states that the sim
        published (stamps in ``published_ns``, e.g. a recorder's bag), the gap in its
        source timestamps is the probe's loss, not a stall of the sim: it is counted
        in ``probe_gaps``/``probe_missed`` instead of as a period.  (A stall within
        ``max_catch_up`` shows as a long period before the states the sim catches up;
        a longer one as a stamp jump that nobody recorded states inside.)
    published_ns : sorted array of int, optional
        Header stamps of the states known to be published (default: ``stamps_ns``).
    period_ns : int
        The sim's period (ns).
    span_ns : (int, int), optional
        System-time span of the soak: only periods ending inside it count (start-up and
        shutdown are not the soak).
    removals_ns : sequence of int
        System time at which each dead reader left the graph (its participant's lease
        ran out): the sim's writers drop their proxy of it then, a second moment at
        which a death could reach the sim's loop.
    witness : sequence of (int, int)
        (end, length) in ns of each stall of a bare sleep loop in a process of its own
        (:mod:`swg_actuator.loop.witness`): what the machine did to every process.  A
        sim period that shares at least half of its excess over ``period_ns`` with one
        is the machine's; the ``*_own`` figures leave those out.

    Returns
    -------
    dict
        ``worst_ms`` and ``worst_end_ns`` (the longest period and its end, source
        clock); ``worst_after_kill_ms`` and ``worst_baseline_ms`` (the worst period in the
        ``window_s`` after each kill, and in the ``window_s`` starting half a kill period
        after it), per kill and overall, with ``after_kill_at_ms`` (when in its window
        each worst one ended) and the medians over the windows; ``after_removal_ms``
        (the worst period in the ``window_s`` after each removal); ``attributable_ms``
        = max(0, worst after a kill or a removal − worst baseline); ``phase_profile``:
        per second of the kill cycle (periods ending 0–1 s after the latest kill, ...),
        the worst period over all cycles and the number above 5 ms, so that anything a
        death does at a fixed delay shows in one row and noise spreads over all;
        ``periods_over_5ms``; ``p99_ms``; ``probe_gaps`` and ``probe_missed`` (stamps
        given); with a witness, ``worst_after_kill_own_ms``, ``worst_baseline_own_ms``,
        ``attributable_own_ms`` (the same without the machine's periods) and
        ``periods_over_5ms_shared`` (how many the witness saw too).
    """
    src = np.asarray(source_ns, dtype=np.int64)
    if len(src) < 2:
        return {}
    order = np.argsort(src, kind='stable')
    s = src[order]
    period = np.diff(s) * 1e-6                   # ms; period[i] ends at s[i + 1]
    end = s[1:]
    extra = {}
    if stamps_ns is not None:
        st = np.asarray(stamps_ns, dtype=np.int64)[order]
        pub = np.asarray(published_ns if published_ns is not None else np.unique(st),
                         dtype=np.int64)
        first, last = st[:-1], st[1:]
        # states published strictly between two the probe received consecutively
        inside = (np.searchsorted(pub, last, 'left')
                  - np.searchsorted(pub, first, 'right'))
        lost = inside > 0
        extra = {'probe_gaps': int(np.sum(lost)), 'probe_missed': int(np.sum(inside[lost]))}
        period, end = period[~lost], end[~lost]
    if span_ns is not None:
        inside_span = (end >= span_ns[0]) & (end <= span_ns[1])
        period, end = period[inside_span], end[inside_span]
    if not len(period):
        return extra
    shared = _shared_with(period, end, witness, period_ns)

    def worst(t0_ns, own=False):
        """(worst period, ms after t0 that it ended) in the window from t0."""
        a, b = np.searchsorted(end, [t0_ns, t0_ns + int(window_s * 1e9)])
        if b <= a:
            return float('nan'), float('nan')
        p = np.where(shared[a:b], 0.0, period[a:b]) if own else period[a:b]
        i = int(np.argmax(p))
        return float(p[i]), (int(end[a + i]) - t0_ns) * 1e-6

    def top(xs):
        xs = [x for x in xs if x == x]
        return (max(xs), float(np.median(xs))) if xs else (float('nan'), float('nan'))

    def windows(own):
        """Per window and overall: after each kill, mid-cycle, after each removal."""
        after = [worst(k, own) for k in kills_ns]
        base = [worst(k + int(kill_every_s * 0.5e9), own)[0] for k in kills_ns]
        removed = [worst(r, own)[0] for r in removals_ns]
        wa, wb, wr = top([w for w, _ in after]), top(base), top(removed)
        death = max((w for w in (wa[0], wr[0]) if w == w), default=float('nan'))
        attributable = (max(0.0, death - wb[0]) if death == death and wb[0] == wb[0]
                        else float('nan'))
        return after, base, removed, wa, wb, wr[0], attributable
    after, base, removed, (wa, ma), (wb, mb), wr, attributable = windows(False)
    if len(witness):
        _, _, _, (wa_own, _), (wb_own, _), wr_own, attributable_own = windows(True)
        extra.update(
            worst_after_kill_own_ms=wa_own, worst_after_removal_own_ms=wr_own,
            worst_baseline_own_ms=wb_own, attributable_own_ms=attributable_own,
            periods_over_5ms_shared=int(np.sum(shared & (period > 5.0))))
    return {'worst_ms': float(period.max()), 'worst_end_ns': int(end[np.argmax(period)]),
            'p99_ms': float(np.percentile(period, 99)),
            'periods_over_5ms': int(np.sum(period > 5.0)),
            'worst_after_kill_ms': wa, 'worst_baseline_ms': wb,
            'worst_after_removal_ms': wr,
            'median_after_kill_ms': ma, 'median_baseline_ms': mb,
            'attributable_ms': attributable,
            'after_kill_ms': [round(w, 3) for w, _ in after],
            'after_kill_at_ms': [round(t, 1) for _, t in after],
            'baseline_ms': [round(x, 3) for x in base],
            'after_removal_ms': [round(x, 3) for x in removed],
            'over_5ms': [(int(e), round(float(x), 2), bool(sh))     # (end ns, ms, shared)
                         for x, e, sh in zip(period, end, shared) if x > 5.0],
            'phase_profile': _phase_profile(period, end, kills_ns, kill_every_s), **extra}


def _shared_with(period, end, witness, period_ns):
    """Mask of the periods (ms, ending at ``end`` ns) that a witness stall mostly covers."""
    shared = np.zeros(len(period), dtype=bool)
    w = np.asarray(witness, dtype=np.int64).reshape(-1, 2)
    if not len(w):
        return shared
    w_end, w_start = w[:, 0], w[:, 0] - w[:, 1]
    order = np.argsort(w_end)
    w_end, w_start = w_end[order], w_start[order]
    for i in np.flatnonzero(period * 1e6 > 2 * period_ns):    # only stalls can be shared
        e = int(end[i])
        s_ = e - int(period[i] * 1e6)
        j = np.searchsorted(w_end, s_, 'left')           # witness stalls ending after s_
        overlap = 0
        while j < len(w_end) and w_start[j] < e:
            overlap = max(overlap, min(e, w_end[j]) - max(s_, w_start[j]))
            j += 1
        shared[i] = overlap >= 0.5 * (period[i] * 1e6 - period_ns)
    return shared


def _since_kill(kills, t):
    """Return (time since the latest kill before each ``t``, mask of those after one)."""
    kills = np.sort(np.asarray(kills))
    t = np.asarray(t)
    k = np.searchsorted(kills, t, 'right') - 1
    ok = k >= 0
    return (t - kills[np.maximum(k, 0)]), ok


def _phase_profile(period, end, kills_ns, kill_every_s):
    """Per second since the latest kill: the worst period (ms) and how many exceed 5 ms."""
    if not len(kills_ns):
        return []
    since, ok = _since_kill(np.asarray(kills_ns, dtype=np.int64), end)
    second = (since[ok] // 1_000_000_000).astype(int)
    p = period[ok]
    rows = []
    for s in range(int(np.ceil(kill_every_s))):
        here = p[second == s]
        rows.append({'second': s, 'worst_ms': round(float(here.max()), 3) if len(here) else None,
                     'over_5ms': int(np.sum(here > 5.0))})
    return rows


class _Probe:
    """joint_states taken serialized with their DDS source timestamps (own thread)."""

    def __init__(self, node):
        self.source_ns = []
        self.stamps = []
        self.lock = threading.Lock()
        self.loop = RecorderLoop(node, self._on_message, lambda n, c: None,
                                 lambda n, e: None)
        self.loop.adapt('/joint_states', 'sensor_msgs/msg/JointState')   # reliable, volatile

    def _on_message(self, name, data, info):
        with self.lock:
            self.source_ns.append(info.get('source_timestamp', 0))
            self.stamps.append(header_stamp_ns(data))


def run(duration=600.0, kill_every=30.0, out_dir=None, split_duration=60.0,
        restart_delay=2.0, warmup=60.0, window=1.0, rate=1000.0, topics=None):
    """Run the soak (the loop at ``rate`` Hz) and return the figures as a dict.

    ``topics``: what both analyzers record (analyzer_node's ``topics``; None: its
    default, every loop topic).
    """
    rec_args = [] if topics is None else ['-p', f'topics:=[{",".join(topics)}]']
    domain, env, out, log = isolated_run(out_dir, 'swg_soak_')
    configure_fastdds(reader_queues=True)   # the probe as the recorder: UDP, 10 s queues
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('soak_probe', context=ctx)
    probe = _Probe(node)
    probe.loop.start()
    witness = MachineWitness(out / 'witness.txt').start()
    procs = {'sim_node': _start('sim_node', ['-p', f'rate:={float(rate)}'], env, log),
             'controller_node': _start('controller_node', [], env, log),
             'setpoint_node': _start('setpoint_node', ['-p', 'amplitude:=0.05',
                                                       '-p', f'rate:={float(rate)}'], env, log)}
    long_bag = out / 'bag_long'
    procs['analyzer_long'] = _start('analyzer_node', [
        '-r', '__node:=analyzer_long', '-p', f'bag_path:={long_bag}',
        '-p', f'max_bag_duration:={float(split_duration)}', *rec_args], env, log)
    rss = {n: [] for n in procs}
    rss['analyzer_killed'] = []
    anon = []                          # analyzer_long's anonymous memory
    cpu0 = {}
    bags, killed, kills_ns, deaths, exits, clock_steps = [], None, [], {}, {}, []
    removals_ns, readers = [], None
    try:
        end = time.monotonic() + 60.0
        while not probe.source_ns and time.monotonic() < end:
            time.sleep(0.05)
        t_start = time.monotonic()
        wall_start_ns = time.time_ns()
        # The system clock against the monotonic one: source timestamps (the stall
        # figure) follow the system clock, a step of it reads as a stall or a burst.
        clock_offset = time.time_ns() - time.monotonic_ns()
        cpu0 = {n: (_cpu_s(p.pid), t_start) for n, p in procs.items()}
        next_kill, next_start, next_rss = t_start, t_start, t_start
        while time.monotonic() < t_start + duration:
            now = time.monotonic()
            for n, p in procs.items():
                if p.poll() is not None and n not in deaths:
                    deaths[n] = p.returncode
            if now >= next_start:
                bag = out / f'bag_{len(bags):03d}'
                bags.append(bag)
                killed = _start('analyzer_node', ['-r', '__node:=analyzer_killed',
                                                  '-p', f'bag_path:={bag}', *rec_args],
                                env, log)
                next_start = float('inf')
                next_kill = now + kill_every - restart_delay
            elif now >= next_kill:
                killed.send_signal(signal.SIGKILL)
                kills_ns.append(time.time_ns())
                killed.wait()
                killed = None
                next_start = now + restart_delay
                next_kill = float('inf')
            # A dead reader leaves the graph when its lease runs out (rmw's graph cache,
            # filled by the middleware's discovery thread: no spinning needed).
            n_readers = node.count_subscribers('/joint_states')
            if readers is not None and n_readers < readers and kills_ns:
                removals_ns.append(time.time_ns())
            readers = n_readers
            offset = time.time_ns() - time.monotonic_ns()
            if abs(offset - clock_offset) > 1_000_000:
                clock_steps.append((round(now - t_start, 3), (offset - clock_offset) / 1e6))
            clock_offset = offset
            if now >= next_rss:
                for n, p in procs.items():
                    rss[n].append((now - t_start, _rss_mib(p.pid)))
                anon.append((now - t_start, _anon_mib(procs['analyzer_long'].pid)))
                if killed is not None:
                    rss['analyzer_killed'].append((now - t_start, _rss_mib(killed.pid)))
                next_rss = now + 5.0
            time.sleep(0.02)
        t_end = time.monotonic()
        wall_end_ns = time.time_ns()
        cpu = {n: (_cpu_s(p.pid) - c) / (t_end - t0) * 100.0
               for n, p in procs.items() for c, t0 in [cpu0[n]]}
    finally:
        if killed is not None:
            killed.send_signal(signal.SIGINT)       # the last bag closes completely
        stop = [p for n, p in procs.items() if n.startswith('analyzer')]
        stop += [killed] if killed is not None else []
        for p in stop:
            p.send_signal(signal.SIGINT)
        for p in stop:
            try:
                p.wait(30.0)
            except subprocess.TimeoutExpired:
                p.kill()
        probe.loop.stop()
        for n, p in procs.items():
            if not n.startswith('analyzer'):
                p.send_signal(signal.SIGINT)
        for n, p in procs.items():
            try:
                exits[n] = p.wait(10.0)
            except subprocess.TimeoutExpired:
                # alive but deaf to SIGINT: a thread blocked for good (e.g. in a
                # middleware call), a loop death that kept the process.  Its threads'
                # stacks go to nodes.log first (runtime.run_node: SIGUSR1).
                exits[n] = 'hung'
                p.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
                p.kill()
        witness.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        log.close()
    text = (out / 'nodes.log').read_text(errors='replace')
    published = np.unique(np.array(probe.stamps, dtype=np.int64))
    read = {b: _read_states(b) for b in [long_bag] + bags}    # each bag once
    seen = [published] + [np.array(got[1], dtype=np.int64) for got in read.values() if got]
    witness_stalls = witness.stalls()
    stalls = stall_figures(probe.source_ns, kills_ns, kill_every, window, probe.stamps,
                           np.unique(np.concatenate(seen)),
                           period_ns=round(1e9 / rate),
                           span_ns=(wall_start_ns, wall_end_ns), removals_ns=removals_ns,
                           witness=witness_stalls)
    slopes = {n: _slope_mib_per_h(s, warmup) for n, s in rss.items()
              if n != 'analyzer_killed'}
    long_curve = {int(t // 60): round(m, 1) for t, m in rss['analyzer_long']}
    half = duration / 2.0

    def halves(samples):
        """Slope (MiB/h) over the first half (from --warmup) and over the second."""
        return [_slope_mib_per_h([x for x in samples if x[0] < half], warmup),
                _slope_mib_per_h(samples, half)]
    return {'duration_s': duration, 'rate_hz': rate, 'kill_every_s': kill_every,
            'topics': None if topics is None else list(topics),
            'kills': len(kills_ns),
            'window_s': window, 'kills_ns': kills_ns, 'removals_ns': removals_ns,
            'split_duration_s': split_duration, 'probe_states': len(probe.source_ns),
            'loop_deaths': deaths, 'exit_codes': exits, 'tracebacks': text.count('Traceback'),
            'sim_stalls': stalls,
            'worst_period_at_s': ((stalls['worst_end_ns'] - wall_start_ns) * 1e-9
                                  if stalls.get('worst_end_ns') else None),
            'clock_steps_ms': clock_steps,
            'machine_stalls_over_50ms': [
                (round((e - wall_start_ns) * 1e-9, 2), round(n * 1e-6, 1))
                for e, n in witness_stalls if n > 50_000_000 and e >= wall_start_ns],
            'reader_left_graph_after_kill_s': _removal_delays(kills_ns, removals_ns),
            'memory_slope_mib_per_h': slopes,
            'analyzer_long_rss_mib_per_minute': long_curve,
            'analyzer_long_anon_mib_per_minute': {int(t // 60): round(m, 1) for t, m in anon},
            # Levelling off: the fit over each half of the soak (the first from --warmup).
            'analyzer_long_halves_mib_per_h': {'rss': halves(rss['analyzer_long']),
                                               'anon': halves(anon)},
            'analyzer_long_heap_mib_per_minute': _heap_curve(long_bag, wall_start_ns),
            'analyzer_long_rss_rises': _rss_rises(rss['analyzer_long'], kills_ns,
                                                  wall_start_ns, kill_every),
            'command_timeouts': _command_timeouts(text, wall_start_ns, wall_end_ns),
            'cpu_percent': {n: round(c, 1) for n, c in cpu.items()},
            'bag_long': _bag_loss(long_bag, published, read[long_bag]),
            'bags_killed': [b for b in (_bag_loss(b, published, read[b]) for b in bags)
                            if b is not None],
            'out_dir': str(out)}


def _heap_curve(bag, start_ns):
    """analyzer_long's malloc figures per minute, from its own /diagnostics in its bag.

    Returns ``{minute: [in use, kept free]}`` (MiB, the minute's last report; the
    status whose ``bag_path`` is ``bag``: the killed analyzer's reports are in the bag
    too).  Empty when the recorder reports none (no glibc).
    """
    out = {}
    try:
        for m in BagReader(bag).messages(['/diagnostics']):
            for st in m.message.status:
                kv = {v.key: v.value for v in st.values}
                if kv.get('bag_path') == str(bag) and 'heap in_use MiB' in kv:
                    out[int((m.log_time_ns - start_ns) // 60_000_000_000)] = [
                        float(kv['heap in_use MiB']), float(kv['heap free MiB'])]
    except (BagError, OSError):        # no complete bag: no curve (the loss figures say why)
        return {}
    return {k: v for k, v in sorted(out.items()) if k >= 0}


def _command_timeouts(text, start_ns, end_ns):
    """Return the times (s into the soak) of sim_node's command timeouts during the soak.

    The controller runs all along, so each one is a timeout in normal operation (the
    one at the final shutdown, after ``end_ns``, is left out).
    """
    out = []
    for m in re.finditer(r'\[WARN\] \[(\d+)\.(\d{9})\] \[sim_node\]: no command for', text):
        t = int(m.group(1)) * 1_000_000_000 + int(m.group(2))
        if start_ns <= t <= end_ns:
            out.append(round((t - start_ns) * 1e-9, 2))
    return out


def _rss_rises(samples, kills_ns, start_ns, kill_every_s):
    """Where in the kill cycle analyzer_long's RSS rose: MiB per 5 s phase bin.

    ``samples`` are (s into the soak, MiB) every 5 s.  A rise that a death or a restart
    causes (the middleware learning or dropping a participant) falls in the same bins
    of every cycle; a creep of the recorder's own spreads over all of them.
    """
    kills = (np.asarray(kills_ns, dtype=np.int64) - start_ns) / 1e9
    bins = np.zeros(max(1, int(np.ceil(kill_every_s / 5.0))))
    pts = [(t, m) for t, m in samples if m == m]
    rises = [(t1, m1 - m0) for (_, m0), (t1, m1) in zip(pts, pts[1:]) if m1 > m0]
    if rises and len(kills):
        since, ok = _since_kill(kills, [t for t, _ in rises])
        for s_, after_kill, (_, dm) in zip(since, ok, rises):
            if after_kill:
                bins[min(int(s_ // 5.0), len(bins) - 1)] += dm
    return {f'{5 * i}-{5 * i + 5}s': round(float(v), 2) for i, v in enumerate(bins)}


def _removal_delays(kills_ns, removals_ns):
    """Seconds from each removal's latest kill to the removal."""
    if not len(kills_ns) or not len(removals_ns):
        return []
    since, ok = _since_kill(np.asarray(kills_ns, dtype=np.int64),
                            np.asarray(removals_ns, dtype=np.int64))
    return [round(int(s_) * 1e-9, 2) for s_ in since[ok]]


#: The loop's 1 kHz topics, recorded by both analyzers (analyzer_node's default topics).
LOOP_TOPICS = ('/joint_states', '/joint_commands', '/setpoint', '/gear_torque')


def silent_topics(res):
    """Return lines naming loop topics a bag lacks: a writer that stopped, or never came.

    In the long-lived bag a 1 kHz topic with fewer than 90 % of joint_states' messages
    stopped (or slowed) for a while; a killed bag holding joint_states but none of
    another loop topic never got that writer's messages.
    """
    lines = []
    chosen = res.get('topics')            # None: analyzer_node's default, all of them
    loop = [t for t in LOOP_TOPICS if chosen is None or t in chosen or t[1:] in chosen]
    long = (res.get('bag_long') or {}).get('topic_counts') or {}
    ref = long.get('/joint_states', 0)
    short = {t: long.get(t, 0) for t in loop if long.get(t, 0) < 0.9 * ref}
    if short:
        lines.append(f'analyzer_long: loop topics below 90 % of joint_states ({ref}): '
                     + ', '.join(f'{t} {n}' for t, n in short.items()))
    lacking = {}
    for r in res.get('bags_killed') or []:
        counts = r.get('topic_counts') or {}
        if counts.get('/joint_states'):
            for t in loop:
                if not counts.get(t):
                    lacking.setdefault(t, []).append(r['bag'])
    for t, names in lacking.items():
        lines.append(f'analyzer_killed: {len(names)} bags with joint_states and no {t} '
                     f'(first {names[0]})')
    return lines


def summary(res):
    """Return the few lines a reader of the soak wants (totals over the killed bags)."""
    killed = res['bags_killed']
    hung = [n for n, c in (res.get('exit_codes') or {}).items() if c == 'hung']
    lines = [f"soak {res['duration_s']:.0f} s at {res.get('rate_hz', 1000.0):g} Hz, "
             f"recording {' '.join(res.get('topics') or ['every loop topic'])}, "
             f"{res['kills']} kills: loop deaths "
             f"{res['loop_deaths'] or 0}, hung on SIGINT {hung or 0}, tracebacks "
             f"{res['tracebacks']}"]
    lines += silent_topics(res)
    for label, rows in (('analyzer_long', [res['bag_long']] if res['bag_long'] else []),
                        ('analyzer_killed', killed)):
        miss = sum(r.get('missing_in_bag', 0) for r in rows)
        rec = sum(r.get('recorder_missing') or 0 for r in rows)
        states = sum(r.get('states', 0) for r in rows)
        bad = sum(1 for r in rows if r.get('missing_in_bag'))
        exact = sum(1 for r in rows if 'missing_in_bag' in r and
                    (r.get('recorder_missing') or 0) == r['missing_in_bag'])
        empty = [r for r in rows if not r.get('states')]
        said = sum(1 for r in empty if r.get('recorder_silent_s'))
        lost = [int(r.get('recorder_lost_total') or 0) for r in rows]
        lines.append(f'{label}: {len(rows)} bags, {states} states, missing inside '
                     f'{miss} ({bad} bags), recorder counted {rec} (exact in {exact} of '
                     f'{len(rows)} bags); {len(empty)} bags without any state, '
                     f'{said} of them saying for how long joint_states was silent; '
                     f'lost on all topics by the recorder\'s count {sum(lost)} '
                     f'({sum(1 for n in lost if n)} bags)')
    steps = res.get('clock_steps_ms') or []
    lines.append(f'system clock steps > 1 ms against the monotonic clock: {len(steps)}'
                 + (f' (first at {steps[0][0]:.1f} s: {steps[0][1]:+.1f} ms)' if steps else ''))
    s = res['sim_stalls']
    if s:
        at = res.get('worst_period_at_s')
        lines.append(f"sim write periods: worst {s['worst_ms']:.2f} ms"
                     + (f" (ending {at:.1f} s into the soak)" if at is not None else '')
                     + f", p99 {s['p99_ms']:.3f}"
                     f" ms; after a kill {s['worst_after_kill_ms']:.2f} ms vs baseline "
                     f"{s['worst_baseline_ms']:.2f} ms: attributable "
                     f"{s['attributable_ms']:.2f} ms (medians {s['median_after_kill_ms']:.2f}"
                     f" vs {s['median_baseline_ms']:.2f} ms); the probe missed "
                     f"{s.get('probe_missed', 0)} states in {s.get('probe_gaps', 0)} gaps "
                     "(others recorded them: no stall)")
        if 'attributable_own_ms' in s:
            lines.append(f"without the periods a bare process stalled in too (the machine's; "
                         f"{s['periods_over_5ms_shared']} of {s['periods_over_5ms']} above "
                         f"5 ms): after a kill {s['worst_after_kill_own_ms']:.2f} ms, after "
                         f"a dead reader left the graph {s['worst_after_removal_own_ms']:.2f}"
                         f" ms, baseline {s['worst_baseline_own_ms']:.2f} ms: attributable "
                         f"{s['attributable_own_ms']:.2f} ms")
        delays = res.get('reader_left_graph_after_kill_s') or []
        if delays:
            lines.append(f'dead readers left the graph {len(delays)} times, median '
                         f'{float(np.median(delays)):.1f} s after the kill; worst period in '
                         f"the {res.get('window_s', 1.0):g} s after: "
                         f"{s.get('worst_after_removal_ms', float('nan')):.2f} ms")
        busy = [r for r in s.get('phase_profile') or [] if r['over_5ms']]
        lines.append('periods > 5 ms by second since the latest kill: '
                     + (', '.join(f"{r['second']}s {r['over_5ms']} (worst {r['worst_ms']:.1f})"
                                  for r in busy) or 'none'))
    machine = res.get('machine_stalls_over_50ms') or []
    if 'machine_stalls_over_50ms' in res:
        lines.append(f'a bare process stalled more than 50 ms {len(machine)} times'
                     + (f" (at {', '.join(f'{t:.0f} s {ms:.0f} ms' for t, ms in machine[:8])})"
                        if machine else ''))
    timeouts = res.get('command_timeouts') or []
    lines.append(f'sim_node command timeouts during the soak: {len(timeouts)}'
                 + (f" (at {', '.join(f'{t:.0f}' for t in timeouts[:10])} s)" if timeouts else ''))
    rises = res.get('analyzer_long_rss_rises')
    if rises:
        lines.append('analyzer_long RSS rises (MiB) by time since the latest kill: '
                     + ', '.join(f'{k} {v:.1f}' for k, v in rises.items()))
    lines.append('memory slope MiB/h: ' + ', '.join(
        f'{n} {v:+.1f}' for n, v in res['memory_slope_mib_per_h'].items()))
    halves = res.get('analyzer_long_halves_mib_per_h')
    if halves:
        lines.append('analyzer_long slope MiB/h, first half / second half: RSS '
                     + ' / '.join(f'{v:+.1f}' for v in halves['rss']) + ', anonymous '
                     + ' / '.join(f'{v:+.1f}' for v in halves['anon']))
    heap = res.get('analyzer_long_heap_mib_per_minute') or {}
    if heap:
        marks = sorted(heap)[::max(1, len(heap) // 6)] + [max(heap)]
        lines.append('analyzer_long heap MiB (in use, kept free) by minute: ' + ', '.join(
            f'{k}: {heap[k][0]:.1f}, {heap[k][1]:.1f}' for k in sorted(set(marks))))
    lines.append('CPU %: ' + ', '.join(f'{n} {v}' for n, v in res['cpu_percent'].items()))
    return '\n'.join(lines)


def main(argv=None):
    """Parse arguments, run the soak, print (and with --json write) the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=600.0, help='soak length (s)')
    ap.add_argument('--kill-every', type=float, default=30.0,
                    help='SIGKILL the killed analyzer every this many s')
    ap.add_argument('--restart-delay', type=float, default=2.0,
                    help='start the next killed analyzer this many s after the kill')
    ap.add_argument('--split-duration', type=float, default=60.0,
                    help="analyzer_long's max_bag_duration (s)")
    ap.add_argument('--warmup', type=float, default=60.0,
                    help='memory slopes are fitted from this time on (s)')
    ap.add_argument('--window', type=float, default=1.0,
                    help='stall window after each kill (s)')
    rate = SIM_NODE_SCHEMA['rate']
    ap.add_argument('--rate', type=float, default=1000.0,
                    help=f"sim_node's and setpoint_node's rate (Hz; {rate.minimum:g}-"
                         f'{rate.maximum:g}, as sim_node allows); a machine whose two cores '
                         'the 1 kHz soak saturates measures the memory at a lower rate')
    ap.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                    help="what both analyzers record (default: analyzer_node's, every "
                         'loop topic: seven 1 kHz streams each)')
    ap.add_argument('--out', default=None, help='directory for the bags')
    ap.add_argument('--json', default=None, help='write the figures here')
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.kill_every > args.restart_delay >= 0
            and args.split_duration > 0 and 0 < args.window < args.kill_every / 2
            and rate.minimum <= args.rate <= rate.maximum):
        print(f'bench_soak: --duration {args.duration} / --kill-every {args.kill_every} / '
              f'--restart-delay {args.restart_delay} / --split-duration '
              f'{args.split_duration} / --window {args.window} / --rate {args.rate} '
              'refused: need duration > 0, kill-every > restart-delay >= 0, '
              'split-duration > 0, 0 < window < kill-every / 2, '
              f'{rate.minimum:g} <= rate <= {rate.maximum:g}',
              file=sys.stderr)
        return 2
    res = run(args.duration, args.kill_every, args.out, args.split_duration,
              args.restart_delay, args.warmup, args.window, args.rate, args.topics)
    print(json.dumps(res, indent=1))
    print(summary(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
