"""analyzer_node's small ROS helpers: asking other nodes for parameters, its diagnostics.

* :class:`ParameterPoll` asks another node (sim_node's ``gear.ratio``, setpoint_node's
  ``frequency``/``waveform``) through its parameter services, one request at a time,
  at most every ``period`` seconds, until the answer is taken.
* :func:`analysis_status` and :func:`recorder_status` build the two DiagnosticStatus
  of ``/diagnostics`` from an :class:`~swg_actuator.analysis.worker.AnalysisOutcome`
  and a :class:`~swg_actuator.bag.recording.TopicRecorder`.
"""

import time

from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from swg_actuator.nodes import diagnostics as diag
from swg_actuator.stamps import ns_to_text

__all__ = ['ParameterPoll', 'JointFeed', 'analysis_status', 'recorder_status', 'SilenceWatch',
           'SILENT_WARN_S', 'RESUBSCRIBE_MAX_S', 'PERIODIC_TOPICS', 'resubscribe_silent']


class ParameterPoll:
    """Poll ``names`` of ``target`` until ``on_values`` returns True.

    Parameters
    ----------
    node : rclpy.node.Node
        Asking node (its executor runs the responses).
    target : str
        Node name, e.g. ``'sim_node'``.
    names : sequence of str
        Parameters to get.
    on_values : callable(dict) -> bool
        Gets ``{name: value}``; True ends the polling (the value was taken).
    period : float
        Shortest time between two requests (s, steady clock).
    """

    def __init__(self, node, target, names, on_values, period=2.0):
        self._node = node
        self._client = AsyncParameterClient(node, target)
        self._target, self._names = target, list(names)
        self._on_values = on_values
        self._period = float(period)
        self._next = 0.0
        self._pending = None
        self.done = False

    def poll(self):
        """Send a request if none is pending, the period elapsed and the services are up."""
        now = time.monotonic()
        if self.done or self._pending is not None or now < self._next:
            return
        self._next = now + self._period
        if not self._client.services_are_ready():
            return
        self._pending = self._client.get_parameters(self._names)
        self._pending.add_done_callback(self._on_done)

    def _on_done(self, fut):
        self._pending = None
        try:
            values = {n: Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                      for n, v in zip(self._names, fut.result().values)}
            self.done = bool(self._on_values(values))
        except Exception as exc:  # noqa: BLE001 - a remote failure must not stop the node
            self._node.get_logger().warn(f'reading {self._target} parameters failed: {exc}',
                                         throttle_duration_sec=30.0)


class JointFeed:
    """Pick θ_ref, θ_m, θ_o, T_g out of decoded JointStates by joint name, into the worker.

    Names are looked up, never guessed: a message without the configured joints is
    counted (``unmatched``) and not used.  ``m`` is a
    :class:`~swg_actuator.nodes.raw_message.JointStateView` (``stamp_ns``, ``name``,
    ``position``, ``effort``).
    """

    def __init__(self, worker, input_joint, output_joint):
        self._worker = worker
        self._input, self._output = input_joint, output_joint
        self.unmatched = {'setpoint': 0, 'joint_states': 0}

    def add(self, kind, m):
        """Feed a setpoint (``kind`` 'sp') or joint_states ('js') message."""
        names = m.name
        if kind == 'sp':
            if self._output not in names:
                self.unmatched['setpoint'] += 1
                return
            i = names.index(self._output)
            if len(m.position) > i:
                self._worker.add_setpoint(m.stamp_ns, m.position[i])
            return
        if self._output not in names or self._input not in names:
            self.unmatched['joint_states'] += 1
            return
        io, ii = names.index(self._output), names.index(self._input)
        if len(m.position) > max(io, ii):
            tq = m.effort[io] if len(m.effort) > io else float('nan')
            self._worker.add_state(m.stamp_ns, m.position[ii], m.position[io], tq)

    def unmatched_values(self):
        """Return ``{'unmatched_joint_names <topic>': count}`` for the non-zero counts."""
        return {f'unmatched_joint_names {k}': n for k, n in self.unmatched.items() if n}


