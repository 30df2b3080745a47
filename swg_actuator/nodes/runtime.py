"""Executor choice shared by the loop nodes.

``rclpy.experimental.EventsExecutor`` would cost about a third of the CPU of
``SingleThreadedExecutor`` at 1 kHz, but in this Jazzy rclpy (7.1.6, PyPI wheels)
its timers do not fire (a 1 kHz timer ran 0–1 times in 1.5 s while the executor
thread spun at 100 % CPU) and it ignores SIGINT; see docs/ros_interface.md.  The
loop nodes therefore use ``SingleThreadedExecutor``; ``SWG_EXECUTOR=events``
selects the EventsExecutor where it works (e.g. a newer rclpy).
"""

import os

import rclpy
from rclpy.executors import SingleThreadedExecutor

__all__ = ['make_executor', 'spin']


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
