"""Topic recorder core: de-duplication, malformed messages, stamp gaps, lag, bag metadata."""

import struct

import numpy as np
import pytest
import yaml

from swg_actuator.bag.reader import BagReader
from swg_actuator.bag.recording import (DEFAULT_RECORDED_TOPICS, has_stamp, header_stamp_ns,
                                        LOOP_TOPIC_TYPES, SequenceGaps, StampGaps,
                                        TopicRecorder)
from swg_actuator.bag.writer import BagWriter
from swg_actuator.stamps import ns_to_stamp_parts

MS = 1_000_000
JS = 'sensor_msgs/msg/JointState'


def stamped(ns, little=True):
    """Return a minimal serialized message whose first field is a stamp (ns)."""
    sec, nsec = ns_to_stamp_parts(ns)
    head = bytes([0, 1 if little else 0, 0, 0])
    return head + struct.pack('<iI' if little else '>iI', sec, nsec) + bytes(4)


def gaps_of(stamps, **kw):
    g = StampGaps(**kw)
    for s in stamps:
        g.add(int(s))
    return g


# -- stamps -------------------------------------------------------------------------------
def test_header_stamp_reads_both_byte_orders_and_refuses_short_data():
    assert header_stamp_ns(stamped(3 * 10**9 + 7)) == 3 * 10**9 + 7
    assert header_stamp_ns(stamped(3 * 10**9 + 7, little=False)) == 3 * 10**9 + 7
    assert header_stamp_ns(b'\x00\x01\x00\x00\x01') is None


def test_stamped_types_are_those_opening_with_a_header_or_a_time():
    assert has_stamp(JS) and has_stamp('geometry_msgs/msg/WrenchStamped')
    assert has_stamp('rosgraph_msgs/msg/Clock')
    assert not has_stamp('std_msgs/msg/Float64')
    assert not has_stamp('no_such_msgs/msg/Thing')


def test_every_loop_topic_is_recorded_by_default():
    assert set(LOOP_TOPIC_TYPES) <= set(DEFAULT_RECORDED_TOPICS)
    assert '/parameter_events' in DEFAULT_RECORDED_TOPICS
    assert LOOP_TOPIC_TYPES['/parameter_events'] == 'rcl_interfaces/msg/ParameterEvent'


# -- stamp gaps ---------------------------------------------------------------------------
def test_grid_stream_counts_each_missing_period():
    stamps = [k * MS for k in range(1000) if not (100 <= k < 103 or k == 500)]
    g = gaps_of(stamps)
    assert g.period_ns == MS
    assert (g.gaps, g.missing) == (2, 4)        # 3 + 1 periods missing


def test_gap_inside_the_learning_window_is_counted():
    g = gaps_of([k * MS for k in range(200) if k != 5])
    assert (g.gaps, g.missing) == (1, 1)


def test_late_message_then_burst_on_a_jittery_clock_is_no_loss():
    rng = np.random.default_rng(1)
    stamps = np.arange(2000) * MS + rng.integers(0, 300_000, 2000)
    stamps[700] += 3 * MS                    # published 3 ms late; the next ones catch up
    stamps[701:704] = stamps[700] + np.arange(1, 4) * 10_000
    g = gaps_of(np.sort(stamps))
    assert g.gaps >= 1 and g.missing == 0 and not g.on_grid
    ended_late = gaps_of(list(np.sort(stamps)[:1000]) + [1002 * MS])
    assert ended_late.missing == 0 and ended_late.gaps == 2   # gaps reported, not loss


def test_a_publisher_falling_behind_then_catching_up_lost_nothing():
    # stamped on a wall clock: 3 late messages in a row (6 ms behind), then a burst
    stamps = [k * MS for k in range(300)] + [302 * MS, 305 * MS, 306 * MS]
    stamps += [306 * MS + k * 10_000 for k in range(1, 5)] + [k * MS for k in range(307, 400)]
    g = gaps_of(stamps)
    assert g.gaps == 2 and g.missing == 0
    real = [k * MS for k in range(300)] + [302 * MS] + [k * MS for k in range(303, 400)]
    assert gaps_of(real).missing == 2          # on a grid the same gap is loss


def test_unsteady_stream_gets_no_gap_count():
    rng = np.random.default_rng(2)
    g = gaps_of(np.cumsum(rng.integers(1, 500, 300)) * MS)
    assert g.period_ns == 0 and g.gaps == 0 and g.missing == 0


