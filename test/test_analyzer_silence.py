"""analyzer_node's recorder status names a periodic topic that is published and never arrives.

A restarted recorder can see sim_node as a publisher of joint_states and receive
nothing (seen in the 600 s soak with Fast DDS's shared-memory transport); with no
stamps there is no gap to count, so the silence itself is reported: WARN once a
topic has had publishers for more than SILENT_WARN_S with nothing received, OK
again once it delivers, and nothing for a topic without publishers.
"""

from swg_actuator.bag.recording import TopicRecorder
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.analyzer_support import (recorder_status, resubscribe_silent,
                                                 SILENT_WARN_S, SilenceWatch)


class _Clock:
    def __init__(self):
        self.ns = 0

    def __call__(self):
        return self.ns


def _status(recorder, silence, publishers):
    st = recorder_status(recorder, True, '/tmp/bag', 0, publishers, silence)
    return st.level, st.message, {kv.key: kv.value for kv in st.values}


def test_published_but_silent_topic_warns_after_the_limit_and_clears_on_data():
    clock = _Clock()
    silence = SilenceWatch(clock)
    recorder = TopicRecorder(None)
    recorder.add('/joint_states', 'sensor_msgs/msg/JointState')
    silence.update('/joint_states', 1)
    silence.update('/setpoint', 0)
    clock.ns = int((SILENT_WARN_S - 0.5) * 1e9)
    assert _status(recorder, silence, {'/joint_states': 1})[0] == diag.OK
    clock.ns = int((SILENT_WARN_S + 1.0) * 1e9)
    level, message, values = _status(recorder, silence, {'/joint_states': 1, '/setpoint': 0})
    assert level == diag.WARN
    assert message == 'nothing received although published: /joint_states (1 publishers, 6 s)'
    assert 'silent_s /setpoint' not in values and float(values['silent_s /joint_states']) > 5
    assert recorder.offer('/joint_states', 1)
    assert _status(recorder, silence, {'/joint_states': 1})[0] == diag.OK
    # Publishers gone and back: the time counts from their return.
    silence.update('/setpoint', 1)
    clock.ns += int(SILENT_WARN_S * 0.5 * 1e9)
    assert '/setpoint' not in _status(recorder, silence, {'/setpoint': 1})[1]


class _Loop:
    def __init__(self):
        self.made = []

    def resubscribe(self, name):
        self.made.append(name)
        return name != '/unknown'


class _Logger:
    def __init__(self):
        self.lines = []

    def warn(self, text):
        self.lines.append(text)


def test_a_silent_topic_is_subscribed_again_every_limit_while_it_lasts():
    clock = _Clock()
    silence = SilenceWatch(clock)
    loop, log = _Loop(), _Logger()
    silence.update('/joint_states', 1)
    silence.update('/setpoint', 1)
    silence.update('/unknown', 1)
    clock.ns = int((SILENT_WARN_S - 0.5) * 1e9)
    assert resubscribe_silent(silence, {}, loop, log) == []
    clock.ns = int((SILENT_WARN_S + 0.5) * 1e9)
    assert resubscribe_silent(silence, {'/setpoint': {}}, loop, log) == ['/joint_states']
    assert loop.made == ['/joint_states', '/unknown']          # /setpoint delivers
    assert log.lines == ['/joint_states: nothing received although published; '
                         'subscribed again']
    clock.ns += int(SILENT_WARN_S * 0.5 * 1e9)
    assert resubscribe_silent(silence, {}, loop, log) == ['/setpoint']   # its first time
    clock.ns += int(SILENT_WARN_S * 0.6 * 1e9)                # a limit after the first
    assert resubscribe_silent(silence, {}, loop, log) == ['/joint_states']
    assert silence.resubscriptions == {'/joint_states': 2, '/unknown': 2, '/setpoint': 1}
    recorder = TopicRecorder(None)
    recorder.add('/joint_states', 'sensor_msgs/msg/JointState')
    level, message, values = _status(recorder, silence, {'/joint_states': 1})
    assert level == diag.WARN and '/joint_states (1 publishers, 11 s, subscribed again 2×)' \
        in message
    assert values['resubscribed /joint_states'] == '2'
    silence.update('/joint_states', 0)                        # publishers gone: forgotten
    silence.update('/joint_states', 1)
    assert '/joint_states' not in resubscribe_silent(silence, {}, loop, log)


def test_only_periodic_topics_are_watched():
    # a ros2_control stack at rest sends no commands: that silence is no fault
    clock = _Clock()
    silence = SilenceWatch(clock, periodic={'/joint_states'})
    silence.update('/joint_states', 1)
    silence.update('/joint_commands', 1)
    clock.ns = int((SILENT_WARN_S + 1.0) * 1e9)
    assert silence.silent({}).keys() == {'/joint_states'}
    assert silence.due({}) == ['/joint_states']
