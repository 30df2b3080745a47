"""Topic recorder core: what was recorded, skipped and missed, per topic (no ROS import).

The ROS side (``nodes/recorder_loop.py``) takes serialized messages from the
subscriptions and hands each one here with its DDS source timestamp; this module
decides and counts:

* **re-delivered history** – after a re-subscription (to switch durability or
  reliability) transient-local publishers hand their history over again; a message
  whose source timestamp was already handled on the topic is skipped and counted
  (``duplicates``).  Older history (published before the first reader matched) is
  new and recorded.
* **malformed messages** – data the node could not decode is not written (a strict
  reader such as ``rosbags`` would refuse the whole topic) and counted with the reason.
* **sequence gaps** – a writer numbers its samples (DDS publication sequence numbers,
  in rclpy's message info); between two messages taken one after the other, the
  numbers skipped were published and not received.  Counted from the first message
  taken, while the topic has one writer (see :class:`SequenceGaps`).
* **stamp gaps** – on a topic with a header stamp at a steady rate, the nominal period
  p is learned from the first deltas; a delta Δ > 1.5 p between consecutive stamps is
  a gap of ``round(Δ / p) − 1`` missing messages.
* **lag behind live** – ``now − newest stamp recorded`` per topic.

The counts go to ``/diagnostics`` (through the node) and into the bag's
``custom_data`` (rosbag2 ``metadata.yaml``), see :meth:`TopicRecorder.custom_data`.
"""

from collections import deque
from contextlib import nullcontext
import struct
import threading
from typing import Callable, Dict, List, Optional

from ..analysis.latency import stamp_parts_to_ns
from .schema import message_definition, SchemaError
from .writer import BagWriteError

__all__ = ['LOOP_TOPIC_TYPES', 'DEFAULT_RECORDED_TOPICS', 'header_stamp_ns', 'has_stamp',
           'SequenceGaps', 'StampGaps', 'TopicStats', 'TopicRecorder']

#: Types of the loop's topics: subscribed before any publisher is up, so nothing of the
#: first second is lost.  Add a topic of the loop here (and nowhere else) to record it
#: by default; topics not listed are typed from the graph when they appear.
LOOP_TOPIC_TYPES = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'motor_states': 'sensor_msgs/msg/JointState',
    'joint_commands': 'sensor_msgs/msg/JointState',
    'setpoint': 'sensor_msgs/msg/JointState',
    'gear_torque': 'geometry_msgs/msg/WrenchStamped',
    'motor_torque': 'geometry_msgs/msg/WrenchStamped',
    'gear_deflection': 'geometry_msgs/msg/Vector3Stamped',
    'analysis/phase_lag': 'std_msgs/msg/Float64',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
#: analyzer_node's default ``topics``: the loop's topics plus ``load_torque`` (stamped
#: or plain, typed from the graph).  ``/parameter_events`` lets offline analysis split a
#: bag at parameter changes.
DEFAULT_RECORDED_TOPICS = tuple(LOOP_TOPIC_TYPES) + ('load_torque',)

_NO_LOCK = nullcontext()
_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_STAMP_FIELDS = ('std_msgs/Header', 'builtin_interfaces/Time')


