"""Split a loop record into segments of one regime: between parameter changes and gaps.

A bag that spans a parameter change (``ros2 param set /sim_node temperature -40``) or a
restart of the sim holds two regimes; one figure over both describes neither. The
boundaries come from recorded ``rcl_interfaces/msg/ParameterEvent`` messages (changed or
deleted parameters, and parameters declared again by a node already seen, i.e. a restart)
and from gaps in the joint_states stamps.
"""

from dataclasses import dataclass, field
from typing import Any, List, Optional, Tuple

import numpy as np

__all__ = ['ParameterChange', 'Segment', 'parameter_value', 'parameter_changes',
           'log_to_stamp', 'stamp_gaps', 'split_segments', 'value_at']

# rcl_interfaces/msg/ParameterType constants → the ParameterValue field holding the value.
_VALUE_FIELDS = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
                 5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
                 8: 'double_array_value', 9: 'string_array_value'}


def parameter_value(value):
    """Python value of an ``rcl_interfaces/msg/ParameterValue`` (None for NOT_SET).

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> parameter_value(NS(type=3, double_value=-40.0))
    -40.0
    """
    name = _VALUE_FIELDS.get(int(getattr(value, 'type', 0)))
    if name is None:
        return None
    v = getattr(value, name)
    return list(v) if name.endswith('array_value') else v


@dataclass(frozen=True)
class ParameterChange:
    """One parameter of one recorded ParameterEvent.

    Attributes
    ----------
    log_ns : int
        MCAP log time of the event (ns, the recorder's clock).
    node : str
        Fully qualified node name (``/sim_node``).
    name, value
        Parameter name and new value (None when deleted).
    kind : str
        ``'new'`` (declared), ``'changed'`` or ``'deleted'``.
    boundary : bool
        True when it starts a new regime: a change, a deletion, or a declaration by a node
        that had declared parameters before (the node restarted).
    """

    log_ns: int
    node: str
    name: str
    value: Any
    kind: str
    boundary: bool

    def text(self):
        """``node name=value`` for tables."""
        v = 'deleted' if self.kind == 'deleted' else _fmt(self.value)
        return f'{self.node.rsplit("/", 1)[-1]} {self.name}={v}'


def _fmt(v):
    return f'{v:g}' if isinstance(v, float) else str(v)


def parameter_changes(events):
    """Flatten recorded ParameterEvents into :class:`ParameterChange` rows.

    Parameters
    ----------
    events : iterable of (int, object)
        ``(log_ns, decoded ParameterEvent)`` in log-time order.

    Returns
    -------
    list of ParameterChange
    """
    seen_nodes = set()
    out = []
    for log_ns, ev in events:
        node = str(ev.node)
        restarted = node in seen_nodes and len(ev.new_parameters) > 0
        for kind, params in (('new', ev.new_parameters), ('changed', ev.changed_parameters),
                             ('deleted', ev.deleted_parameters)):
            for p in params:
                val = None if kind == 'deleted' else parameter_value(p.value)
                out.append(ParameterChange(int(log_ns), node, str(p.name), val, kind,
                                           kind != 'new' or restarted))
        if len(ev.new_parameters) or len(ev.changed_parameters):
            seen_nodes.add(node)
    return out


def value_at(changes, name, log_ns=None, node=None):
    """Last value of parameter ``name`` set at or before ``log_ns`` (any time if None).

    Returns
    -------
    tuple of (value, ParameterChange) or (None, None)
    """
    best = None
    for c in changes:
        if c.name != name or c.kind == 'deleted' or (node and c.node != node):
            continue
        if log_ns is not None and c.log_ns > log_ns:
            break
        best = c
    return (best.value, best) if best is not None else (None, None)


def log_to_stamp(log_ns, ref_log_ns, ref_stamp_s):
    """Map recorder log times (ns) onto the loop's stamp axis (s) through joint_states.

    The loop's figures live on header stamps (wall or sim time); parameter events are
    placed by the recorder's log time, so each is mapped to the stamp of the joint_states
    logged at the same moment (linear interpolation, held constant outside the record).
    """
    order = np.argsort(ref_log_ns, kind='stable')
    ref = np.asarray(ref_log_ns, dtype=np.int64)[order]
    x = (np.asarray(log_ns, dtype=np.int64) - ref[0]).astype(float)
    return np.interp(x, (ref - ref[0]).astype(float), np.asarray(ref_stamp_s, float)[order])


def stamp_gaps(t, min_gap_s=1.0, median_factor=100.0):
    """Gaps in sorted stamps ``t`` (s) longer than ``max(min_gap_s, factor · median Δt)``.

    Returns
    -------
    list of (float, float)
        ``(last stamp before, first stamp after)`` of each gap.
    """
    t = np.asarray(t, float)
    if t.size < 3:
        return []
    d = np.diff(t)
    limit = max(min_gap_s, median_factor * float(np.median(d)))
    return [(float(t[i]), float(t[i + 1])) for i in np.flatnonzero(d > limit)]


@dataclass
class Segment:
    """A stretch of one regime on the loop's stamp axis (s).

    Attributes
    ----------
    t_start, t_end : float
        Bounds (s, same origin as the loop data).
    cause : str
        What opened it: ``'start'``, ``'gap 3.2 s'`` or the parameter changes.
    changes : list of ParameterChange
        The changes at its start (empty for the first segment and gaps).
    """

    t_start: float
    t_end: float
    cause: str = 'start'
    changes: List[ParameterChange] = field(default_factory=list)


def split_segments(t_first, t_last, changes_at: List[Tuple[float, ParameterChange]],
                   gaps: List[Tuple[float, float]], merge_s: Optional[float] = 0.05):
    """Cut ``[t_first, t_last]`` at parameter changes and stamp gaps.

    Parameters
    ----------
    t_first, t_last : float
        Record bounds (s).
    changes_at : list of (float, ParameterChange)
        Boundary changes with their time on the stamp axis (s); changes closer than
        ``merge_s`` to each other form one boundary (one ``ros2 param set`` of several
        parameters, or a node's declarations at restart).
    gaps : list of (float, float)
        From :func:`stamp_gaps`.

    Returns
    -------
    list of Segment
        In time order, covering the record except the gaps.
    """
    cuts = []   # (t_end of previous, t_start of next, cause, changes)
    for t, c in sorted(changes_at, key=lambda x: x[0]):
        if not t_first < t < t_last:
            continue
        if cuts and cuts[-1][3] and t - cuts[-1][1] <= merge_s:
            cuts[-1][3].append(c)
            continue
        cuts.append([t, t, None, [c]])
    for a, b in gaps:
        cuts.append([a, b, f'gap {b - a:.3g} s', []])
    cuts.sort(key=lambda x: x[0])
    segs = [Segment(t_first, t_last)]
    for end, start, cause, chs in cuts:
        last = segs[-1]
        if start <= last.t_start:
            last.changes.extend(chs)
            continue
        last.t_end = min(last.t_end, end)
        text = cause or ', '.join(c.text() for c in chs)
        segs.append(Segment(start, t_last, text, list(chs)))
    return segs