def analysis_status(outcome, ratio):
    """Return the ``analyzer_node: analysis`` status of one analysis run."""
    values = {'analysis_failures': outcome.failures}
    result = outcome.result
    if outcome.failure:
        level, message = diag.WARN, f'analysis skipped: {outcome.failure}'
    elif result is None:
        level, message = diag.WARN, 'waiting for setpoint and joint_states'
    else:
        level, message = diag.OK, f'waveform {result.waveform}'
        values['waveform'] = result.waveform
        if result.sine is not None:
            s = result.sine
            message = f'phase lag {s.phase_lag_deg:.2f} deg at {s.frequency_hz:.4g} Hz'
            values.update(s.as_dict())
            if outcome.stamp0_ns is not None:
                # t_start/t_end count from the first sample taken; the stamps name the
                # window in the recording's own time base (a bag's header stamps)
                t0 = outcome.stamp0_ns
                values['window_start_stamp'] = ns_to_text(t0 + round(s.t_start * 1e9))
                values['window_end_stamp'] = ns_to_text(t0 + round(s.t_end * 1e9))
        for st in result.steps[-1:]:
            values.update({f'step.{k}': v for k, v in st.as_dict().items()})
        if result.limit_cycle is not None:
            values.update({f'limit_cycle.{k}': v
                           for k, v in result.limit_cycle.as_dict().items()})
    values['ratio'] = float(ratio) if ratio else 0.0     # 0: not known (yet)
    values['analysis_ms'] = outcome.elapsed_s * 1e3
    return diag.status('analyzer_node: analysis', level, message, values)


#: Seconds a topic may have publishers and deliver nothing before the recorder says so.
SILENT_WARN_S = 5.0
#: Longest wait (s) between two new subscriptions of a topic that stays silent.
RESUBSCRIBE_MAX_S = 60.0
#: Topics published every period while their publishers run (relative names): silence
#: on them is a fault.  Commands are not: a ros2_control stack at rest sends none.
PERIODIC_TOPICS = ('joint_states', 'motor_states', 'gear_torque', 'motor_torque',
                   'gear_deflection', 'setpoint', '/clock')


class SilenceWatch:
    """Since when each topic has had publishers (ns), until it delivers something.

    A recorder that sees a publisher but receives nothing (seen with Fast DDS, over
    shared memory and over UDP, in 2–3 of 20 recorders restarted beside a running
    loop) has no stamps to count a loss from; the time without data is what can be
    reported, and a new subscription is what can be tried (:meth:`due`: after
    :data:`SILENT_WARN_S`, then at doubling intervals, counted in
    :attr:`resubscriptions`).  Only the ``periodic`` topics are watched (None: every
    topic updated): not event topics such as /parameter_events, nor commands, whose
    publishers may stay quiet for good (TopicBasedSystem sends none while a robot
    rests).
    """

    def __init__(self, clock_ns=time.monotonic_ns, periodic=None):
        self._clock_ns = clock_ns
        self._periodic = None if periodic is None else frozenset(periodic)
        self._since = {}
        self._tried = {}
        #: New subscriptions made per topic because it stayed silent.
        self.resubscriptions = {}

    def update(self, topic: str, publishers: int) -> None:
        """Note the publisher count of ``topic`` now (ignored if it is not periodic)."""
        if self._periodic is not None and topic not in self._periodic:
            return
        if publishers <= 0:
            self._since.pop(topic, None)
            self._tried.pop(topic, None)
        else:
            self._since.setdefault(topic, self._clock_ns())

    def due(self, received) -> list:
        """Return the silent topics due for a new subscription now, and count them.

        A topic is due once it has had publishers for :data:`SILENT_WARN_S` with
        nothing in ``received`` (topic names that delivered anything), and again after
        twice the previous wait (10, 20, 40 s, ... at most :data:`RESUBSCRIBE_MAX_S`):
        a publisher that is slow to start (sim_node compiling its kernels) must not
        have its new reader replaced before it can match.
        """
        now = self._clock_ns()
        out = []
        for t, t0 in self._since.items():
            n = self.resubscriptions.get(t, 0)
            wait = min(SILENT_WARN_S * 2 ** n, RESUBSCRIBE_MAX_S)
            if t not in received and (now - self._tried.get(t, t0)) * 1e-9 > wait:
                self._tried[t] = now
                self.resubscriptions[t] = n + 1
                out.append(t)
        return out

    def silent(self, summary):
        """Return {topic: seconds with publishers and nothing received} beyond the limit."""
        now = self._clock_ns()
        return {t: (now - t0) * 1e-9 for t, t0 in list(self._since.items())   # any thread
                if t not in summary and (now - t0) * 1e-9 > SILENT_WARN_S}