def header_stamp_ns(data: bytes) -> Optional[int]:
    """Return the header stamp at the start of a serialized message (ns), or None if too short.

    A message whose first field is a ``std_msgs/Header`` (or a ``builtin_interfaces/
    Time``, as rosgraph_msgs/Clock) starts, after the 4-byte encapsulation header,
    with ``int32 sec, uint32 nanosec``; byte 1 of the encapsulation is odd for little
    endian (CDR_LE 0x01, PL_CDR_LE 0x03, ...).  stamp = sec·10⁹ + nanosec.

    Examples
    --------
    >>> header_stamp_ns(bytes([0, 1, 0, 0]) + struct.pack('<iI', 2, 5))
    2000000005
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return stamp_parts_to_ns(sec, nsec)


def has_stamp(type_name: str) -> bool:
    """Return True if messages of ``type_name`` begin with a Header or a Time.

    Unknown types (no installed definition) count as unstamped.
    """
    try:
        text = message_definition(type_name)
    except SchemaError:
        return False
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            return line.split()[0] in _STAMP_FIELDS
    return False


class SequenceGaps:
    """Messages a reader missed, from its one writer's publication sequence numbers.

    A DDS writer numbers its samples 1, 2, 3, ...; when a message numbered n follows
    the newest one taken so far, numbered m < n, the n − m − 1 between were published
    and not received (``missing``).  Counting starts at the first message taken: what
    the writer published before the reader matched is not a loss of the recording.
    (Fast DDS counts exactly those in ``message_lost`` for a volatile late joiner, as
    its documentation says, so a recorder that joined a running loop reported 5–35
    lost samples per topic that a recorder running all along held; see
    :attr:`TopicStats.lost`.)

    A number at or below the newest is re-delivered history or out of order and
    changes nothing, unless it is more than ``restart`` below it: a restarted writer
    numbering from 1 again.  The numbers of several writers interleave, so a topic that
    has had more than one writer matched (:meth:`writers`) is ``valid`` no more, and
    neither is one whose messages carry no number (an rmw without them).

    Examples
    --------
    >>> g = SequenceGaps()
    >>> for n in (41, 42, 45, 44, 46):
    ...     g.add(n)
    >>> g.missing, g.valid
    (2, True)
    """

    def __init__(self, restart: int = 5000):
        self.restart = int(restart)
        self.newest = None
        self.missing = 0
        self.numbered = False           # a message with a number was taken
        self.several = False            # more than one writer was matched at once
        self._writers = 0

    @property
    def valid(self) -> bool:
        """Return True when ``missing`` is the topic's loss (one writer, numbers given)."""
        return self.numbered and not self.several

    @property
    def reported(self) -> int:
        """Return ``missing`` where it is valid, else −1 (what the counts say)."""
        return self.missing if self.valid else -1

    def writers(self, change: int) -> None:
        """Add a matched event's current count change to the writers matched now."""
        self._writers = max(0, self._writers + int(change))
        if self._writers > 1:
            self.several = True

    def new_subscription(self) -> None:
        """Count matched writers from 0 again (a new subscription replaced the old)."""
        self._writers = 0

    def add(self, seq: Optional[int]) -> None:
        """Count the message numbered ``seq`` (None or 0: not numbered)."""
        if not seq:
            return
        self.numbered = True
        newest = self.newest
        if newest is None or seq < newest - self.restart:
            self.newest = seq
        elif seq > newest:
            self.missing += seq - newest - 1
            self.newest = seq


