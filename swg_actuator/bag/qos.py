"""QoS of a recording subscription, adapted to what the topic's publishers offer (no ROS import).

A recorder must match every publisher of a topic and get as much as they give: the
subscription is reliable only if every publisher is, and transient-local only if every
publisher keeps history (a transient-local reader does not match a volatile writer; a
reliable reader does not match a best-effort writer).  This is rosbag2's
``Rosbag2QoS::adapt_request_to_offers`` (``rosbag2_transport/qos.cpp``) as a pure
function of plain values; the node converts rclpy's profiles to :class:`QosProfile`.
"""

from dataclasses import dataclass
from typing import Iterable, Optional, Sequence, Tuple

__all__ = ['QosProfile', 'SubscriptionQos', 'adapt_request_to_offers', 'INFINITE_NS',
           'RECORD_DEPTH', 'MAX_QUEUE', 'duration_dict']

#: rmw's "infinite" duration in ns (9223372036 s 854775807 ns, as metadata v9 stores it).
INFINITE_NS = 9223372036_854775807
#: Queue depth of a recording subscription for the live stream: 10 s of a 1 kHz topic.  A
#: reliable keep_last reader acknowledges a sample when it enters its queue, not when the
#: recorder takes it, so this queue, not the writer's history, is what a recorder that is
#: CPU-starved for a while (a start-up on a loaded 2-core machine) has to catch up
#: within; a sample arriving at a full queue evicts the oldest unread one, silently.
RECORD_DEPTH = 10000
#: Deepest recording queue requested (messages); the middleware's reader resource limits
#: must allow it (Fast DDS caps a reader at 5000 samples unless configured otherwise,
#: see :func:`swg_actuator.nodes.fastdds.configure_fastdds`).
MAX_QUEUE = 50000

_RELIABILITY = ('reliable', 'best_effort')
_DURABILITY = ('volatile', 'transient_local')


def duration_dict(ns: int) -> dict:
    """Return a duration in ns as metadata v9's ``{'sec', 'nsec'}``.

    Examples
    --------
    >>> duration_dict(1_500_000_000)
    {'sec': 1, 'nsec': 500000000}
    """
    ns = int(ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


@dataclass(frozen=True)
class QosProfile:
    """A publisher's offered QoS, policies by their rosbag2 metadata names.

    Parameters
    ----------
    reliability : {'reliable', 'best_effort'}
    durability : {'volatile', 'transient_local'}
    history : {'keep_last', 'keep_all'}
    depth : int
        History depth (messages).
    deadline_ns, lifespan_ns, liveliness_lease_ns : int
        Durations in ns (:data:`INFINITE_NS` = none).
    liveliness : str
        ``'automatic'`` or ``'manual_by_topic'``.
    avoid_ros_namespace_conventions : bool
    """

    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'keep_last'
    depth: int = 10
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self):
        if self.reliability not in _RELIABILITY:
            raise ValueError(f'reliability = {self.reliability!r} refused: allowed '
                             f'{", ".join(_RELIABILITY)}')
        if self.durability not in _DURABILITY:
            raise ValueError(f'durability = {self.durability!r} refused: allowed '
                             f'{", ".join(_DURABILITY)}')

    def metadata(self) -> dict:
        """Return the profile as rosbag2 metadata v9 stores an offered QoS."""
        return {
            'history': self.history, 'depth': int(self.depth),
            'reliability': self.reliability, 'durability': self.durability,
            'deadline': duration_dict(self.deadline_ns),
            'lifespan': duration_dict(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': duration_dict(self.liveliness_lease_ns),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }


@dataclass(frozen=True)
class SubscriptionQos:
    """The QoS a recorder subscribes with, and why.

    Attributes
    ----------
    reliability, durability : str
        As in :class:`QosProfile`.
    depth : int
        Keep-last depth of the subscription queue.
    warnings : tuple of str
        Mixed offers: which publishers the chosen policy gets less from.
    """

    reliability: str
    durability: str
    depth: int
    warnings: Tuple[str, ...] = ()


def adapt_request_to_offers(topic: str, offers: Iterable[QosProfile],
                            depth: int = RECORD_DEPTH,
                            default: Optional[SubscriptionQos] = None) -> SubscriptionQos:
    """Return the subscription QoS that matches every offer and loses the least.

    Rules (rosbag2's): reliability is ``reliable`` when every publisher offers it, else
    ``best_effort`` (a reliable reader would not match the best-effort writers);
    durability is ``transient_local`` when every publisher keeps history (their history
    is then delivered on matching, and the queue is made deeper by the largest offered
    depth, so that ``depth`` is left for the live stream), else ``volatile``.  Mixed
    offers are allowed and named in ``warnings``.  The depth is at most
    :data:`MAX_QUEUE`.  With no publisher yet the default request (reliable,
    volatile) is made, so that the first messages of a publisher that comes up later
    are not missed.

    Parameters
    ----------
    topic : str
        Topic name (for the warnings).
    offers : iterable of QosProfile
        One per publisher currently in the graph.
    depth : int
        Keep-last depth (messages) for the live stream, ≥ 1.
    default : SubscriptionQos, optional
        Request when there are no offers.

    Returns
    -------
    SubscriptionQos

    Examples
    --------
    >>> q = adapt_request_to_offers('/x', [QosProfile(durability='transient_local'),
    ...                                    QosProfile(reliability='best_effort')])
    >>> q.reliability, q.durability
    ('best_effort', 'volatile')
    >>> len(q.warnings)
    2
    """
    if int(depth) < 1:
        raise ValueError(f'depth = {depth!r} refused: a subscription queue needs at least '
                         f'one slot, allowed >= 1 messages')
    offers: Sequence[QosProfile] = list(offers)
    if not offers:
        return default or SubscriptionQos('reliable', 'volatile', int(depth))
    warnings = []
    reliable = [o.reliability == 'reliable' for o in offers]
    if all(reliable):
        reliability = 'reliable'
    else:
        reliability = 'best_effort'
        if any(reliable):
            warnings.append(f'{topic}: {sum(reliable)} of {len(offers)} publishers offer '
                            f'reliable, subscribing best_effort to match all of them')
    keep = [o.durability == 'transient_local' for o in offers]
    if all(keep):
        durability = 'transient_local'
        # the publishers' history arrives at once on matching, on top of the live stream:
        # with a queue only as deep as that history, the recorder could not fall behind
        # by a single sample without losing one (a 5000-deep history into a 5000-deep
        # queue lost 7–14 % of a 120 s soak's states inside the bags)
        depth = int(depth) + max(int(o.depth) for o in offers)
    else:
        durability = 'volatile'
        if any(keep):
            warnings.append(f'{topic}: {sum(keep)} of {len(offers)} publishers offer '
                            f'transient_local, subscribing volatile: their history is '
                            f'not delivered')
    return SubscriptionQos(reliability, durability, min(int(depth), MAX_QUEUE),
                           tuple(warnings))
