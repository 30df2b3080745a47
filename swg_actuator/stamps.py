"""ROS time stamps ↔ integer nanoseconds: the one owner of both conversions.

A ``builtin_interfaces/Time`` holds ``sec`` (int32) and ``nanosec`` (uint32, below
10⁹); everything inside the package (clocks, MCAP log times, analysis) counts
integer nanoseconds.  No ROS import: any object with ``sec`` and ``nanosec`` works.
"""

__all__ = ['NS_PER_S', 'stamp_parts_to_ns', 'stamp_to_ns', 'ns_to_stamp_parts', 'ns_to_text',
           'text_to_ns']

#: Nanoseconds per second.
NS_PER_S = 1_000_000_000


def stamp_parts_to_ns(sec, nanosec):
    """Return sec·10⁹ + nanosec: a stamp's two fields as integer ns.

    Examples
    --------
    >>> stamp_parts_to_ns(2, 5)
    2000000005
    """
    return int(sec) * NS_PER_S + int(nanosec)


def stamp_to_ns(stamp):
    """Convert a ``builtin_interfaces/Time``-like object (``sec``, ``nanosec``) to ns."""
    return stamp_parts_to_ns(stamp.sec, stamp.nanosec)


def ns_to_stamp_parts(ns):
    """Return (sec, nanosec) of ``ns`` integer nanoseconds, 0 ≤ nanosec < 10⁹.

    Examples
    --------
    >>> ns_to_stamp_parts(2000000005)
    (2, 5)
    >>> ns_to_stamp_parts(-1)
    (-1, 999999999)
    """
    return divmod(int(ns), NS_PER_S)


def ns_to_text(ns):
    """Return ``ns`` as exact decimal seconds text, ``'<sec>.<nanosec, 9 digits>'``.

    A float keeps about 0.2 µs of an epoch stamp; the text keeps every nanosecond
    (diagnostics carry values as text).

    Examples
    --------
    >>> ns_to_text(1765000000123456789)
    '1765000000.123456789'
    >>> ns_to_text(-1), text_to_ns(ns_to_text(-1))
    ('-0.000000001', -1)
    """
    sec, nanosec = divmod(abs(int(ns)), NS_PER_S)
    return f'{"-" if ns < 0 else ""}{sec}.{nanosec:09d}'


def text_to_ns(text):
    """Parse :func:`ns_to_text`'s ``'[-]<sec>.<nanosec>'`` back to integer ns."""
    text = str(text).strip()
    sign = -1 if text.startswith('-') else 1
    sec, _, frac = text.lstrip('+-').partition('.')
    return sign * stamp_parts_to_ns(sec, (frac + '000000000')[:9] if frac else 0)