def test_restart_and_out_of_order_stamps():
    first = [k * MS for k in range(2000)]
    g = gaps_of(first + [10**12 + k * MS for k in range(5)])
    assert g.restarts == 0 and g.missing == 10**12 // MS - 2000   # a 1000 s outage is loss
    g = gaps_of(first + [k * MS for k in range(100)])               # time base starts over
    assert g.restarts == 1 and g.missing == 0
    late = [k * MS for k in range(70) if k != 60] + [60 * MS] + [k * MS for k in range(70, 99)]
    g = gaps_of(late)                                   # 60 arrives late, fills its gap
    assert g.out_of_order == 1 and g.missing == 0


def test_rate_change_is_not_loss():
    stamps = [k * MS for k in range(100)] + [99 * MS + k * 5 * MS for k in range(1, 200)]
    g = gaps_of(stamps)
    assert g.rate_changes == 1 and g.period_ns == 5 * MS
    assert (g.gaps, g.missing) == (0, 0)


def test_time_base_shift_of_a_grid_publisher_is_no_loss_and_counting_goes_on():
    # sim_node after a stall beyond max_catch_up: stamps re-anchored on the clock, 187.4 ms
    # later (not a whole number of periods); nothing was published in between.  Losses
    # after it (a recorder's queue overflowing) must still be counted.
    shift = 187_400_000
    stamps = [k * MS for k in range(500)]
    stamps += [499 * MS + shift + k * MS for k in range(2000) if k not in (700, 701, 1500)]
    g = gaps_of(stamps)
    assert g.time_base_shifts == 1 and g.on_grid
    assert (g.gaps, g.missing) == (3, 3)


# -- recorder -----------------------------------------------------------------------------
def test_redelivered_history_is_skipped_older_history_kept(tmp_path):
    rec = TopicRecorder(BagWriter(tmp_path / 'b'))
    rec.add('/js', JS)
    rec.subscribed('/js')
    for k in range(50, 100):                # live, source stamp = header stamp here
        assert rec.offer('/js', k * MS)
        rec.record('/js', stamped(k * MS), k * MS, k * MS)
    rec.subscribed('/js')                   # re-subscribed: history 0..119 delivered again
    kept = [k for k in range(0, 120) if rec.offer('/js', k * MS)]
    assert kept == list(range(0, 50)) + list(range(100, 120))
    st = rec.stats['/js']
    assert (st.received, st.duplicates, st.subscriptions) == (170, 50, 2)


def test_malformed_is_counted_not_written_and_counts_reach_the_metadata(tmp_path):
    bag = tmp_path / 'b'
    rec = TopicRecorder(BagWriter(bag), offered_qos=lambda name: [])
    rec.add('/js', JS)
    for k in range(100):
        if k in (10, 11):
            continue                         # lost on the way
        rec.offer('/js', k * MS + 1)
        rec.record('/js', stamped(k * MS), k * MS + 5, k * MS + 1)
    rec.offer('/js', 10**9)
    rec.reject('/js', 'failed to deserialize ROS message')
    rec.lost('/js', 3)
    # the middleware's 3 and the 2 stamp-gap periods may be the same samples: the
    # larger count is what is known lost, plus the malformed one
    assert rec.lost_total() == 3 + 1
    rec.matched('/js', 1)
    rec.matched('/js', -1)                   # an unmatch is no match
    lag = rec.summary(now_ns=150 * MS)['/js']['lag_ms']
    assert lag == 150 - 99
    rec.close()
    rec.close()                              # idempotent
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    custom = info['custom_data']
    assert custom['recorder.lost_total'] == '4'
    assert custom['recorder./js.writers_matched'] == '1'
    assert custom['recorder./js.malformed_skipped'] == '1'
    assert custom['recorder./js.missing_in_gaps'] == '2'
    assert custom['recorder./js.middleware_lost'] == '3'
    assert custom['recorder./js.recorded'] == '98'
    assert BagReader(bag).topics['/js'].count == 98
    assert rec.closed_count == 98


def test_write_failure_stops_recording_without_raising(tmp_path):
    class Broken:
        message_count = 0

        def has_topic(self, name):
            return True

        def write(self, *a):
            from swg_actuator.bag.writer import BagWriteError
            raise BagWriteError('writing /x: No space left on device')

        def set_custom_data(self, data):
            pass

        def close(self):
            pass
    rec = TopicRecorder(Broken())
    rec.add('/js', JS)
    rec.record('/js', stamped(0), 1, 1)
    assert rec.writer is None and 'No space left' in rec.write_error
    rec.record('/js', stamped(MS), 2, 2)     # counted, not written, no error
    assert rec.stats['/js'].recorded == 0


