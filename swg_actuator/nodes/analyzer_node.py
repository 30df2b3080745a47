"""analyzer_node: record the loop to a rosbag2 MCAP bag and publish the online phase lag.

Wiring only.  A recorder thread (:class:`~swg_actuator.nodes.recorder_loop.RecorderLoop`)
takes every subscribed message serialized; :class:`~swg_actuator.bag.recording.
TopicRecorder` skips re-delivered history, counts gaps and writes the bag.  Each message
is decoded first: one that cannot be decoded is counted and skipped (never written,
never fatal).  ``setpoint`` and ``joint_states`` also go to the
:class:`~swg_actuator.analysis.worker.AnalysisWorker`, whose own thread runs the online
analysis and publishes ``analysis/phase_lag`` (std_msgs/Float64, deg, positive = output
lags) and ``/diagnostics``; the executor keeps only the parameter services and two
steady-clock timers, so it answers at once whatever the analysis costs.

With ``use_sim_time`` the recorder thread takes ``/clock`` itself and sets the node
clock from it (rclpy would otherwise run a 1 kHz /clock callback through the executor).
"""

import sys

import swg_actuator.nodes.one_blas_thread  # noqa: F401 - first: before NumPy loads
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from std_msgs.msg import Float64

from swg_actuator.analysis.online import OnlineAnalyzer
from swg_actuator.analysis.worker import AnalysisWorker
from swg_actuator.bag.recording import LOOP_TOPIC_TYPES, TopicRecorder
from swg_actuator.bag.writer import BagWriteError, BagWriter, default_bag_path
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.analyzer_support import (analysis_status, JointFeed, ParameterPoll,
                                                 PERIODIC_TOPICS, recorder_status,
                                                 resubscribe_silent, SilenceWatch)
from swg_actuator.nodes.heap import heap_values
from swg_actuator.nodes.node_parameters import ANALYZER_NODE_SCHEMA
from swg_actuator.nodes.recorder_loop import decoder_for, offers, RecorderLoop
from swg_actuator.nodes.ros_params import SchemaParameters
from swg_actuator.nodes.runtime import run_node
from swg_actuator.schema import ParameterError

__all__ = ['AnalyzerNode', 'main']

_LIVE = ('excitation_frequency', 'window_periods', 'ratio')


