"""Executor choice and ``main()`` (start-up, signals, exit codes) shared by the nodes.

``rclpy.experimental.EventsExecutor`` would cost about a third of the CPU of
``SingleThreadedExecutor`` at 1 kHz, but in this Jazzy rclpy (7.1.6, PyPI wheels)
its timers do not fire (a 1 kHz timer ran 0–1 times in 1.5 s while the executor
thread spun at 100 % CPU) and it ignores SIGINT; see docs/ros_interface.md.  The
loop nodes therefore use ``SingleThreadedExecutor``; ``SWG_EXECUTOR=events``
selects the EventsExecutor where it works (e.g. a newer rclpy).
"""

import faulthandler
import os
import re
import signal
import sys

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

from swg_actuator.nodes.fastdds import configure_fastdds
from swg_actuator.nodes.loop_thread import describe_error, loop_failures
from swg_actuator.nodes.ros_params import warn_unknown_overrides
from swg_actuator.schema import ParameterError

__all__ = ['make_executor', 'spin', 'run_node', 'usage', 'wait_acknowledged', 'ACK_TIMEOUT_S']

#: How long a node's stop() waits for reliable readers to acknowledge its last messages (s).
ACK_TIMEOUT_S = 4.0


def wait_acknowledged(publisher, timeout=ACK_TIMEOUT_S) -> str:
    """Wait until every reliable reader acknowledged what ``publisher`` sent.

    Returns '' when they did, else the note for the node's exit line.

    For a node's stop(), with the context still valid (``run_node(own_signals=True)``):
    a writer that leaves takes with it what a reader has not received yet, e.g. a
    recorder waiting for the repair of a lost datagram (seen in the demo's bags:
    setpoint's last 2.7 s missing while sim_node's states, which waited, were whole).
    """
    if publisher.wait_for_all_acked(Duration(seconds=timeout)):
        return ''
    return (f' (not all acknowledged by the readers within {timeout:g} s: the newest may '
            'be lost to them)')


RCLError = _rclpy.RCLError


def make_executor():
    """Return SingleThreadedExecutor, or the EventsExecutor if ``SWG_EXECUTOR=events``."""
    if os.environ.get('SWG_EXECUTOR', '') == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def spin(executor) -> None:
    """Spin ``executor`` until shutdown.

    A SIGINT/SIGTERM that lands while the executor builds its wait set makes
    rclpy raise ``RCLError: ... context is not valid`` instead of
    ``ExternalShutdownException`` (seen about once in five SIGTERMs here).
    Once the context is shut down that is a clean stop, not a crash.  So is any
    exception after a stop was asked (:func:`stop_asked`): a SIGINT whose
    KeyboardInterrupt rose inside pybind11's conversion of a taken message reached
    here as ``RuntimeError: Unable to convert call argument '0' to Python object``
    (controller_node exited 1 once in a clean-clone suite).
    """
    try:
        executor.spin()
    except Exception:
        if rclpy.ok() and not stop_asked():
            raise


def stop_asked() -> bool:
    """Return True once SIGINT/SIGTERM asked this process to stop."""
    return bool(_STOP_ASKED)


_STOP_ASKED = []         # signals that started the shutdown (_interrupt)


def _interrupt(signum, frame):
    # The first SIGINT/SIGTERM starts the shutdown; a second one (Ctrl-C twice, or
    # launch's SIGTERM) must not land inside it as another KeyboardInterrupt.
    _STOP_ASKED.append(signum)
    _quiet_signals()
    raise KeyboardInterrupt


_SIGNALLED = []          # signals seen by _note (a stop asked before rclpy took over)


def _note(signum, frame):
    # Python-level handler while rclpy's own handler shuts the context down (it chains
    # to this one): the default handler would raise KeyboardInterrupt at a random
    # point, e.g. inside destroy_node, and the process would die with -2.
    _SIGNALLED.append(signum)