def test_unknown_topic_is_refused_loudly():
    with pytest.raises(KeyError):
        TopicRecorder().offer('/nobody', 1)


def test_history_redelivered_after_a_resubscription_is_no_counted_loss():
    # a recorder joining a running sim first subscribes volatile (no offers known yet),
    # records live states t1..t2, then re-subscribes transient-local when it sees the
    # offers: the sim's 5 s history arrives again (t2 - 5 s .. t2), of which t1..t2 are
    # duplicates.  The stamps recorded go back 5 s (a new time base) and then on
    # without a hole: the bag misses nothing, so nothing may be counted missing
    rec = TopicRecorder(None)
    rec.add('/js', JS)
    rec.subscribed('/js')

    def deliver(k):
        if rec.offer('/js', k * MS + 1, stamped(k * MS)):
            rec.record('/js', stamped(k * MS), k * MS + 5, k * MS + 1, write=False)
    for k in range(10_000, 10_600):          # live on the volatile subscription
        deliver(k)
    rec.subscribed('/js')
    for k in range(10_600 - 5000, 10_600):   # history, 600 of them already recorded
        deliver(k)
    for k in range(10_600, 12_000):          # live again
        deliver(k)
    st = rec.stats['/js']
    assert st.duplicates == 600
    assert st.gaps.missing == 0


def test_a_real_gap_after_redelivered_history_is_still_counted():
    rec = TopicRecorder(None)
    rec.add('/js', JS)

    def deliver(k):
        if rec.offer('/js', k * MS + 1, stamped(k * MS)):
            rec.record('/js', stamped(k * MS), k * MS + 5, k * MS + 1, write=False)
    for k in range(10_000, 10_600):
        deliver(k)
    for k in range(10_600 - 5000, 10_600):
        deliver(k)
    for k in range(10_650, 12_000):          # 50 states lost after the history
        deliver(k)
    assert rec.stats['/js'].gaps.missing == 50


@pytest.mark.parametrize('metadata_newer', [False, True])
def test_killed_recorders_counts_describe_exactly_the_data_on_disk(tmp_path, metadata_newer):
    # a SIGKILLed recorder leaves metadata.yaml from its last provisional rewrite (every
    # 5 s), older or newer than the last chunk on disk: counted losses then exceeded or
    # fell short of what the bag misses.  The counts stored with each flushed chunk do not
    from swg_actuator.bag.recover import recover
    bag = tmp_path / 'killed'
    w = BagWriter(bag, flush_interval=3600.0, metadata_interval=0.0)
    rec = TopicRecorder(w)
    rec.add('/js', JS)

    def deliver(ks):
        for k in ks:
            rec.offer('/js', k * MS + 1)
            rec.record('/js', stamped(k * MS), k * MS + 5, k * MS + 1)
    deliver(range(0, 300))
    w.set_custom_data(rec.custom_data())
    w._write_metadata()                      # provisional metadata: nothing missing yet
    deliver(list(range(300, 500)) + list(range(520, 700)))     # 20 lost
    w.flush()                                # on disk: 0..699 and the count of 20
    deliver(list(range(700, 800)) + list(range(830, 900)))     # 30 more, not on disk
    if metadata_newer:
        w.set_custom_data(rec.custom_data())
        w._write_metadata()                  # provisional metadata counts 50
    # killed here: the open chunk never reaches the file
    recover(bag)
    stamps = sorted(header_stamp_ns(m.data) for m in BagReader(bag).messages(
        ['/js'], decode=False))
    missing = (stamps[-1] - stamps[0]) // MS + 1 - len(stamps)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert missing == 20
    assert meta['custom_data']['recorder./js.missing_in_gaps'] == '20'
    assert meta['custom_data']['recorder.lost_total'] == '20'