class AnalyzerNode(Node):
    """Recorder and online loop analyzer (see module docstring)."""

    #: What ``--help`` lists.
    SCHEMAS = (ANALYZER_NODE_SCHEMA,)

    def __init__(self):
        super().__init__('analyzer_node')
        self.params = SchemaParameters(self, self.SCHEMAS, check=self._check, apply=self._apply)
        v = self.params.values
        self._sim_time = self.get_parameter('use_sim_time').value
        if self._sim_time:
            # the recorder thread feeds the clock from /clock (see _on_message)
            self.destroy_subscription(self._time_source._clock_sub)
            self._time_source._clock_sub = None
        self.bag_path = v['bag_path'] or default_bag_path()
        writer, error = None, ''
        if v['record']:
            try:
                writer = BagWriter(self.bag_path, max_duration=v['max_bag_duration'],
                                   max_size=v['max_bag_size'])
                self.get_logger().info(f'recording to {self.bag_path}')
            except BagWriteError as exc:
                error = str(exc)
                self.get_logger().error(f'not recording: {exc}')
        self.recorder = TopicRecorder(
            writer, offered_qos=lambda name: [o.metadata() for o in offers(self, name)])
        self.recorder.write_error = error
        self.worker = AnalysisWorker(OnlineAnalyzer(
            window_periods=v['window_periods'], excitation_frequency=v['excitation_frequency'],
            ratio=v['ratio'] or None), self._on_outcome)   # 0: not known until sim_node says
        self.loop = RecorderLoop(self, self._on_message, self.recorder.lost, self._on_error,
                                 self.recorder.subscribed, self.recorder.matched)
        self._lag_pub = self.create_publisher(Float64, 'analysis/phase_lag', 10)
        self._diag_pub = self.create_publisher(diag.DiagnosticArray, '/diagnostics', 10)
        known = {self.resolve_topic_name(k): t for k, t in LOOP_TOPIC_TYPES.items()}
        self._recorded = {self.resolve_topic_name(n) for n in v['topics']}
        self._feeds = {self.resolve_topic_name('joint_states'): 'js',
                       self.resolve_topic_name('setpoint'): 'sp'}
        if self._sim_time:
            self._feeds['/clock'] = 'clock'
        self._types, self._decoders, self._publisher_counts = {}, {}, {}
        self.recorder.silence = SilenceWatch(periodic={
            self.resolve_topic_name(n) for n in PERIODIC_TOPICS} | set(self._feeds))
        self._feed = JointFeed(self.worker, v['input_joint'], v['output_joint'])
        for name in sorted(self._recorded | set(self._feeds)):
            self._add_topic(name, known.get(name))
        self._polls = []
        if v['ratio'] == 0.0:
            self._polls.append(ParameterPoll(self, 'sim_node', ['gear.ratio'],
                                             self._on_sim_ratio))
        if v['excitation_frequency'] == 0.0:
            self._polls.append(ParameterPoll(self, 'setpoint_node', ['frequency', 'waveform'],
                                             self._on_setpoint_params))
        # steady: a fast simulated clock must not speed the analysis up, nor a paused one stop it
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._analysis_timer = self.create_timer(1.0 / v['publish_rate'], self.worker.request,
                                                 clock=steady)
        self._graph_timer = self.create_timer(0.25, self._on_graph_timer, clock=steady)

    # -- parameters -----------------------------------------------------------------------
    def _check(self, changes, values):
        # validation only: a refused set must change nothing
        if changes.get('ratio', None) == 0.0 and values['ratio'] != 0.0:
            raise ParameterError('ratio = 0.0 refused: reading gear.ratio from sim_node '
                                 'is chosen at start-up only, allowed [-1000, 1000] '
                                 'without 0 while running')

    def _apply(self, changes):
        self.worker.configure(**{k: changes[k] for k in _LIVE if k in changes})
        if 'publish_rate' in changes:
            self._analysis_timer.timer_period_ns = int(1e9 / changes['publish_rate'])

    def _on_sim_ratio(self, values):
        ratio = values['gear.ratio']
        if isinstance(ratio, float) and ratio != 0.0:
            self.worker.configure(ratio=ratio)
            return True          # got it; gear.ratio changes are rare
        return False

    def _on_setpoint_params(self, values):
        f, waveform = values['frequency'], values['waveform']
        sine = waveform == 'sine' and isinstance(f, float) and f > 0
        self.worker.configure(excitation_frequency=f if sine else 0.0)   # 0: estimate
        return False             # keep following setpoint_node

    # -- topics ---------------------------------------------------------------------------
    def _add_topic(self, name, type_name):
        self._types[name] = type_name
        self.recorder.add(name, type_name)
        if type_name is None:
            return                                   # typed from the graph when it appears
        try:
            self._decoders[name] = decoder_for(type_name)
            self.loop.adapt(name, type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().warn(f'cannot record {name} ({type_name}): {exc}')
            self._types[name] = None
            self._decoders.pop(name, None)

    def _on_graph_timer(self):
        graph = dict(self.get_topic_names_and_types())
        for name, type_name in list(self._types.items()):
            types = graph.get(name)
            if not types:
                continue
            if type_name is None:
                self._add_topic(name, types[0])
            else:
                self.loop.adapt(name, type_name)        # if the publishers' QoS changed
            self._publisher_counts[name] = n = self.count_publishers(name)
            self.recorder.silence.update(name, n)    # periodic topics only: silence is a fault
        resubscribe_silent(self.recorder.silence, self.recorder.summary(), self.loop,
                           self.get_logger())
        for poll in self._polls:
            poll.poll()
        try:
            if self.recorder.writer is not None:
                self.recorder.writer.maybe_flush()     # quiet topics: bound the open chunk
        except BagWriteError as exc:
            self.recorder.write_error = str(exc)
            self.recorder.close()

    # -- recorder thread ------------------------------------------------------------------
    def _on_message(self, name, data, info):
        src = info.get('source_timestamp', 0)
        seq = info.get('publication_sequence_number')
        if not self.recorder.offer(name, src, data, seq):
            return                                     # history delivered again
        try:
            msg = self._decoders[name](data)
        except Exception as exc:  # noqa: BLE001 - untrusted bytes: rclpy raises RMWError
            self.recorder.reject(name, f'{type(exc).__name__}: {exc}')
            self.get_logger().warn(f'{name}: undecodable message skipped ({len(data)} bytes)',
                                   throttle_duration_sec=5.0)
            return
        kind = self._feeds.get(name)
        if kind == 'clock':
            self._time_source.clock_callback(msg)
        # the middleware's receive stamp is exact even when this thread runs late; under
        # simulated time the node clock is the recording time base (as in rosbag2)
        log_ns = 0 if self._sim_time else info.get('received_timestamp', 0)
        log_ns = log_ns or self.get_clock().now().nanoseconds
        self.recorder.record(name, data, log_ns, src, write=name in self._recorded, seq=seq)
        if kind == 'js' or kind == 'sp':
            self._feed.add(kind, msg)

    def _on_error(self, name, exc):
        self.recorder.reject(name, f'{type(exc).__name__}: {exc}')
        self.get_logger().error(f'{name}: message handling failed: {exc!r}',
                                throttle_duration_sec=5.0)

    # -- analysis thread ------------------------------------------------------------------
    def _on_outcome(self, outcome):
        if not self.context.ok():
            return
        try:
            s = outcome.result.sine if outcome.result is not None else None
            if s is not None:
                self._lag_pub.publish(Float64(data=float(s.phase_lag_deg)))
            ana = analysis_status(outcome, self.worker.analyzer.ratio)
            ana.values += diag.key_values(self._feed.unmatched_values())
            now = self.get_clock().now()
            rec = recorder_status(self.recorder, self.params.values['record'], self.bag_path,
                                  now.nanoseconds, dict(self._publisher_counts))
            rec.values += diag.key_values(heap_values())     # malloc's own figures
            if self.recorder.writer is not None:
                self.recorder.writer.set_custom_data(self.recorder.custom_data())
            self._diag_pub.publish(diag.diagnostic_array(now.to_msg(), [ana, rec]))
        except Exception as exc:  # noqa: BLE001 - the analysis thread must go on
            if self.context.ok():   # else SIGINT/SIGTERM shut the context down meanwhile
                self.get_logger().error(f'publishing the analysis failed: {exc!r}',
                                        throttle_duration_sec=5.0)

    # -- lifecycle ------------------------------------------------------------------------
    def start(self):
        """Start the recorder and analysis threads (run_node calls it before spinning)."""
        self.loop.start()
        self.worker.start()

    def stop(self):
        """Stop both threads, record what is still queued, close the bag."""
        self.worker.stop()
        self.loop.stop()
        self.close_bag()

    def close_bag(self):
        """Finish the bag (MCAP summary, metadata.yaml with custom_data); idempotent."""
        had = self.recorder.writer is not None
        self.recorder.close()
        if had:
            text = f'bag closed: {self.bag_path} ({self.recorder.closed_count} messages)'
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after SIGINT rosout is gone; the console still wants to know
                print(f'[analyzer_node] {text}', file=sys.stderr, flush=True)


def main(args=None):
    """Run analyzer_node until SIGINT/SIGTERM, then close the bag completely."""
    return run_node(AnalyzerNode, 'analyzer_node', args, own_signals=True, reader_queues=True)


if __name__ == '__main__':
    raise SystemExit(main())