def _quiet_signals(final=False):
    """Let SIGINT/SIGTERM no longer interrupt: the shutdown under way finishes.

    During the clean-up a no-op Python handler takes them (switching straight to
    SIG_IGN while a signal is pending makes Python print "Signal 15 ignored due to
    race condition").  ``final``: SIG_IGN once the clean-up is done, because
    interpreter finalization resets Python handlers to SIG_DFL and a late Ctrl-C
    during the DDS teardown would then kill the process (exit -2); an ignored
    signal stays ignored.  A stuck shutdown is still ended by SIGKILL (``ros2
    launch`` escalates to it).
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN if final else _note)
        except ValueError:        # not the main thread (a test calling run_node)
            return


def _user_args(args):
    argv = sys.argv[1:] if args is None else list(args)
    return argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv


def _missing_params_file(args):
    argv = sys.argv[1:] if args is None else list(args)
    for flag, path in zip(argv, argv[1:]):
        if flag == '--params-file' and not os.path.isfile(path):
            return path
    return None


def usage(factory, name, schemas=None) -> str:
    """Return the ``--help`` text: the executable, what it does, its parameters.

    ``schemas`` defaults to ``factory.SCHEMAS`` (the schemas the node declares).
    """
    doc = (sys.modules.get(factory.__module__).__doc__ or '') if factory.__module__ else ''
    summary = doc.strip().splitlines()[0] if doc.strip() else f'{name}: a swg_actuator node.'
    lines = [f'usage: ros2 run swg_actuator {name} [-h] '
             '[--ros-args [-p NAME:=VALUE]... [--params-file FILE]]', '', summary, '']
    schemas = getattr(factory, 'SCHEMAS', ()) if schemas is None else schemas
    specs = [spec for schema in schemas for spec in schema]
    if not specs:
        lines.append('Parameters: `ros2 param describe` on the running node lists them.')
        return '\n'.join(lines)
    lines.append('Parameters (-p NAME:=VALUE or --params-file; SI units, radians):')
    width = max(len(spec.name) for spec in specs)
    for spec in specs:
        default = f'{spec.default:g}' if spec.kind == 'double' else str(spec.default)
        unit = f' {spec.unit}' if spec.unit not in ('', '1') else ''
        fixed = ', read-only' if spec.read_only else ''
        lines.append(f'  {spec.name:<{width}}  {default}{unit} ({spec.kind}, '
                     f'{spec.range_text()}{fixed}): {spec.description}')
    return '\n'.join(lines)


def _one_line(exc) -> str:
    # rcl appends ", at /path/file.c:NN" for every level of its call chain.
    text = re.sub(r',? at /\S+:\d+', '', ' '.join(str(exc).split()))
    return text.replace('failed to initialize rcl: ', '').strip()


def run_node(factory, name, args=None, own_signals=False, schemas=None,
             reader_queues=False) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM, clean up; return the exit code.

    The ``main()`` of every loop node (as in the ROS 2 demos).  The node's optional
    ``start()`` runs before spinning and ``stop()`` before it is destroyed.

    Exit codes, each failure reported in one line on stderr and never a traceback:

    * 0 after SIGINT/SIGTERM, however it lands (a second signal during the clean-up
      is ignored, so ``stop()`` and ``destroy_node`` finish);
    * 0 after ``-h``/``--help`` (before ``--ros-args``), which prints :func:`usage`
      and starts nothing;
    * 2 for refused start-up arguments: a parameter of the wrong type or out of
      range (``-p gear.stiffness:=abc``), a missing or unparsable params file;
    * 1 when a loop thread died (:class:`~swg_actuator.nodes.loop_thread.LoopThread`
      shuts the context down) or a callback raised.

    Before rclpy starts, the process's Fast DDS profile is written
    (:func:`~swg_actuator.nodes.fastdds.configure_fastdds`: no shared-memory transport,
    and with ``reader_queues`` reader queues beyond 5000 samples); the node logs what
    was done at start-up (debug level).

    With ``own_signals`` SIGINT/SIGTERM raise KeyboardInterrupt instead of rclpy
    shutting the context down from its handler, so the publishers are still valid in
    ``stop()`` (sim_node waits there for readers to acknowledge its last states).
    """
    if any(a in ('-h', '--help') for a in _user_args(args)):
        print(usage(factory, name, schemas), flush=True)
        return 0
    missing = _missing_params_file(args)
    if missing is not None:
        # Checked here: rcl would log its own error line and then fail init.
        print(f'{name}: refused start-up arguments: --params-file {missing!r}: no such file',
              file=sys.stderr, flush=True)
        return 2
    fastdds = configure_fastdds(reader_queues=reader_queues)
    # A node that no longer answers (a thread blocked in a middleware call) can be
    # asked where: `kill -USR1 <pid>` prints every thread's Python stack to stderr.
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        if own_signals:
            signal.signal(signal.SIGINT, _interrupt)
            signal.signal(signal.SIGTERM, _interrupt)
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        else:
            signal.signal(signal.SIGINT, _note)
            signal.signal(signal.SIGTERM, _note)
            rclpy.init(args=args)
            if _SIGNALLED:         # asked to stop before rclpy's handler was installed
                rclpy.try_shutdown()
                return 0
    except KeyboardInterrupt:
        rclpy.try_shutdown()
        return 0
    except RCLError as exc:
        print(f'{name}: refused start-up arguments: {_one_line(exc)}', file=sys.stderr,
              flush=True)
        return 2
    node = None
    code = 0
    try:
        # Made first: a signal landing in Executor.__init__ leaves a half-built object
        # whose __del__ prints a traceback.
        executor = make_executor()
        node = factory()
        node.get_logger().debug(f'Fast DDS: {fastdds.note}'
                                + (f' ({fastdds.path})' if fastdds.path else ''))
        warn_unknown_overrides(node)
        if hasattr(node, 'start'):
            node.start()
        executor.add_node(node)
        spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, InvalidParameterValueException,
            InvalidParameterTypeException) as exc:
        print(f'{name}: refused start-up parameters: {_one_line(exc)}', file=sys.stderr,
              flush=True)
        code = 2
    except Exception as exc:  # noqa: BLE001 - one line and exit 1, not a traceback
        if rclpy.ok() and not stop_asked():   # else a signal stopped it under start-up
            print(f'{name}: stopped: {describe_error(exc)}', file=sys.stderr, flush=True)
            code = 1
    finally:
        _quiet_signals()
        code = _clean_up(node, name, code)
    return code


def _clean_up(node, name, code) -> int:
    failures = loop_failures(node.context if node is not None else None)
    if failures and code == 0:
        print(f'{name}: {failures[0]}', file=sys.stderr, flush=True)
        code = 1
    if node is not None:
        for step in ('stop', 'destroy_node'):
            if not hasattr(node, step):
                continue
            try:
                getattr(node, step)()
            except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - finish quietly
                if rclpy.ok() and not isinstance(exc, KeyboardInterrupt):
                    print(f'{name}: {step}: {describe_error(exc)}', file=sys.stderr,
                          flush=True)
    try:
        rclpy.try_shutdown()
    except (Exception, KeyboardInterrupt):  # noqa: BLE001 - already down
        pass
    _quiet_signals(final=True)   # also after rclpy's shutdown restored its saved handlers
    return code