@pytest.mark.parametrize('seq_step, missing', [(1, 0), (2011, 2010)])
def test_publication_sequence_numbers_tell_a_time_base_shift_from_a_loss(seq_step, missing):
    # a 600 s soak: sim_node stalled 2010.98 ms and moved its time base; on a 1 ms grid
    # that is 2011 periods within 1.8 % (inside the ±2 % grid test), so 2010 states
    # never published were counted missing.  The sequence number says whether the
    # publisher wrote anything in between
    rec = TopicRecorder(None)
    rec.add('/js', JS)
    t = [k * MS for k in range(1000)]
    t += [t[-1] + 2_010_982_000 + k * MS for k in range(1000)]
    seqs = list(range(1, 1001)) + [1000 + seq_step + k for k in range(1000)]
    for s, q in zip(t, seqs):
        rec.offer('/js', s + 1, stamped(s), q)
        rec.record('/js', stamped(s), s + 5, s + 1, write=False, seq=q)
    g = rec.stats['/js'].gaps
    assert g.missing == missing
    assert g.time_base_shifts == (1 if missing == 0 else 0)


def test_a_late_joiner_counts_what_its_writer_skipped_not_what_came_before_it():
    # a recorder restarted beside a running loop reported 5-35 samples lost per topic
    # (Fast DDS's message_lost for a volatile late joiner: the samples published before
    # it matched), while the long-lived recorder held every message of its span
    rec = TopicRecorder(None)
    rec.add('/setpoint', JS)                  # stamped off grid: no stamp-gap count
    rec.matched('/setpoint', 1)
    rec.lost('/setpoint', 14)                 # reported as the reader matched
    for n in range(5001, 5101):
        if n in (5040, 5041, 5042):
            continue                          # lost on the way
        rec.offer('/setpoint', n * MS + 1, seq=n)
        rec.record('/setpoint', stamped(n * 1_003_000), n * MS, n * MS + 1, seq=n)
    st = rec.stats['/setpoint']
    assert (st.sequence.missing, st.middleware_lost) == (3, 14)
    assert rec.lost_total() == 3
    row = rec.summary()['/setpoint']
    assert (row['missing_in_sequence'], row['middleware_lost']) == (3, 14)
    # a malformed message has its number: it is counted once, as malformed
    rec.offer('/setpoint', 6000 * MS, seq=5101)
    rec.reject('/setpoint', 'failed to deserialize ROS message')
    rec.offer('/setpoint', 6001 * MS, seq=5102)
    assert rec.lost_total() == 3 + 1
    # a second writer interleaves its numbers: the middleware's count is used instead
    rec.matched('/setpoint', 1)
    rec.offer('/setpoint', 6002 * MS, seq=17)
    assert not st.sequence.valid and rec.lost_total() == 14 + 1
    assert rec.summary()['/setpoint']['missing_in_sequence'] == -1


def test_sequence_numbers_restart_with_a_restarted_writer_and_ignore_history():
    g = SequenceGaps(restart=100)
    for n in (900, 901, 903):
        g.add(n)
    for n in range(850, 904):                 # history delivered again: nothing changes
        g.add(n)
    assert (g.missing, g.newest) == (1, 903)
    for n in (1, 2, 4):                       # the writer restarted, numbering from 1
        g.add(n)
    assert (g.missing, g.newest) == (2, 4)
    g.add(None)                               # a message without a number: no count
    assert g.valid
    assert not SequenceGaps().valid           # nothing numbered yet: not a count


def test_stamps_a_writer_never_published_are_no_loss_when_its_numbers_run_on():
    # restarted recorders counted 133 "missing" gear_torque, gear_deflection and
    # joint_commands messages in an hour: sim_node publishes only the newest state of a
    # catch-up burst there, and the writer's numbers ran on across every such gap
    rec = TopicRecorder(None)
    rec.add('/gear_torque', 'geometry_msgs/msg/WrenchStamped')
    seq = 0
    # a 5-period burst in the recorder's first messages, while the period is learned
    for k in list(range(0, 10)) + list(range(14, 1000)):
        seq += 1
        rec.offer('/gear_torque', k * MS + 1, seq=seq)
        rec.record('/gear_torque', stamped(k * MS), k * MS, k * MS + 1, seq=seq)
    st = rec.stats['/gear_torque']
    assert st.gaps.gaps == 1 and st.gaps.missing == 4       # the stamps alone: 4 missing
    assert st.sequence.missing == 0 and rec.lost_total() == 0
    # a re-subscription (silent topic, QoS change) matches the same writer again: still
    # one writer, numbers still valid, and what was lost in between is counted
    rec.matched('/gear_torque', 1)
    rec.subscribed('/gear_torque')
    rec.matched('/gear_torque', 1)
    rec.offer('/gear_torque', 2000 * MS, seq=seq + 11)
    assert st.sequence.valid and rec.lost_total() == 10
