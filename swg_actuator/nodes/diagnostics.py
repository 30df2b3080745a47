"""Helpers that build diagnostic_msgs for the nodes' ``/diagnostics`` output.

One :class:`DiagnosticStatus` per concern (``sim_node: loop``, ``sim_node: command``,
...), values as text key/value pairs, ``hardware_id`` ``swg_actuator`` so a
diagnostic aggregator can group them.
"""

from typing import Any, Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ['OK', 'WARN', 'ERROR', 'STALE', 'HARDWARE_ID', 'key_values', 'status',
           'diagnostic_array']

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE
HARDWARE_ID = 'swg_actuator'


def key_values(values: Mapping[str, Any]) -> list:
    """Return ``values`` as KeyValue pairs; floats with 6 significant digits."""
    out = []
    for k, v in values.items():
        text = f'{v:.6g}' if isinstance(v, float) else str(v)
        out.append(KeyValue(key=str(k), value=text))
    return out


def status(name: str, level: bytes, message: str, values: Mapping[str, Any]
           ) -> DiagnosticStatus:
    """Return one DiagnosticStatus (level is OK, WARN, ERROR or STALE, one byte each)."""
    return DiagnosticStatus(level=level, name=name, message=message,
                            hardware_id=HARDWARE_ID, values=key_values(values))


def diagnostic_array(stamp, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """Return a DiagnosticArray stamped ``stamp`` (builtin_interfaces/Time)."""
    arr = DiagnosticArray(status=list(statuses))
    arr.header.stamp = stamp
    return arr
