"""The servo loop's record in a bag: setpoint and joint_states as arrays, by joint name.

:func:`read_loop` decodes every message of a :class:`~swg_actuator.bag.reader.BagReader`
and keeps the loop topics (setpoint θ_ref, joint_states θ_m, θ_o, T_m, T_g) plus what
tells the gear ratio (``/parameter_events``, analyzer_node's ``/diagnostics``).  Used by
``analyze_bag`` and ``demo``.
"""

import math

import numpy as np

from ..analysis.latency import stamp_to_ns
from .reader import BagError

__all__ = ['LoopData', 'read_loop', 'load_loop', 'usable_ratio', 'JOINT_STATE',
           'PARAMETER_EVENT', 'DIAGNOSTIC_ARRAY']

JOINT_STATE = 'sensor_msgs/msg/JointState'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'


class LoopData:
    """Arrays extracted from the setpoint and joint_states topics of a bag.

    Attributes
    ----------
    t0_ns : int
        Common time origin (first stamp, ns); all ``t_*`` are seconds after it.
    t_sp, sp : ndarray
        Setpoint stamps (s) and θ_ref (rad).
    t_js, theta_m, theta_o, torque_m, torque_g : ndarray
        joint_states stamps (s), θ_m, θ_o (rad), T_m (Nm motor side), T_g (Nm output).
    sp_log_ns, sp_stamp_ns, js_log_ns, js_stamp_ns : ndarray of int
        MCAP log times and header stamps (ns) for latency figures.
    skipped : dict
        ``{reason: count}`` of loop messages left out (no such joint, non-finite value,
        zero stamp).
    parameter_events : list of (int, object)
        ``(log_ns, ParameterEvent)`` recorded on any ParameterEvent topic.
    analyzer_ratio : float or None
        The ``ratio`` the recording analyzer_node reported in /diagnostics, if any.
    """


def _stamp_ns(msg):
    return stamp_to_ns(msg.header.stamp)


def _joint_names(counter, names):
    if len(counter) < 5:
        counter.add(tuple(str(n) for n in names))


def _check_loop_type(reader, name, option):
    t = reader.topics[name].type
    if t != JOINT_STATE:
        raise BagError(f'{option} = {name} refused: the topic is {t}, analyze_bag needs '
                       f'{JOINT_STATE}')


def _no_joint(topic, joint, option, seen):
    found = '; '.join('[' + ', '.join(n) + ']' if n else '[] (no names)' for n in sorted(seen))
    return BagError(f'{option} = {joint} refused: no {topic} message names that joint '
                    f'(names found: {found or "none"}); give {option} with one of them')


