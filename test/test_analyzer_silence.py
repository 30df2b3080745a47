"""analyzer_node's recorder status names a periodic topic that is published and never arrives.

A restarted recorder can see sim_node as a publisher of joint_states and receive
nothing (seen in the soaks with Fast DDS); with no stamps there is no gap to count,
so the silence itself is reported: WARN once a topic has had publishers for more
than SILENT_WARN_S with nothing received, OK again once it delivers, and nothing for
a topic without publishers; the bag's counts carry it; and the topic is subscribed
again at doubling intervals while it lasts.
"""

from swg_actuator.bag.recording import TopicRecorder
from swg_actuator.nodes import diagnostics as diag
from swg_actuator.nodes.analyzer_support import (recorder_status, RESUBSCRIBE_MAX_S,
                                                 resubscribe_silent, SILENT_WARN_S,
                                                 SilenceWatch)


class _Clock:
    def __init__(self):
        self.ns = 0

    def __call__(self):
        return self.ns


def _status(recorder, silence, publishers):
    recorder.silence = silence
    st = recorder_status(recorder, True, '/tmp/bag', 0, publishers)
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


def test_a_silent_topic_is_subscribed_again_at_doubling_intervals_while_it_lasts():
    clock = _Clock()
    silence = SilenceWatch(clock)
    loop, log = _Loop(), _Logger()
    silence.update('/joint_states', 1)
    silence.update('/setpoint', 1)
    silence.update('/unknown', 1)
    s = int(SILENT_WARN_S * 1e9)

    def at(t_ns, received=()):
        clock.ns = t_ns
        return resubscribe_silent(silence, set(received), loop, log)
    assert at(s - 10**8) == []
    assert at(s + 10**8, {'/setpoint'}) == ['/joint_states']    # /setpoint delivers
    assert loop.made == ['/joint_states', '/unknown']           # /unknown: no subscription
    assert at(2 * s) == ['/setpoint']                            # its first time
    on = {'/setpoint'}                                           # then it delivers
    assert at(3 * s, on) == []               # /joint_states waits 2 limits after its first
    assert at(3 * s + 2 * 10**8, on) == ['/joint_states']
    assert at(7 * s, on) == []                                   # then 4 limits
    assert at(7 * s + 3 * 10**8, on) == ['/joint_states']
    assert silence.resubscriptions['/joint_states'] == 3
    assert log.lines == [f'{t}: nothing received although published; subscribed again'
                         for t in ('/joint_states', '/setpoint')]      # once per topic
    recorder = TopicRecorder(None)
    recorder.add('/joint_states', 'sensor_msgs/msg/JointState')
    level, message, values = _status(recorder, silence, {'/joint_states': 1})
    assert level == diag.WARN and '/joint_states (1 publishers, 35 s, subscribed again 3×)' \
        in message
    assert values['resubscribed /joint_states'] == '3'
    t = 7 * s + 3 * 10**8 + 8 * s                                # then 8 limits (40 s)
    assert at(t - 10**8, on) == [] and at(t + 10**8, on) == ['/joint_states']
    t += int(RESUBSCRIBE_MAX_S * 1e9) + 10**8                    # 16 limits: capped at 60 s
    assert at(t - 10**8, on) == [] and at(t + 10**8, on) == ['/joint_states']
    assert silence.resubscriptions['/joint_states'] == 5
    silence.update('/joint_states', 0)                        # publishers gone: forgotten
    silence.update('/joint_states', 1)
    assert '/joint_states' not in at(t + 2 * 10**8)


def test_only_periodic_topics_are_watched():
    # a ros2_control stack at rest sends no commands: that silence is no fault
    clock = _Clock()
    silence = SilenceWatch(clock, periodic={'/joint_states'})
    silence.update('/joint_states', 1)
    silence.update('/joint_commands', 1)
    clock.ns = int((SILENT_WARN_S + 1.0) * 1e9)
    assert silence.silent({}).keys() == {'/joint_states'}
    assert silence.due({}) == ['/joint_states']


def test_the_bag_counts_say_how_long_a_topic_was_silent(tmp_path):
    # a recorder that receives nothing has no stamps to count a loss from: its bag's
    # counts (metadata.yaml, and those stored with each chunk for `recover`) say so
    from swg_actuator.bag.writer import BagWriter
    clock = _Clock()
    silence = SilenceWatch(clock)
    recorder = TopicRecorder(BagWriter(tmp_path / 'bag'))
    recorder.silence = silence
    recorder.add('/joint_states', 'sensor_msgs/msg/JointState')
    silence.update('/joint_states', 1)
    clock.ns = int((SILENT_WARN_S + 7.2) * 1e9)
    silence.due(set())
    for counts in (recorder.custom_data(), recorder.loss_data()):
        assert counts['recorder./joint_states.silent_s'] == '12'
        assert counts['recorder./joint_states.resubscribed'] == '1'
    recorder.close()
    meta = (tmp_path / 'bag' / 'metadata.yaml').read_text()
    assert "recorder./joint_states.silent_s: '12'" in meta
