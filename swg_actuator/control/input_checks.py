"""Checks of what the controller receives: joint states and setpoints, by name, finite, bounded.

One policy for reading a sensor_msgs/JointState: a joint is found by its name,
never by its position in the message; a message that lacks a wanted name is
refused and its names are kept for diagnostics, not guessed at (index 0/1 of
someone else's joints would close the loop on the wrong axis).  The arrays a
reader needs must be as long as ``name`` (the JointState convention) and their
values finite.

No ROS import: the checks read any object with ``name``, ``position`` and
``velocity`` sequences (e.g. :class:`~swg_actuator.nodes.raw_message.JointStateView`).
"""

import math
from typing import Dict, NamedTuple, Optional, Sequence, Tuple

__all__ = ['JointLookup', 'SetpointGuard', 'GearState', 'ReceivedState', 'read_state']


class GearState(NamedTuple):
    """Both sides of the gear as one joint_states message reports them (rad, rad/s)."""

    motor_angle: float       #: θ_m, at the motor shaft
    motor_velocity: float    #: ω_m
    output_angle: float      #: θ_o, at the gear output
    output_velocity: float   #: ω_o


class ReceivedState(NamedTuple):
    """A checked joint_states message: its stamp, the gear state and when it arrived."""

    stamp_ns: int            #: header stamp (ns, the node clock of the sender)
    gear: GearState
    received_ns: int         #: steady-clock arrival time (ns), for the state's age


class JointLookup:
    """Indices of the wanted joint names in a message's ``name``, by name only.

    Parameters
    ----------
    wanted : sequence of str
        Joint names, in the order the indices are returned.

    Examples
    --------
    >>> look = JointLookup(['motor', 'out'])
    >>> look.indices(('out', 'motor')), look.indices(('a', 'b')), look.unknown
    ((1, 0), None, ('a', 'b'))
    """

    def __init__(self, wanted: Sequence[str]):
        self.wanted = tuple(wanted)
        self._names: Optional[tuple] = None
        self._indices: Optional[Tuple[int, ...]] = None
        #: The names of the last message that lacked a wanted joint (for diagnostics).
        self.unknown: tuple = ()

    def indices(self, names: Sequence[str]) -> Optional[Tuple[int, ...]]:
        """Return the index of each wanted name in ``names``, or None if one is missing."""
        names = tuple(names)
        if names != self._names:               # the layout rarely changes: cache it
            self._names = names
            where = {n: i for i, n in reversed(list(enumerate(names)))}
            self._indices = (tuple(where[w] for w in self.wanted)
                             if all(w in where for w in self.wanted) else None)
        if self._indices is None:
            self.unknown = names
        return self._indices


def read_state(msg, lookup: JointLookup) -> Tuple[Optional[GearState], str]:
    """Return ``(GearState(θ_m, ω_m, θ_o, ω_o), '')`` from a two-joint state, or ``(None, why)``.

    ``lookup`` wants (input joint, output joint).  Reasons: ``unknown_joint`` (a
    wanted name missing), ``malformed`` (position or velocity not as long as
    ``name``), ``not_finite``.
    """
    idx = lookup.indices(msg.name)
    if idx is None:
        return None, 'unknown_joint'
    n = len(msg.name)
    if len(msg.position) != n or len(msg.velocity) != n:
        return None, 'malformed'
    ii, io = idx
    s = GearState(msg.position[ii], msg.velocity[ii], msg.position[io], msg.velocity[io])
    if not all(math.isfinite(x) for x in s):
        return None, 'not_finite'
    return s, ''


class SetpointGuard:
    """Validate output-position setpoints and bound them to a position range.

    A setpoint message must name the output joint, carry a finite position (and a
    finite velocity, if it has velocities) in arrays as long as ``name``.  Valid
    positions outside ``[minimum, maximum]`` are *clamped* to the range, with the
    velocity feed-forward set to 0 there (a soft limit, as joint limits are
    enforced in ros2_control); velocities beyond ``max_velocity`` are clamped to
    it.  Everything refused or clamped is counted by reason in :attr:`counts`.

    Parameters
    ----------
    joint : str
        The output joint's name.
    minimum, maximum : float
        Position range θ_ref ∈ [minimum, maximum] (rad), ``minimum < maximum``.
    max_velocity : float
        Bound of |ω_ref| (rad/s), > 0.

    Examples
    --------
    >>> from types import SimpleNamespace as M
    >>> g = SetpointGuard('out', -1.0, 1.0, 10.0)
    >>> g.accept(M(name=('out',), position=(0.5,), velocity=(0.1,)))
    (0.5, 0.1)
    >>> g.accept(M(name=('out',), position=(1e30,), velocity=()))
    (1.0, 0.0)
    >>> g.accept(M(name=('other',), position=(0.5,), velocity=())), g.counts['unknown_joint']
    (None, 1)
    """

    REASONS = ('undecodable', 'unknown_joint', 'malformed', 'not_finite')

    def __init__(self, joint: str, minimum: float, maximum: float, max_velocity: float):
        self.lookup = JointLookup([joint])
        self.set_bounds(minimum, maximum, max_velocity)
        self.counts: Dict[str, int] = dict.fromkeys(('accepted', 'clamped') + self.REASONS, 0)

    def set_bounds(self, minimum: float, maximum: float, max_velocity: float) -> None:
        """Change the bounds (a live parameter change)."""
        if not minimum < maximum or not max_velocity > 0.0:
            raise ValueError(f'setpoint bounds [{minimum}, {maximum}] rad, '
                             f'|ω| <= {max_velocity} rad/s refused: need min < max, bound > 0')
        self.minimum, self.maximum, self.max_velocity = minimum, maximum, max_velocity

    def refuse(self, reason: str) -> None:
        """Count a setpoint refused before it could be read (``undecodable``)."""
        self.counts[reason] += 1

    @property
    def refused(self) -> int:
        """Return the number of setpoints refused for any reason."""
        return sum(self.counts[r] for r in self.REASONS)

    def accept(self, msg) -> Optional[Tuple[float, float]]:
        """Return the bounded ``(θ_ref, ω_ref)`` of ``msg``, or None (counted) if refused."""
        idx = self.lookup.indices(msg.name)
        if idx is None:
            self.counts['unknown_joint'] += 1
            return None
        n = len(msg.name)
        if len(msg.position) != n or len(msg.velocity) not in (0, n):
            self.counts['malformed'] += 1
            return None
        (i,) = idx
        theta = msg.position[i]
        omega = msg.velocity[i] if msg.velocity else 0.0
        if not (math.isfinite(theta) and math.isfinite(omega)):
            self.counts['not_finite'] += 1
            return None
        self.counts['accepted'] += 1
        return self.bound(theta, omega)

    def bound(self, theta: float, omega: float) -> Tuple[float, float]:
        """Return ``(θ, ω)`` clamped to the range (counted when it changes anything)."""
        if theta < self.minimum or theta > self.maximum:
            self.counts['clamped'] += 1
            return min(max(theta, self.minimum), self.maximum), 0.0
        if abs(omega) > self.max_velocity:
            self.counts['clamped'] += 1
            return theta, math.copysign(self.max_velocity, omega)
        return theta, omega