def read_loop(reader, setpoint_topic, state_topic, output_joint='output_joint',
              input_joint='input_joint', progress=None):
    """Read the loop record of a bag: every message decoded, the loop topics kept.

    Joint names are matched exactly (one policy: a name that is not there is reported with
    the names found, never replaced by an index). Loop messages without the joint, with a
    non-finite angle or with a zero stamp (sim time before the first /clock) are left out
    and counted in ``LoopData.skipped``.

    Parameters
    ----------
    reader : BagReader
    setpoint_topic, state_topic : str
        Topic names as the user gave them (see :meth:`BagReader.resolve`).
    output_joint, input_joint : str
        Joint names in the setpoint and joint_states messages.
    progress : callable, optional
        Wraps the message iterator (e.g. a tqdm progress bar).

    Returns
    -------
    tuple of (LoopData or None, dict)
        None when either loop topic is absent; the dict counts decoded messages per topic.

    Raises
    ------
    BagError
        A loop topic of the wrong type, or no message carrying the joint names.
    """
    sp_name = reader.resolve(setpoint_topic)
    js_name = reader.resolve(state_topic)
    if sp_name is not None:
        _check_loop_type(reader, sp_name, '--setpoint-topic')
    if js_name is not None:
        _check_loop_type(reader, js_name, '--state-topic')
    sp, js, events = [], [], []
    skipped = {}
    names_sp, names_js = set(), set()
    ratios = []
    decoded = {name: 0 for name in reader.topics}

    def skip(reason):
        skipped[reason] = skipped.get(reason, 0) + 1

    it = reader.messages()
    for m in (progress(it) if progress else it):
        decoded[m.topic] = decoded.get(m.topic, 0) + 1
        msg = m.message
        if m.topic == sp_name:
            names = list(msg.name)
            if output_joint not in names:
                _joint_names(names_sp, names)
                skip(f'{sp_name} without joint {output_joint}')
                continue
            i = names.index(output_joint)
            stamp = _stamp_ns(msg)
            if len(msg.position) <= i:
                skip(f'{sp_name} without a position for {output_joint}')
            elif stamp == 0:
                skip(f'{sp_name} with a zero stamp')
            elif not math.isfinite(msg.position[i]):
                skip(f'{sp_name} with a non-finite position')
            else:
                sp.append((stamp, m.log_time_ns, msg.position[i]))
        elif m.topic == js_name:
            names = list(msg.name)
            if output_joint not in names or input_joint not in names:
                _joint_names(names_js, names)
                skip(f'{js_name} without joints {input_joint}, {output_joint}')
                continue
            io, ii = names.index(output_joint), names.index(input_joint)
            stamp = _stamp_ns(msg)
            if len(msg.position) <= max(io, ii):
                skip(f'{js_name} without positions for both joints')
                continue
            pm, po = msg.position[ii], msg.position[io]
            if stamp == 0:
                skip(f'{js_name} with a zero stamp')
            elif not (math.isfinite(pm) and math.isfinite(po)):
                skip(f'{js_name} with a non-finite position')
            else:
                eff = msg.effort
                js.append((stamp, m.log_time_ns, pm, po,
                           eff[ii] if len(eff) > ii else np.nan,
                           eff[io] if len(eff) > io else np.nan))
        elif m.type == PARAMETER_EVENT:
            events.append((m.log_time_ns, msg))
        elif m.type == DIAGNOSTIC_ARRAY and not ratios:
            for st in msg.status:
                if str(st.name).startswith('analyzer_node'):
                    for kv in st.values:
                        if kv.key == 'ratio':
                            try:
                                r = float(kv.value)
                            except ValueError:
                                continue
                            if usable_ratio(r):
                                ratios.append(r)
    if sp_name is None or js_name is None:
        return None, decoded
    if not sp and names_sp:
        raise _no_joint(sp_name, output_joint, '--output-joint', names_sp)
    if not js and names_js:
        both = f'{input_joint}, {output_joint}'
        raise _no_joint(js_name, both, '--input-joint/--output-joint', names_js)
    d = LoopData()
    d.skipped = skipped
    d.parameter_events = events
    d.analyzer_ratio = ratios[0] if ratios else None
    sp_a = np.array(sp, dtype=float).reshape(-1, 3)
    js_a = np.array(js, dtype=float).reshape(-1, 6)
    d.sp_stamp_ns = np.array([r[0] for r in sp], dtype=np.int64)
    d.sp_log_ns = np.array([r[1] for r in sp], dtype=np.int64)
    d.js_stamp_ns = np.array([r[0] for r in js], dtype=np.int64)
    d.js_log_ns = np.array([r[1] for r in js], dtype=np.int64)
    firsts = [a.min() for a in (d.sp_stamp_ns, d.js_stamp_ns) if a.size]
    d.t0_ns = int(min(firsts)) if firsts else 0
    o_sp = np.argsort(d.sp_stamp_ns, kind='stable')
    o_js = np.argsort(d.js_stamp_ns, kind='stable')
    d.t_sp = (d.sp_stamp_ns[o_sp] - d.t0_ns) * 1e-9
    d.sp = sp_a[o_sp, 2]
    d.t_js = (d.js_stamp_ns[o_js] - d.t0_ns) * 1e-9
    d.theta_m = js_a[o_js, 2]
    d.theta_o = js_a[o_js, 3]
    d.torque_m = js_a[o_js, 4]
    d.torque_g = js_a[o_js, 5]
    return d, decoded


def load_loop(reader, setpoint_topic, state_topic, output_joint='output_joint',
              input_joint='input_joint'):
    """Like :func:`read_loop`, but None also when either stream has fewer than 2 samples."""
    d, decoded = read_loop(reader, setpoint_topic, state_topic, output_joint, input_joint)
    if d is None or d.t_sp.size < 2 or d.t_js.size < 2:
        return None, decoded
    return d, decoded


def usable_ratio(v):
    """Tell whether a recorded ratio is usable: inside gear.ratio's range (NaN is not)."""
    return (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and 1.0 <= abs(v) <= 1000.0)
