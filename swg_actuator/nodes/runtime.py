"""Executor choice shared by the loop nodes.

``rclpy.experimental.EventsExecutor`` would cost about a third of the CPU of
``SingleThreadedExecutor`` at 1 kHz, but in this Jazzy rclpy (7.1.6, PyPI wheels)
its timers do not fire (a 1 kHz timer ran 0–1 times in 1.5 s while the executor
thread spun at 100 % CPU) and it ignores SIGINT; see docs/ros_interface.md.  The
loop nodes therefore use ``SingleThreadedExecutor``; ``SWG_EXECUTOR=events``
selects the EventsExecutor where it works (e.g. a newer rclpy).
"""

import os
import signal

import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from swg_actuator.schema import ParameterError

__all__ = ['make_executor', 'spin', 'run_node']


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
    Once the context is shut down that is a clean stop, not a crash.
    """
    try:
        executor.spin()
    except Exception:
        if rclpy.ok():
            raise


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run_node(factory, name, args=None, own_signals=False) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM, clean up; return the exit code.

    The ``main()`` of every loop node (as in the ROS 2 demos).  The node's optional
    ``start()`` runs before spinning and ``stop()`` before it is destroyed.  Refused
    start-up parameters (a bad params file) end the node with exit code 2 and the
    reason, rather than running on defaults.

    With ``own_signals`` SIGINT/SIGTERM raise KeyboardInterrupt instead of rclpy
    shutting the context down from its handler, so the publishers are still valid in
    ``stop()`` (sim_node waits there for readers to acknowledge its last states).
    """
    if own_signals:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        signal.signal(signal.SIGINT, _interrupt)
        signal.signal(signal.SIGTERM, _interrupt)
    else:
        rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        if hasattr(node, 'start'):
            node.start()
        executor = make_executor()
        executor.add_node(node)
        spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, InvalidParameterValueException) as exc:
        print(f'{name}: refused start-up parameters: {exc}', flush=True)
        code = 2
    finally:
        if node is not None:
            if hasattr(node, 'stop'):
                node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