def resubscribe_silent(silence, received, loop, logger):
    """Subscribe again to the topics ``silence`` finds due (a reader never delivered to).

    ``received``: the topics that delivered anything; ``loop`` (a RecorderLoop) makes
    the new subscriptions; ``logger`` warns once for each.  Returns their topics.
    """
    done = [t for t in silence.due(received) if loop.resubscribe(t)]
    for t in done:
        if silence.resubscriptions[t] == 1:       # later ones: counted in /diagnostics
            logger.warn(f'{t}: nothing received although published; subscribed again')
    return done


def recorder_status(recorder, record, bag_path, now_ns, publishers):
    """Return the ``analyzer_node: recorder`` status.

    WARN when anything was lost (middleware losses, missing messages in stamp gaps,
    malformed messages skipped), with the counts per topic, or when a topic has had
    publishers for more than :data:`SILENT_WARN_S` and delivered nothing (the
    recorder's ``silence``, a :class:`SilenceWatch`); ERROR when the bag cannot be
    written.
    ``publishers`` maps topic → publishers discovered (a writer can see a reader
    matched before the reader has matched it; a careful publisher waits for it).
    """
    summary = recorder.summary(now_ns)
    silence = recorder.silence
    silent = silence.silent(summary) if silence is not None else {}
    lost = recorder.lost_total()
    recorded = sum(row['recorded'] for row in summary.values())
    malformed = sum(row['malformed_skipped'] for row in summary.values())
    if recorder.write_error:
        level, message = diag.ERROR, f'not recording: {recorder.write_error}'
    elif not record:
        level, message = diag.OK, 'recording disabled (record:=false)'
    elif lost:
        level = diag.WARN
        message = (f'{lost} messages lost ({malformed} malformed skipped); '
                   f'recorded {recorded}')
    elif record and silent:
        level = diag.WARN
        tries = silence.resubscriptions
        message = 'nothing received although published: ' + ', '.join(
            f'{t} ({publishers.get(t, 0)} publishers, {s:.0f} s'
            + (f', subscribed again {tries[t]}×)' if tries.get(t) else ')')
            for t, s in sorted(silent.items()))
    else:
        level, message = diag.OK, f'recording {recorded} messages'
    values = {'bag_path': bag_path, 'lost': lost, 'dropped': lost}
    for name, row in sorted(summary.items()):
        values[f'recorded {name}'] = row['recorded']
        for key in ('duplicates_skipped', 'malformed_skipped', 'middleware_lost',
                    'missing_in_sequence', 'stamp_gaps', 'missing_in_gaps',
                    'time_base_shifts', 'lag_ms'):
            v = row.get(key)
            if v and (v > 0 or key == 'lag_ms'):   # missing_in_sequence −1: not countable
                values[f'{key} {name}'] = v
        last = recorder.stats[name].last_malformed
        if last:
            values[f'last_malformed {name}'] = last
    values.update({f'publishers {t}': n for t, n in sorted(publishers.items())})
    values.update({f'silent_s {t}': s for t, s in sorted(silent.items())})
    if silence is not None:
        values.update({f'resubscribed {t}': n
                       for t, n in sorted(silence.resubscriptions.items())})
    return diag.status('analyzer_node: recorder', level, message, values)
