"""Nodes start and stop cleanly; a dead loop never leaves a node that looks healthy.

Issue 9 (nodes part): a loop thread that dies ends its process with exit code 1 and
one line; refused start-up arguments end it with exit code 2 and one line; SIGINT and
SIGTERM, once or twice, end it with 0 and no traceback; ``--help`` prints the
parameters and starts nothing; a misspelt parameter name is warned about with the
closest name.  Nodes run as real processes (ros_harness), except the LoopThread unit
test, which runs in-process on its own context.
"""

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from ros_harness import child_env, DOMAIN_ID, NodeProcess, Probe

from swg_actuator.nodes.loop_thread import (GIL_SWITCH_S, LoopThread, loop_failures,
                                            middleware_priority, raise_middleware_threads)


@pytest.fixture
def cpython_switch_interval():
    """Start from CPython's 5 ms GIL switch interval; restore the process's afterwards."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(5e-3)
    yield
    sys.setswitchinterval(before)


def test_loop_thread_that_raises_shuts_its_context_down(cpython_switch_interval):
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    node = rclpy.create_node('loop_failure_probe', context=context)
    passes = []

    def once():
        passes.append(1)
        if len(passes) == 3:
            raise RuntimeError('boom in pass 3')
        time.sleep(0.001)
    loop = LoopThread(node, once, 'unit_loop')
    try:
        loop.start()
        assert sys.getswitchinterval() == pytest.approx(GIL_SWITCH_S)   # not 5 ms
        deadline = time.monotonic() + 10.0
        while loop.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not loop.is_alive()
        assert len(passes) == 3                      # no pass after the failure
        assert not context.ok()                      # the executor would return now
        assert loop.failure.startswith('unit_loop loop died: RuntimeError: boom in pass 3 at ')
        assert 'test_reliability_nodes.py' in loop.failure and '\n' not in loop.failure
        assert loop_failures(context) == [loop.failure]
    finally:
        loop.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_loop_thread_stopped_or_shut_down_is_no_failure(cpython_switch_interval):
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    node = rclpy.create_node('loop_stop_probe', context=context)
    stopped = threading.Event()

    def once():
        if not context.ok():
            raise RuntimeError('context gone under a publish')   # as at shutdown
        time.sleep(0.001)
    loop = LoopThread(node, once, 'quiet_loop', on_failure=lambda n: stopped.set())
    loop.start()
    rclpy.try_shutdown(context=context)
    loop.stop()
    node.destroy_node()
    assert not loop.is_alive() and loop.failure is None and not stopped.is_set()
    assert loop_failures(context) == []


def _named_thread(name):
    """Start a thread whose kernel name is ``name``; return (tid, stop event, thread)."""
    ready, stop, tid = threading.Event(), threading.Event(), []

    def run():
        ctypes.CDLL(None).prctl(15, name.encode(), 0, 0, 0)     # PR_SET_NAME
        tid.append(threading.get_native_id())
        ready.set()
        stop.wait(10.0)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert ready.wait(5.0)
    return tid[0], stop, thread


_SIGINT_IN_A_TAKE = """
import os, signal
import rclpy
from swg_actuator.nodes import runtime

class Executor:
    def spin(self):
        signal.signal(signal.SIGINT, runtime._interrupt)
        try:
            os.kill(os.getpid(), signal.SIGINT)    # lands in a message's conversion
            signal.pause()
        except KeyboardInterrupt:                  # which pybind11 reports as this
            raise RuntimeError("Unable to convert call argument '0' to Python object")

