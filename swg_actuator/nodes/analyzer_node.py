"""analyzer_node: record the loop to a rosbag2 MCAP bag and publish the online phase lag.

Wiring only: serialized (``raw``) subscriptions feed :class:`~swg_actuator.bag.writer.
BagWriter` untouched; ``setpoint`` and ``joint_states`` are also deserialized into the
:class:`~swg_actuator.analysis.online.OnlineAnalyzer`, whose figures go out on
``analysis/phase_lag`` (std_msgs/Float64, deg, positive = output lags) and
``/diagnostics``.
"""

from contextlib import ExitStack
import importlib
import sys
import threading
import time

import numpy as np
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.serialization import deserialize_message

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..analysis.online import DEFAULT_WINDOW_PERIODS, OnlineAnalyzer
from ..bag.writer import BagWriteError, BagWriter, default_bag_path
from .polling import NeverScheduled
from .runtime import run_node

__all__ = ['AnalyzerNode', 'main', 'DEFAULT_TOPICS', 'KNOWN_TYPES']

DEFAULT_TOPICS = ['joint_states', 'joint_commands', 'setpoint', 'gear_torque', 'motor_torque',
                  'gear_deflection', 'load_torque', 'analysis/phase_lag', '/diagnostics',
                  '/parameter_events', '/clock']

#: Types of the loop's public topics, so they are subscribed before any publisher is up
#: (nothing of the first second is lost). Others are taken from the graph when they appear.
KNOWN_TYPES = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'joint_commands': 'sensor_msgs/msg/JointState',
    'setpoint': 'sensor_msgs/msg/JointState',
    'gear_torque': 'geometry_msgs/msg/WrenchStamped',
    'motor_torque': 'geometry_msgs/msg/WrenchStamped',
    'gear_deflection': 'geometry_msgs/msg/Vector3Stamped',
    'analysis/phase_lag': 'std_msgs/msg/Float64',
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'parameter_events': 'rcl_interfaces/msg/ParameterEvent',
}
# 1 kHz joint_states: a 5 s queue rides out a slow disk flush or a CPU-starved second
# without the middleware overwriting unread samples (keep_last).
_DEPTH = 5000
# Messages the recorder thread takes from one subscription per wake-up, so that one
# busy topic (a 5000-deep history replay) cannot hold the others back for long.
_BATCH = 500