class StampGaps:
    """Messages missing from a steady-rate stream, from its header stamps.

    The nominal period p is the median of the first ``learn`` positive deltas, taken
    only if the stream is steady (three quarters of them within 25 % of the median);
    an unsteady topic (``/diagnostics`` from several nodes) gets no gap count.

    A delta Δ > ``tolerance``·p between consecutive stamps is a gap (``gaps``).  From
    the stamp a before the first gap, until ``settle`` messages pass without one, the
    deficit ``round((s − a)/p) − seen since a`` is followed; the missing count is its
    smallest value since the latest gap (losses happen only at gaps).  On a stream
    stamped on a grid (sim_node) that is the sum of ``round(Δ/p) − 1``; on one stamped
    with a jittery clock, late messages followed by a burst are no loss; and a window
    of limited length keeps an error of p from adding up.  Missing messages are counted
    only while the stream is on a grid (every delta shorter than a gap a whole number of
    periods, ±2 %, as sim_node stamps t_k = t_0 + k/rate): on a stream stamped with a
    jittery clock a learned p is a few percent off and a late last message looks like a
    loss, so there only the gaps are reported.  On a grid stream a gap that is not a
    whole number of periods is the publisher moving its time base (sim_node after a
    stall beyond ``max_catch_up``: that span was never published): it is counted in
    ``gaps`` and ``time_base_shifts``, not as missing, and counting goes on from it.
    The ±2 % cannot tell every such shift from a loss (a 2010.98 ms shift of a 1 ms
    grid is 2011 periods within 1.8 %), so when the DDS publication sequence numbers
    are given (``add(stamp, seq)``), a gap across which the sequence number advanced
    by exactly one is a shift whatever its length: the publisher wrote nothing between.

    A stamp more than ``restart_periods`` periods older than the newest starts a new
    time base (publisher restarted); one less far back is out of order (counted; it
    fills a gap still in its window).  Eight consecutive equal gaps are a rate change:
    they are not counted and p becomes their delta.

    Parameters
    ----------
    learn : int
        Deltas used to learn p.
    tolerance : float
        Gap threshold in periods (1.5: half a period of jitter is not a gap).
    restart_periods : float
        A step back larger than this (in periods) starts a new time base.
    settle : int
        Messages after the last gap over which its missing count is settled.
    """

    def __init__(self, learn=32, tolerance=1.5, restart_periods=1000.0, settle=1000):
        self.learn = int(learn)
        self.tolerance = float(tolerance)
        self.restart_periods = float(restart_periods)
        self.settle = int(settle)
        self.period_ns = 0
        self.gaps = 0
        self.out_of_order = 0
        self.restarts = 0
        self.rate_changes = 0
        self.time_base_shifts = 0
        self.newest_ns = None
        self._seq = None                   # publication sequence number of newest_ns
        self._committed = 0
        self._stamps: List[int] = []       # learning: the first stamps
        self._open = None                  # window after a gap, see _Window
        self.on_grid = True                # every delta a whole number of periods

    @property
    def missing(self) -> int:
        """Messages missing so far (see the class docstring)."""
        o = self._open
        return self._committed + (max(o.deficit, 0) if o and self.on_grid else 0)

    def add(self, stamp_ns: int, seq: Optional[int] = None) -> None:
        """Add the next stamp (ns), with its publication sequence number if known."""
        last = self.newest_ns
        if last is None:
            self.newest_ns = stamp_ns
            self._seq = seq
            self._stamps = [stamp_ns]
            return
        delta = stamp_ns - last
        p = self.period_ns
        if delta <= 0:
            if -delta > self.restart_periods * (p or 1_000_000):
                self.restarts += 1
                self._commit()
                self.newest_ns = stamp_ns
                self._seq = seq
            elif delta < 0:
                self.out_of_order += 1
                o = self._open
                if o is not None and stamp_ns > o.anchor:
                    o.seen += 1
                    o.deficit = min(o.deficit, round((last - o.anchor) / p) - o.seen)
            return
        self.newest_ns = stamp_ns
        last_seq, self._seq = self._seq, seq
        if not p:
            self._learn(stamp_ns)
            return
        if (seq and last_seq and seq == last_seq + 1 and delta > self.tolerance * p
                and self.on_grid):
            # nothing was written between the two: the publisher moved its time base
            self.gaps += 1
            self.time_base_shifts += 1
            self._commit()
            return
        self._step(stamp_ns, last, delta)

    def _step(self, stamp_ns, last, delta):
        p = self.period_ns
        o = self._open
        gap = delta > self.tolerance * p
        r = delta % p
        off_grid = min(r, p - r) > 0.02 * p
        if off_grid and self.on_grid:
            if not gap:
                self.on_grid = False       # a jittery clock: periods are not whole
            else:
                # a gridded publisher moved its time base (sim_node re-anchors its stamps
                # on the clock after a stall beyond max_catch_up): the span was never
                # published, so it is no loss; the grid goes on from the new stamp
                self.gaps += 1
                self.time_base_shifts += 1
                self._commit()
                return
        if gap:
            self.gaps += 1
            if o is None:
                o = self._open = _Window(last)
            o.gaps += 1
            o.run.append(delta)
            o.left = self.settle
            run = o.run
            if len(run) == run.maxlen and max(run) - min(run) <= 0.1 * min(run):
                # the publisher changed its rate: these were periods, not gaps
                self.gaps -= o.gaps
                self.rate_changes += 1
                self.period_ns = sorted(run)[len(run) // 2]
                self._open = None
                return
        elif o is None:
            return
        else:
            o.run.clear()
        o.seen += 1
        deficit = round((stamp_ns - o.anchor) / p) - o.seen
        # losses happen only at gaps: the count is the smallest deficit since the last one
        o.deficit = deficit if gap else min(o.deficit, deficit)
        o.left -= 1
        if o.left <= 0:
            self._commit()

    def _commit(self):
        self._committed = self.missing
        self._open = None

    def _learn(self, stamp_ns):
        st = self._stamps
        st.append(stamp_ns)
        if len(st) <= self.learn:
            return
        d = sorted(b - a for a, b in zip(st, st[1:]))
        median = d[len(d) // 2]
        self._stamps = []
        if sum(abs(x - median) <= 0.25 * median for x in d) >= 0.75 * len(d):
            self.period_ns = median
            for a, b in zip(st, st[1:]):     # gaps among the learning stamps
                self._step(b, a, b - a)
        else:
            self._stamps = [stamp_ns]


class _Window:
    """Messages after a gap: anchor stamp a, messages seen since, smallest deficit."""

    __slots__ = ('anchor', 'seen', 'deficit', 'left', 'gaps', 'run')

    def __init__(self, anchor):
        self.anchor, self.seen, self.deficit, self.left, self.gaps = anchor, 0, 1 << 62, 0, 0
        self.run = deque(maxlen=8)         # consecutive gap deltas (rate change)


class TopicStats:
    """Counts of one recorded topic (see the module docstring for their meaning)."""

    def __init__(self, name: str, type_name: Optional[str], stamped: bool,
                 dedup_window: int):
        self.name = name
        self.type = type_name
        self.stamped = stamped
        self.received = 0            # messages taken from the subscription
        self.recorded = 0            # written to the bag
        self.duplicates = 0          # re-delivered history, skipped
        self.malformed = 0           # undecodable, skipped
        self.last_malformed = ''
        self.middleware_lost = 0     # reported lost by the middleware (message_lost)
        self.writers_matched = 0     # writer matches of the subscriptions (matched events)
        self.gaps = StampGaps()
        self.sequence = SequenceGaps(restart=dedup_window)
        self.subscriptions = 0
        self._recent = deque(maxlen=int(dedup_window))
        self._seen = set()

    def seen(self, source_ns: int) -> bool:
        """Return True if ``source_ns`` was handled before; else remember it."""
        if not source_ns:
            return False                # no source timestamp: cannot tell, keep it
        if source_ns in self._seen:
            return True
        if len(self._recent) == self._recent.maxlen:
            self._seen.discard(self._recent[0])
        self._recent.append(source_ns)
        self._seen.add(source_ns)
        return False

    @property
    def lost(self) -> int:
        """Messages this topic lost: its sequence gaps (or see below) + malformed.

        Where the sequence count is valid (one writer, numbered: :class:`SequenceGaps`)
        it is the loss: it counts what the writer published and the reader did not get.
        A stamp gap across which the numbers run on was never published: sim_node's
        torque and deflection topics carry only the newest state of a catch-up burst,
        and a controller answers only the newest state (the loss totals of restarted
        recorders held 133 such messages in an hour, none lost).  Elsewhere the middleware's
        ``message_lost`` count and the stamp gaps see the same lost samples when both
        can, so the larger of the two is what is known lost; the middleware's also
        counts what a writer published before the reader matched.
        """
        seq = self.sequence
        known = (seq.missing if seq.valid
                 else max(self.middleware_lost, self.gaps.missing))
        return known + self.malformed

    def lag_ns(self, now_ns: int) -> Optional[int]:
        """Return ``now − newest stamp recorded`` (ns), None before the first stamp."""
        if not self.stamped or self.gaps.newest_ns is None:
            return None
        return now_ns - self.gaps.newest_ns


class TopicRecorder:
    """Record serialized messages into a bag writer and account for every one of them.

    Parameters
    ----------
    writer : BagWriter or None
        Destination (None: count only, e.g. ``record:=false``).
    offered_qos : callable(topic) -> list of dict, optional
        Publisher QoS in metadata-v9 form, asked when a topic is first written.
    dedup_window : int
        Source timestamps remembered per topic for de-duplication; at least the
        publishers' history depth (a re-delivered history is at most that long).

    Examples
    --------
    >>> rec = TopicRecorder(None)
    >>> _ = rec.add('/x', 'std_msgs/msg/Float64')
    >>> rec.offer('/x', 10), rec.offer('/x', 10)
    (True, False)
    >>> rec.stats['/x'].duplicates
    1
    """

    def __init__(self, writer=None, offered_qos: Optional[Callable[[str], list]] = None,
                 dedup_window: int = 5000):
        self.writer = writer
        self.write_error = ''
        self.closed_count = 0
        self._offered_qos = offered_qos or (lambda name: [])
        self._dedup_window = dedup_window
        self._lock = threading.Lock()
        self.stats: Dict[str, TopicStats] = {}
        #: What watches topics that have publishers and deliver nothing (``silent(received)``
        #: → {topic: s}, ``resubscriptions`` {topic: n}), or None: its figures go into the
        #: bag's counts too, since such a loss has no stamps to be counted from.
        self.silence = None
        if writer is not None:
            writer.counts_source = self.loss_data    # stored with every flushed chunk

    def add(self, name: str, type_name: Optional[str]) -> TopicStats:
        """Register (or re-type) a topic; return its stats."""
        with self._lock:
            st = self.stats.get(name)
            stamped = has_stamp(type_name) if type_name else False
            if st is None:
                st = self.stats[name] = TopicStats(name, type_name, stamped,
                                                   self._dedup_window)
            else:
                st.type, st.stamped = type_name, stamped
            return st

    def subscribed(self, name: str) -> None:
        """Note a (re-)subscription of ``name``: history may be delivered again.

        The writers matched are counted anew: the old subscription is gone with its
        matches (no unmatched event comes for them).
        """
        st = self.stats[name]
        st.subscriptions += 1
        st.sequence.new_subscription()

    def matched(self, name: str, change: int) -> None:
        """Count ``change`` new writer matches of ``name``'s subscriptions (matched event).

        Only the count is kept, not when: in a soak the recorder took the event 50 ms
        to 1 s after the subscription's first message.
        """
        st = self.stats[name]
        st.sequence.writers(change)
        if change > 0:
            st.writers_matched += int(change)

    def offer(self, name: str, source_ns: int, data: Optional[bytes] = None,
              seq: Optional[int] = None) -> bool:
        """Count one taken message; return False if it is re-delivered history (skip).

        Give ``data`` so that a skipped duplicate still carries the stamp-gap count
        across: a recorder joining a running publisher records live messages on a first
        (volatile) subscription, then re-subscribes transient-local and gets the
        publisher's history again, older messages first.  The stamps then step back
        (a new time base for :class:`StampGaps`), run up to the ones recorded already,
        skipped here, and go on live: without the skipped stamps the counter would see
        a hole as long as the first subscription's span that the bag does not have.
        A duplicate stamped after the newest stamp of the topic is fed to the counter
        (it is in the bag); one before it was counted when it was first recorded.
        """
        st = self.stats[name]
        st.received += 1
        if st.seen(source_ns):
            st.duplicates += 1
            if data is not None and st.stamped:
                stamp = header_stamp_ns(data)
                newest = st.gaps.newest_ns
                if stamp is not None and newest is not None and stamp > newest:
                    st.gaps.add(stamp, seq)
            return False
        st.sequence.add(seq)
        return True

    def reject(self, name: str, reason: str) -> None:
        """Count one undecodable message of ``name`` (not written)."""
        st = self.stats[name]
        st.malformed += 1
        st.last_malformed = reason[:200]

    def lost(self, name: str, count: int) -> None:
        """Count ``count`` messages the middleware reports lost on ``name``."""
        self.stats[name].middleware_lost += int(count)

    def record(self, name: str, data: bytes, log_ns: int, source_ns: int,
               write: bool = True, seq: Optional[int] = None) -> None:
        """Account one accepted message (stamp gaps) and write it if ``write``.

        ``seq`` is the DDS publication sequence number (rclpy's message info), which
        tells a publisher's time-base shift from a loss (see :class:`StampGaps`).

        A write failure stops recording (``write_error``), never the caller.
        """
        st = self.stats[name]
        w = self.writer
        if not write or w is None:
            if st.stamped:
                stamp = header_stamp_ns(data)
                if stamp is not None:
                    st.gaps.add(stamp, seq)
            return
        # the count and the write are one step for the writer's flush (another thread
        # may flush): a chunk on disk and the counts stored with it always agree
        with getattr(w, 'lock', _NO_LOCK):
            if st.stamped:
                stamp = header_stamp_ns(data)
                if stamp is not None:
                    st.gaps.add(stamp, seq)
            try:
                if not w.has_topic(name):
                    w.add_topic(name, st.type, self._offered_qos(name) or None)
                w.write(name, data, log_ns, source_ns or log_ns)
                st.recorded += 1
            except BagWriteError as exc:
                self.write_error = str(exc)
                self.close()

    # -- reporting ------------------------------------------------------------------------
    def lost_total(self) -> int:
        """Messages lost over all topics (see :attr:`TopicStats.lost`)."""
        return sum(st.lost for st in list(self.stats.values()))

    def summary(self, now_ns: Optional[int] = None) -> Dict[str, Dict[str, int]]:
        """Return per-topic counts, ``{topic: {key: int}}``, for topics that received anything.

        ``lag_ms`` (now − newest stamp) is included when ``now_ns`` is given.
        """
        with self._lock:
            items = list(self.stats.items())
        out = {}
        for name, st in items:
            if not (st.received or st.middleware_lost):
                continue
            row = {'received': st.received, 'recorded': st.recorded,
                   'writers_matched': st.writers_matched,
                   'duplicates_skipped': st.duplicates, 'malformed_skipped': st.malformed,
                   'middleware_lost': st.middleware_lost,
                   'missing_in_sequence': st.sequence.reported,
                   'stamp_gaps': st.gaps.gaps,
                   'missing_in_gaps': st.gaps.missing, 'period_ns': st.gaps.period_ns,
                   'on_grid': int(st.gaps.on_grid and st.gaps.period_ns > 0),
                   'time_base_shifts': st.gaps.time_base_shifts}
            lag = st.lag_ns(now_ns) if now_ns is not None else None
            if lag is not None:
                row['lag_ms'] = lag // 1_000_000
            out[name] = row
        return out

    def loss_data(self) -> Dict[str, str]:
        """Return the loss counts of :meth:`custom_data` only (what a flush stores)."""
        data = {'recorder.lost_total': str(self.lost_total())}
        for name, st in list(self.stats.items()):
            if not (st.received or st.middleware_lost):
                continue
            g = st.gaps
            for key, value in (('duplicates_skipped', st.duplicates),
                               ('malformed_skipped', st.malformed),
                               ('middleware_lost', st.middleware_lost),
                               ('missing_in_sequence', st.sequence.reported),
                               ('stamp_gaps', g.gaps), ('missing_in_gaps', g.missing),
                               ('time_base_shifts', g.time_base_shifts),
                               ('writers_matched', st.writers_matched)):
                data[f'recorder.{name}.{key}'] = str(value)
        data.update(self._silence_data({n for n, st in self.stats.items() if st.received}))
        return data

    def _silence_data(self, received) -> Dict[str, str]:
        """``silent_s`` (whole seconds) and ``resubscribed`` per topic, from :attr:`silence`."""
        watch = self.silence
        if watch is None:
            return {}
        data = {f'recorder.{t}.silent_s': f'{v:.0f}' for t, v in watch.silent(received).items()}
        data.update({f'recorder.{t}.resubscribed': str(n)
                     for t, n in list(watch.resubscriptions.items())})   # executor's
        return data

    def custom_data(self) -> Dict[str, str]:
        """Return the counts as rosbag2 ``custom_data``: ``recorder.<topic>.<key>`` → str."""
        data = {'recorder.lost_total': str(self.lost_total())}
        summary = self.summary()
        for name, row in summary.items():
            for key, value in row.items():
                data[f'recorder.{name}.{key}'] = str(value)
        data.update(self._silence_data(summary))
        return data

    def close(self) -> None:
        """Put the counts into the bag's metadata and finish the bag (idempotent)."""
        w, self.writer = self.writer, None
        if w is None:
            return
        self.closed_count = w.message_count
        try:
            w.set_custom_data(self.custom_data())
            w.close()
        except BagWriteError as exc:
            self.write_error = self.write_error or str(exc)