rclpy.init()
runtime.spin(Executor())
print('clean stop', runtime.stop_asked(), rclpy.ok())
"""


def test_a_sigint_that_lands_inside_a_take_is_a_clean_stop():
    # controller_node exited 1 at SIGINT once in a clean-clone suite: "stopped:
    # RuntimeError: Unable to convert call argument '0' ... in _take_subscription"
    done = subprocess.run([sys.executable, '-c', _SIGINT_IN_A_TAKE], env=child_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == 'clean stop True True'


def test_middleware_threads_run_one_below_the_loop_above_normal_threads():
    assert [middleware_priority(p) for p in (0, 1, 2, 50, 99)] == [0, 1, 1, 49, 98]


def test_middleware_threads_are_raised_by_name_and_refusals_said():
    tid, stop, thread = _named_thread('dds.ev.7')
    other, stop_other, thread_other = _named_thread('dds.udp.7400')
    try:
        assert raise_middleware_threads(0) == ([], '')
        raised, why = raise_middleware_threads(3)
        if 'not permitted' in why:
            assert raised == [] and 'dds.ev.7' in why and 'SCHED_FIFO 3' in why, why
        else:
            assert (raised, why) == (['dds.ev.7'], '')
            assert os.sched_getscheduler(tid) == os.SCHED_FIFO
            assert os.sched_getparam(tid).sched_priority == 3
        assert os.sched_getscheduler(other) == os.SCHED_OTHER     # receive threads stay
        assert raise_middleware_threads(3, prefixes=('nothing.',)) == (
            [], 'no middleware thread named nothing.*: left at normal priority')
        assert 'not listed' in raise_middleware_threads(3, task_dir='/nonexistent')[1]
    finally:
        stop.set()
        stop_other.set()
        thread.join()
        thread_other.join()


def test_polled_subscription_counts_whatever_the_decoder_raises():
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from swg_actuator.nodes.polling import PolledSubscription

    def decode(data):
        if data[4:8] == b'\x01\x00\x00\x00':
            raise RuntimeError('a decoder bug, not a ValueError')
        if data[4:8] == b'\x02\x00\x00\x00':
            raise ValueError('refused')
        return len(data)
    probe = Probe('polled_subscription_probe')
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        sub = PolledSubscription(probe.node, JointState, 'polled_check', qos, decode=decode)
        pub = probe.node.create_publisher(JointState, 'polled_check', qos)
        probe.spin_until(lambda: pub.get_subscription_count() >= 1, 20.0, 'loopback match')
        for sec in (1, 2, 3):
            m = JointState()
            m.header.stamp.sec = sec
            pub.publish(m)
        got = []
        deadline = time.monotonic() + 20.0
        while len(got) < 3 and time.monotonic() < deadline:
            sub.wait(0.1)
            got += sub.take_all()
    finally:
        probe.close()
    assert [m for m, _ in got] == [None, None, 36]
    assert all('received_timestamp' in info for _, info in got)
    assert sub.undecodable == 2
    assert sub.last_error.startswith('ValueError: refused at ')


# A node whose loop raises after a few passes, run by run_node in a real process.
_DYING_NODE = '''
import time
from rclpy.node import Node
from swg_actuator.nodes.loop_thread import LoopThread
from swg_actuator.nodes.runtime import run_node

class Dying(Node):
    def __init__(self):
        super().__init__('dying_node')
        self.n = 0
        self.create_timer(0.5, lambda: None)       # an executor with work, as every node
    def start(self):
        self.loop = LoopThread(self, self.once, 'dying')
        self.loop.start()
    def once(self):
        self.n += 1
        time.sleep(0.01)
        if self.n == 20:
            {}[self.n]                              # a KeyError in the loop: a bug
    def stop(self):
        self.loop.stop()

raise SystemExit(run_node(Dying, 'dying_node'))
'''


def test_process_whose_loop_dies_exits_1_with_one_line():
    proc = subprocess.run([sys.executable, '-c', _DYING_NODE], env=child_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stdout + proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith('dying_node:')]
    assert lines == ['dying_node: dying loop died: KeyError: 20 at <string>:19 in once'], \
        proc.stderr


def _run(module, *args, timeout=60):
    return subprocess.run([sys.executable, '-m', f'swg_actuator.nodes.{module}', *args],
                          env=child_env(), capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize('args, words', [
    (['--ros-args', '-p', 'position.kp:=abc'],
     "position.kp = 'abc' refused: must be a number (double), allowed [0, 10000] 1/s"),
    (['--ros-args', '-p', 'rate:=-5.0'], 'rate = -5.0 refused: is out of range'),
    (['--ros-args', '--params-file', '/nonexistent/controller.yaml'],
     "--params-file '/nonexistent/controller.yaml': no such file"),
])
def test_refused_start_up_arguments_exit_2_in_one_line(args, words):
    proc = _run('controller_node', *args)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    out = proc.stdout + proc.stderr
    assert 'Traceback' not in out
    ours = [ln for ln in out.splitlines() if ln.startswith('controller_node:')]
    assert len(ours) == 1 and words in ours[0], out


def test_unparsable_params_file_exits_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller_node:\n  ros__parameters: [\n')
    proc = _run('setpoint_node', '--ros-args', '--params-file', str(bad))
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2 and 'Traceback' not in out, out
    assert "setpoint_node: refused start-up arguments: Couldn't parse params file" in out


@pytest.mark.parametrize('module, expect', [
    ('controller_node', ('setpoint_max', '1010 rad', 'position.kp', '20 1/s', 'read-only')),
    ('setpoint_node', ('waveform', 'amplitude', '0.05 rad', 'frequency', 'Hz')),
])
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_help_prints_parameters_and_starts_nothing(module, expect, flag):
    t0 = time.monotonic()
    proc = _run(module, flag, timeout=30)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert out.startswith(f'usage: ros2 run swg_actuator {module}'), out
    assert f'{module}: ' in out.splitlines()[2]          # what it does, from its docstring
    for word in expect:
        assert word in out, word
    # Nothing started: no rclpy log line (the nodes log their configuration at start).
    assert '[INFO]' not in proc.stdout + proc.stderr
    assert time.monotonic() - t0 < 30.0


@pytest.mark.parametrize('module', ['controller_node', 'setpoint_node'])
@pytest.mark.parametrize('signals', [('SIGINT',), ('SIGTERM',), ('SIGINT', 'SIGINT'),
                                     ('SIGTERM', 'SIGINT')])
def test_sigint_and_sigterm_exit_0_without_traceback(module, signals, tmp_path):
    probe = Probe(f'signal_probe_{module}')
    try:
        for attempt in range(2):
            node = NodeProcess(module, [], log_dir=tmp_path, name=f'{module}-{attempt}')
            topic = '/joint_commands' if module == 'controller_node' else '/setpoint'
            probe.wait_publishers(topic, 1, timeout=30.0)
            for k, sig in enumerate(signals):
                node.proc.send_signal(getattr(signal, sig))
                time.sleep(0.002 * attempt)             # back to back, or 2 ms apart
            code = node.stop(timeout=20.0)
            log = node.log()
            assert code == 0, log
            assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log
            probe.spin_until(lambda: probe.node.count_publishers(topic) == 0, 20.0,
                             'the node gone from the graph')
    finally:
        probe.close()


@pytest.mark.parametrize('signals', [('SIGINT', 'SIGTERM'), ('SIGINT', 'SIGINT')])
def test_node_with_own_signal_handling_stops_quietly_too(signals, tmp_path):
    """analyzer_node (like sim_node) takes SIGINT/SIGTERM itself: a second one back to back."""
    probe = Probe('signal_probe_analyzer')
    try:
        node = NodeProcess('analyzer_node', ['-p', 'record:=false'], log_dir=tmp_path)
        probe.wait_publishers('/analysis/phase_lag', 1, timeout=30.0)
        for sig in signals:
            node.proc.send_signal(getattr(signal, sig))
        code = node.stop(timeout=20.0)
        log = node.log()
        assert code == 0, log
        assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log
        assert 'ignored due to race condition' not in log, log
    finally:
        probe.close()


def test_a_node_asked_with_sigusr1_prints_its_threads_stacks_and_goes_on(tmp_path):
    # a soak's setpoint_node ignored the final SIGINT, and nothing said where it hung
    from sensor_msgs.msg import JointState
    probe = Probe('sigusr1_probe')
    got = probe.collect(JointState, '/setpoint', lambda m: 1)
    node = NodeProcess('setpoint_node', [], log_dir=tmp_path)
    try:
        probe.spin_until(lambda: got, 30.0, 'a setpoint (the setpoint thread runs)')
        node.proc.send_signal(signal.SIGUSR1)
        # both threads' stacks, the main thread's ending at module level (written while
        # the test reads: wait for the whole dump)
        probe.spin_until(lambda: 'Current thread 0x' in node.log()
                         and 'in <module>' in node.log(), 20.0, 'the stacks in the log')
        log = node.log()
        assert 'loop_thread.py' in log, log                      # the setpoint thread
        assert node.alive()
    finally:
        code = node.stop(timeout=20.0)
        probe.close()
    assert code == 0, node.log()


def test_misspelt_parameter_names_are_warned_with_the_closest(tmp_path):
    params = tmp_path / 'controller.yaml'
    params.write_text('controller_node:\n  ros__parameters:\n'
                      '    position:\n      kpp: 5.0\n    setpoint_max: 1.0\n')
    probe = Probe('misspelt_probe')
    node = NodeProcess('controller_node', ['--params-file', str(params),
                                           '-p', 'setpont_min:=-1.0',
                                           '-p', 'use_sim_time:=false',
                                           '-p', 'qos_overrides./setpoint.subscription.depth:=5',
                                           '-p', 'zzzz:=1'], log_dir=tmp_path)
    try:
        probe.wait_publishers('/joint_commands', 1, timeout=30.0)
        probe.spin_until(lambda: 'zzzz ignored' in node.log(), 20.0, 'the warnings')
    finally:
        assert node.stop() == 0
        probe.close()
    log = node.log()
    assert 'position.kpp ignored: controller_node has no such parameter; did you mean ' \
           'position.kp' in log
    assert 'setpont_min ignored: controller_node has no such parameter; did you mean ' \
           'setpoint_min' in log
    assert 'zzzz ignored: controller_node has no such parameter\n' in log + '\n' or \
        'zzzz ignored: controller_node has no such parameter' in log
    assert 'use_sim_time ignored' not in log and 'qos_overrides' not in log
    assert 'setpoint_max ignored' not in log


def test_demo_respects_a_users_ros_domain_id(monkeypatch, capsys):
    from swg_actuator.cli import demo
    assert demo.demo_domain({'ROS_DOMAIN_ID': '0'}, 1234) == 0
    assert demo.demo_domain({'ROS_DOMAIN_ID': ' 42 '}, 1234) == 42
    assert demo.demo_domain({}, 1234) == 35 == demo.demo_domain({'ROS_DOMAIN_ID': ''}, 1234)
    for bad in ('abc', '-1', '233', '1.5'):
        with pytest.raises(ValueError, match=f"ROS_DOMAIN_ID = '{bad}' refused: must be an "
                                             r'integer, allowed \[0, 232\]'):
            demo.demo_domain({'ROS_DOMAIN_ID': bad}, 1)
    monkeypatch.setenv('ROS_DOMAIN_ID', 'abc')
    assert demo.main(['--duration', '1']) == 2
    err = capsys.readouterr().err
    assert err.strip() == "demo: ROS_DOMAIN_ID = 'abc' refused: must be an integer, allowed " \
                          '[0, 232]'


@pytest.mark.parametrize('topics, says', [
    (['joint_states'], "--topics joint_states refused: the figures are fitted from "
                       'joint_states and setpoint, which must be among them (or "all")'),
    (['joint_states', 'setpoint', 'a,b'], "--topics 'a,b' refused: not a ROS topic name"),
    (['joint_states', 'setpoint', '9x'], "--topics '9x' refused: not a ROS topic name"),
    (['/joint_states', 'a'], "--topics /joint_states a refused: the figures are fitted from"),
])
def test_demo_refuses_topics_its_figures_cannot_come_from(capsys, topics, says):
    from swg_actuator.cli import demo
    with pytest.raises(SystemExit) as exc:
        demo.main(['--topics', *topics])
    assert exc.value.code == 2 and says in capsys.readouterr().err


def test_demo_takes_the_loop_topics_by_their_full_names():
    import argparse
    from swg_actuator.cli import demo
    # the nodes run in the root namespace: '/joint_states' is the topic 'joint_states'
    assert demo._check_topics(argparse.ArgumentParser(), ['/joint_states', '/setpoint']) is None


def test_every_message_of_every_topic_of_a_recorded_loop_decodes_strictly(tmp_path):
    """A short live loop recorded by analyzer_node: rosbags decodes all of it (issue 9, item 5).

    sim_node owns the clock (``clock_mode: sim``), so ``/clock`` is in the bag too; each
    pre-serialized topic (joint_states, joint_commands, setpoint, torques, deflection,
    clock) must be canonical CDR, which the strict reader checks message by message.
    """
    from pathlib import Path
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    from sensor_msgs.msg import JointState

    root = Path(__file__).resolve().parents[1]
    bag = tmp_path / 'loop'
    probe = Probe('strict_bag_probe')
    seen = {t: probe.collect(JointState, t, lambda m: 1)
            for t in ('/joint_states', '/joint_commands', '/setpoint')}
    procs = []
    try:
        ana = NodeProcess('analyzer_node', ['-p', f'bag_path:={bag}'], log_dir=tmp_path)
        procs.append(ana)
        probe.spin_until(lambda: probe.node.count_subscribers('/joint_commands') >= 1, 60.0,
                         'analyzer_node subscribed')
        procs.append(NodeProcess('sim_node', [
            '--params-file', str(root / 'config' / 'article_nominal.yaml'),
            '-p', 'clock_mode:=sim'], log_dir=tmp_path))
        procs.append(NodeProcess('controller_node', ['-p', 'use_sim_time:=true'],
                                 log_dir=tmp_path))
        procs.append(NodeProcess('setpoint_node', ['-p', 'use_sim_time:=true',
                                                   '-p', 'rate:=200.0'], log_dir=tmp_path))
        # Closed loop for a while: commands answer states, setpoints arrive.
        probe.spin_until(lambda: len(seen['/joint_commands']) >= 1000
                         and len(seen['/setpoint']) >= 200, 120.0,
                         '1000 commands and 200 setpoints')
        for p in procs[:0:-1]:
            assert p.stop() == 0, p.log()
        assert ana.stop(timeout=30.0) == 0, ana.log()
    finally:
        for p in procs:
            p.stop()
        probe.close()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts, failures = {}, {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            try:
                typestore.deserialize_cdr(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001 - every refusal is a finding
                failures.setdefault(conn.topic, [len(raw), str(exc), 0])[2] += 1
    assert failures == {}, failures
    for topic in ('/joint_states', '/joint_commands', '/setpoint', '/gear_torque',
                  '/motor_torque', '/gear_deflection', '/clock', '/diagnostics'):
        assert counts.get(topic, 0) > 0, (topic, counts)