def _msg_class(type_name):
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _duration(d):
    ns = d.nanoseconds
    return {'sec': int(ns // 1_000_000_000), 'nsec': int(ns % 1_000_000_000)}


def qos_dict(q):
    """Convert an rclpy QoSProfile to the metadata-v9 dict rosbag2 stores."""
    return {
        'history': q.history.name.lower(), 'depth': int(q.depth),
        'reliability': q.reliability.name.lower(), 'durability': q.durability.name.lower(),
        'deadline': _duration(q.deadline), 'lifespan': _duration(q.lifespan),
        'liveliness': q.liveliness.name.lower(),
        'liveliness_lease_duration': _duration(q.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(q.avoid_ros_namespace_conventions),
    }


def _kv(key, value):
    if isinstance(value, float):
        value = f'{value:.6g}'
    return KeyValue(key=key, value=str(value))


class _Topic:
    """Book-keeping of one recorded topic."""

    __slots__ = ('name', 'type', 'sub', 'reliable', 'received', 'lost', 'transient',
                 'first_source_ns', 'last_source_ns', 'skip')

    def __init__(self, name, type_name):
        self.name, self.type = name, type_name
        self.sub, self.reliable, self.received, self.lost = None, True, 0, 0
        self.transient = False       # subscribed transient-local (publishers keep history)
        self.first_source_ns = 0     # source stamps of the oldest and newest message
        self.last_source_ns = 0      # handled by the current subscription
        self.skip = (1, 0)           # after a re-subscription: stamps already handled


class AnalyzerNode(Node):
    """Recorder and online loop analyzer (see module docstring)."""

    def __init__(self):
        super().__init__('analyzer_node')
        self._declare_parameters()
        p = self.get_parameter
        self._record = p('record').value
        self._ratio_from_sim = p('ratio').value == 0.0
        self._freq_from_setpoint = p('excitation_frequency').value == 0.0
        self._output_joint = p('output_joint').value
        self._input_joint = p('input_joint').value
        self.analyzer = OnlineAnalyzer(
            window_periods=p('window_periods').value,
            excitation_frequency=p('excitation_frequency').value,
            ratio=p('ratio').value or 80.0)
        # The recorder thread takes messages straight from the subscriptions (as
        # sim_node's loop does): through the executor every 1 kHz message costs a
        # wait-set rebuild over all of the node's entities (measured: 126 % CPU at
        # 2000 msg/s, 73 % with the thread).  _sub_lock guards the subscription set,
        # _analysis_lock the online analyzer shared with the analysis timer.
        self._sub_lock = threading.Lock()
        self._analysis_lock = threading.Lock()
        self._analysis_failures = 0
        self._never = NeverScheduled()
        self._running = True
        self._thread = None
        self._t0_ns = None
        self._sim_time = self.get_parameter('use_sim_time').value
        self._gaps = 0
        self._last_js_stamp = None
        self._write_error = ''
        self.writer = None
        self.bag_path = p('bag_path').value or default_bag_path()
        if self._record:
            try:
                self.writer = BagWriter(self.bag_path)
                self.get_logger().info(f'recording to {self.bag_path}')
            except BagWriteError as exc:
                self._write_error = str(exc)
                self.get_logger().error(f'not recording: {exc}')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._lag_pub = self.create_publisher(Float64, 'analysis/phase_lag', 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._topics = {}
        self._analysis_names = {self.resolve_topic_name('joint_states'): 'js',
                                self.resolve_topic_name('setpoint'): 'sp'}
        self._recorded = set()
        for name in p('topics').value:
            known = KNOWN_TYPES.get(name.lstrip('/'))
            full = self.resolve_topic_name(name)
            self._recorded.add(full)
            self._topics[full] = _Topic(full, known)
            if known:
                self._subscribe(self._topics[full])
        # analysis topics are needed even when not recorded
        for full in self._analysis_names:
            if full not in self._topics:
                t = self._topics[full] = _Topic(full, 'sensor_msgs/msg/JointState')
                self._subscribe(t)
        self._sim_params = AsyncParameterClient(self, 'sim_node') \
            if self._ratio_from_sim else None
        self._sp_params = AsyncParameterClient(self, 'setpoint_node') \
            if self._freq_from_setpoint else None
        self._pending = {}
        self._analysis_timer = self.create_timer(1.0 / p('publish_rate').value,
                                                 self._on_analysis_timer)
        self._graph_timer = self.create_timer(0.25, self._on_graph_timer)
        self._flush_timer = self.create_timer(0.25, self._on_flush_timer)

    # -- parameters -----------------------------------------------------------------------
    def _declare_parameters(self):
        def desc(text, lo=None, hi=None, read_only=False, kind=None):
            d = ParameterDescriptor(description=text, read_only=read_only)
            if kind is not None:
                d.type = kind
            if lo is not None:
                d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
            return d

        self.declare_parameter('record', True, desc(
            'record the topics to an MCAP bag (bool, read-only)', read_only=True))
        self.declare_parameter('bag_path', '', desc(
            "bag directory (string, read-only); '' = ./swg_bags/rosbag2_<timestamp>",
            read_only=True))
        self.declare_parameter('topics', DEFAULT_TOPICS, desc(
            'topics to record (string array, read-only); relative names resolve in the '
            'node namespace; unknown types are taken from the graph', read_only=True,
            kind=ParameterType.PARAMETER_STRING_ARRAY))
        self.declare_parameter('excitation_frequency', 0.0, desc(
            'excitation frequency f in Hz, range [0, 500]; 0 = ask setpoint_node, '
            'else estimate from the setpoint', 0.0, 500.0))
        self.declare_parameter('window_periods', DEFAULT_WINDOW_PERIODS, desc(
            'analysis window in excitation periods, range [1, 100]', 1.0, 100.0))
        self.declare_parameter('publish_rate', 2.0, desc(
            'rate of analysis/phase_lag and /diagnostics in Hz, range [0.1, 50]', 0.1, 50.0))
        self.declare_parameter('ratio', 80.0, desc(
            'gear ratio i (dimensionless, signed) for the across-gear lag θ_m/i vs θ_o, '
            'range [-1000, 1000]; 0 = read gear.ratio from sim_node', -1000.0, 1000.0))
        self.declare_parameter('output_joint', 'output_joint', desc(
            'JointState name of the gear output (string, read-only)', read_only=True))
        self.declare_parameter('input_joint', 'input_joint', desc(
            'JointState name of the motor shaft (string, read-only)', read_only=True))

    def _on_set_parameters(self, params):
        for prm in params:
            if prm.name == 'ratio' and prm.value == 0.0 and not self._ratio_from_sim:
                return SetParametersResult(successful=False,
                                           reason='ratio 0 is only valid at start-up')
        for prm in params:
            if prm.name == 'excitation_frequency':
                self.analyzer.excitation_frequency = float(prm.value)
            elif prm.name == 'window_periods':
                self.analyzer.window_periods = float(prm.value)
            elif prm.name == 'ratio' and prm.value != 0.0:
                self.analyzer.ratio = float(prm.value)
            elif prm.name == 'publish_rate':
                self._analysis_timer.timer_period_ns = int(1e9 / prm.value)
        return SetParametersResult(successful=True)

    # -- subscriptions --------------------------------------------------------------------
    def _publishers_keep_history(self, name):
        infos = self.get_publishers_info_by_topic(name)
        return bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)

    def _subscribe(self, topic, reliable=True):
        with self._sub_lock:
            self._subscribe_locked(topic, reliable)

    def _subscribe_locked(self, topic, reliable):
        # Durability follows the publishers, as rosbag2 does: transient local when
        # every publisher keeps history (sim_node's state topics do), so what was
        # published before this reader matched is still delivered; volatile otherwise,
        # since a transient-local reader would not match a volatile publisher at all.
        transient = self._publishers_keep_history(topic.name)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_DEPTH,
                         reliability=(ReliabilityPolicy.RELIABLE if reliable
                                      else ReliabilityPolicy.BEST_EFFORT),
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                                     else DurabilityPolicy.VOLATILE))
        if topic.sub is not None:
            self.destroy_subscription(topic.sub)
            # The new reader is handed the publishers' history again: skip what the
            # old one already delivered (a contiguous range, the old reader being
            # reliable), but keep what is older: that was published before the old
            # reader matched and is exactly what the history is for.
            topic.skip = (topic.first_source_ns, topic.last_source_ns)
            topic.first_source_ns = topic.last_source_ns = 0
        topic.transient = transient

        def lost(info, topic=topic):
            topic.lost += info.total_count_change

        topic.sub = self.create_subscription(
            _msg_class(topic.type), topic.name, lambda data: None, qos, raw=True,
            callback_group=self._never,
            event_callbacks=SubscriptionEventCallbacks(message_lost=lost))
        topic.reliable = reliable

    # -- recorder thread ------------------------------------------------------------------
    def start(self):
        """Start the recorder thread (run_node calls it before spinning)."""
        self._thread = threading.Thread(target=self._run_recorder, name='recorder',
                                        daemon=True)
        self._thread.start()

    def _run_recorder(self):
        wait_set, size = None, -1
        while self._running:
            with self._sub_lock:
                subs = [(t, t.sub) for t in self._topics.values() if t.sub is not None]
                try:
                    with ExitStack() as stack:
                        for _, sub in subs:
                            stack.enter_context(sub.handle)
                        stack.enter_context(self.context.handle)
                        if size != len(subs):
                            wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0,
                                                      self.context.handle)
                            size = len(subs)
                        wait_set.clear_entities()
                        for _, sub in subs:
                            wait_set.add_subscription(sub.handle)
                        wait_set.wait(50_000_000)          # ns: wake to see _running
                    for topic, sub in subs:
                        self._drain(topic, sub)
                except Exception:
                    if self.context.ok() and self._running:
                        raise
                    return                                 # shutting down

    def _drain(self, topic, sub):
        kind = self._analysis_names.get(topic.name)
        for _ in range(_BATCH):
            with sub.handle:
                item = sub.handle.take_message(sub.msg_type, True)
            if item is None:
                return
            data, info = item
            src = info.get('source_timestamp', 0)
            if not (topic.skip[0] <= src <= topic.skip[1]):   # else seen before re-subscribing
                if src and not topic.first_source_ns:
                    topic.first_source_ns = src
                topic.last_source_ns = max(topic.last_source_ns, src)
                self._handle(topic, kind, data, info)

    def _handle(self, topic, kind, data, info):
        topic.received += 1
        if self.writer is not None and topic.name in self._recorded:
            self._record_message(topic, data, info)
        if kind is not None:
            self._feed(kind, deserialize_message(data, JointState))

    def _record_message(self, topic, data, info):
        # the middleware's receive stamp is exact even when the executor runs late; under
        # simulated time the node clock is the recording time base (as in rosbag2)
        now = info.get('received_timestamp', 0) if not self._sim_time else 0
        if not now:
            now = self.get_clock().now().nanoseconds
        try:
            if not self.writer.has_topic(topic.name):
                qos = [qos_dict(i.qos_profile)
                       for i in self.get_publishers_info_by_topic(topic.name)]
                self.writer.add_topic(topic.name, topic.type, qos or None)
            self.writer.write(topic.name, data, now,
                              info.get('source_timestamp') or now)
        except BagWriteError as exc:
            self._write_error = str(exc)
            self.get_logger().error(f'recording stopped: {exc}')
            self._close_writer()

    def _feed(self, kind, msg):
        with self._analysis_lock:
            self._feed_locked(kind, msg)

    def _feed_locked(self, kind, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._t0_ns is None:
            self._t0_ns = stamp
        t = (stamp - self._t0_ns) * 1e-9  # relative seconds keep full float resolution
        names = list(msg.name)
        if kind == 'sp':
            i = names.index(self._output_joint) if self._output_joint in names else 0
            if len(msg.position) > i:
                self.analyzer.add_setpoint(t, msg.position[i])
            return
        io = names.index(self._output_joint) if self._output_joint in names else 1
        ii = names.index(self._input_joint) if self._input_joint in names else 0
        if len(msg.position) <= max(io, ii):
            return
        tq = msg.effort[io] if len(msg.effort) > io else float('nan')
        self.analyzer.add_state(t, msg.position[ii], msg.position[io], tq)
        if self._last_js_stamp is not None and stamp - self._last_js_stamp > 1_500_000:
            self._gaps += 1  # more than 1.5 nominal 1 kHz periods between samples
        self._last_js_stamp = stamp

    # -- timers ---------------------------------------------------------------------------
    def _on_flush_timer(self):
        if self.writer is not None:
            try:
                self.writer.maybe_flush()
            except BagWriteError as exc:
                self._write_error = str(exc)
                self._close_writer()

    def _on_graph_timer(self):
        graph = dict(self.get_topic_names_and_types())
        for t in self._topics.values():
            types = graph.get(t.name)
            if t.type is None and types:
                t.type = types[0]
                try:
                    self._subscribe(t)
                except (ImportError, AttributeError) as exc:
                    self.get_logger().warn(f'cannot record {t.name} ({t.type}): {exc}')
                    t.type = None
            elif t.sub is not None and types:
                infos = self.get_publishers_info_by_topic(t.name)
                if t.reliable and infos and all(
                        i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                        for i in infos):
                    self._subscribe(t, reliable=False)  # else we would never match them
                elif not t.transient and self._publishers_keep_history(t.name):
                    self._subscribe(t, reliable=t.reliable)   # fetch their history
        self._poll_parameters()

    def _poll_parameters(self):
        if self._sim_params is not None and 'sim' not in self._pending \
                and self._sim_params.services_are_ready():
            fut = self._sim_params.get_parameters(['gear.ratio'])
            self._pending['sim'] = fut
            fut.add_done_callback(self._on_sim_params)
        if self._sp_params is not None and 'sp' not in self._pending \
                and self._sp_params.services_are_ready():
            fut = self._sp_params.get_parameters(['frequency', 'waveform'])
            self._pending['sp'] = fut
            fut.add_done_callback(self._on_setpoint_params)

    def _on_sim_params(self, fut):
        try:
            v = fut.result().values[0]
            if v.type == ParameterType.PARAMETER_DOUBLE and v.double_value != 0.0:
                self.analyzer.ratio = v.double_value
                self._sim_params = None  # got it; gear.ratio changes are rare
        except Exception as exc:  # noqa: BLE001 - a remote failure must not stop the node
            self.get_logger().warn(f'reading sim_node gear.ratio failed: {exc}')
        self._pending.pop('sim', None)

    def _on_setpoint_params(self, fut):
        try:
            f, w = fut.result().values
            if w.string_value == 'sine' and f.type == ParameterType.PARAMETER_DOUBLE \
                    and f.double_value > 0:
                self.analyzer.excitation_frequency = f.double_value
            else:
                self.analyzer.excitation_frequency = 0.0  # estimate from the data
        except Exception as exc:  # noqa: BLE001
            self.get_logger().warn(f'reading setpoint_node parameters failed: {exc}')
        self._pending.pop('sp', None)

    def _on_analysis_timer(self):
        try:
            self._publish_analysis()
        except _rclpy.RCLError:
            if self.context.ok():
                raise
            # SIGINT/SIGTERM shut the context down between the check and the publish

    def _publish_analysis(self):
        if not self.context.ok():
            return
        t_start = time.perf_counter()
        failure = None
        with self._analysis_lock:
            try:
                result = self.analyzer.update()
            except (ValueError, np.linalg.LinAlgError) as exc:
                # A window the analysis cannot use (too sparse, degenerate) is
                # reported, never fatal: the recorder must keep running.
                result, failure = None, str(exc)
                self._analysis_failures += 1
                self.get_logger().warn(f'analysis skipped: {exc}',
                                       throttle_duration_sec=5.0)
        status = DiagnosticStatus(name='analyzer_node: analysis', hardware_id='swg_actuator')
        status.level = DiagnosticStatus.OK
        values = [_kv('analysis_failures', self._analysis_failures)]
        if failure is not None:
            status.level = DiagnosticStatus.WARN
            status.message = f'analysis skipped: {failure}'
        elif result is None:
            status.level = DiagnosticStatus.WARN
            status.message = 'waiting for setpoint and joint_states'
        else:
            values.append(_kv('waveform', result.waveform))
            status.message = f'waveform {result.waveform}'
            if result.sine is not None:
                s = result.sine
                self._lag_pub.publish(Float64(data=float(s.phase_lag_deg)))
                status.message = (f'phase lag {s.phase_lag_deg:.2f} deg at '
                                  f'{s.frequency_hz:.4g} Hz')
                for k, v in s.as_dict().items():
                    values.append(_kv(k, v))
            for i, st in enumerate(result.steps[-1:]):
                for k, v in st.as_dict().items():
                    values.append(_kv(f'step.{k}', v))
            if result.limit_cycle is not None:
                for k, v in result.limit_cycle.as_dict().items():
                    values.append(_kv(f'limit_cycle.{k}', v))
        values.append(_kv('ratio', self.analyzer.ratio))
        values.append(_kv('analysis_ms', (time.perf_counter() - t_start) * 1e3))
        status.values = values
        arr = DiagnosticArray(status=[status, self._recorder_status()])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(arr)

    def _recorder_status(self):
        st = DiagnosticStatus(name='analyzer_node: recorder', hardware_id='swg_actuator')
        counts = self.writer.counts() if self.writer is not None else {}
        lost = sum(t.lost for t in self._topics.values())
        if self._write_error:
            st.level = DiagnosticStatus.ERROR
            st.message = f'not recording: {self._write_error}'
        elif not self._record:
            st.level = DiagnosticStatus.OK
            st.message = 'recording disabled (record:=false)'
        elif lost:
            st.level = DiagnosticStatus.WARN
            st.message = f'{lost} messages lost by the middleware'
        else:
            st.level = DiagnosticStatus.OK
            st.message = f'recording {sum(counts.values())} messages'
        st.values = [_kv('bag_path', self.bag_path), _kv('dropped', lost),
                     _kv('joint_states_stamp_gaps', self._gaps)]
        st.values += [_kv(f'recorded {n}', c) for n, c in sorted(counts.items())]
        # Publishers this node's participant has discovered: a writer can see a reader
        # matched before the reader has matched the writer, and samples sent in that
        # window never reach a volatile reader; a test (or a careful user) starts
        # publishing only once this count is up.
        st.values += [_kv(f'publishers {t.name}', self.count_publishers(t.name))
                      for t in self._topics.values() if t.sub is not None]
        return st

    # -- shutdown -------------------------------------------------------------------------
    def _close_writer(self):
        w, self.writer = self.writer, None
        if w is not None:
            try:
                w.close()
            except BagWriteError as exc:
                self._write_error = str(exc)

    def stop(self):
        """Stop the recorder thread, record what is still queued, close the bag."""
        self._running = False
        if self._thread is not None:
            self._thread.join(2.0)
        if self.context.ok():
            with self._sub_lock:
                for t in self._topics.values():
                    if t.sub is not None:
                        self._drain(t, t.sub)
        self.close_bag()

    def close_bag(self):
        """Finish the bag (MCAP summary and metadata.yaml); safe to call twice."""
        w = self.writer
        self._close_writer()
        if w is not None:
            text = f'bag closed: {self.bag_path} ({w.message_count} messages)'
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after SIGINT rosout is gone; the console still wants to know
                print(f'[analyzer_node] {text}', file=sys.stderr, flush=True)


def main(args=None):
    """Run analyzer_node until SIGINT/SIGTERM, then close the bag completely."""
    return run_node(AnalyzerNode, 'analyzer_node', args, own_signals=True)


if __name__ == '__main__':
    raise SystemExit(main())
