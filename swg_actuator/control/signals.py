"""Setpoint waveforms: constant, step, square, sine, linear chirp.

Each waveform returns the position θ_ref(t) (rad) and its exact rate
ω_ref(t) (rad/s, 0 at the discontinuities of step and square), so a
controller can use velocity feed-forward.  ``t`` is time since the start of
the run; nothing happens before ``start_delay`` (the value is ``offset``)::

    step:   θ = offset + A                                 (t ≥ t0)
    square: θ = offset + A·sgn(sin 2πf(t − t0))
    sine:   θ = offset + A·sin 2πf(t − t0)
    chirp:  θ = offset + A·sin φ(τ),  φ = 2π(f0·τ + (f1 − f0)·τ²/(2T)),  τ = t − t0 ≤ T,
            continuing at f1 after T
"""

import math

from numba import njit
import numpy as np

from swg_actuator import jit_cache

jit_cache.configure()  # before any @njit: a cache per kernel version

__all__ = ['WAVEFORMS', 'WAVEFORM_CODE', 'W_CONSTANT', 'W_STEP', 'W_SQUARE', 'W_SINE',
           'W_CHIRP', 'S_KIND', 'S_AMPLITUDE', 'S_FREQUENCY', 'S_OFFSET', 'S_DELAY',
           'S_F1', 'S_DURATION', 'N_SIGNAL', 'signal_vector', 'signal_value']

WAVEFORMS = ('constant', 'step', 'square', 'sine', 'chirp')
#: Code of each waveform in a signal vector (``s[S_KIND]``): its index in WAVEFORMS.  The
#: kernel dispatches on the named codes below, never on a literal, so reordering or
#: extending WAVEFORMS cannot silently switch waveforms (a test checks every waveform
#: has its ``W_`` code).
WAVEFORM_CODE = {name: code for code, name in enumerate(WAVEFORMS)}
W_CONSTANT = WAVEFORM_CODE['constant']
W_STEP = WAVEFORM_CODE['step']
W_SQUARE = WAVEFORM_CODE['square']
W_SINE = WAVEFORM_CODE['sine']
W_CHIRP = WAVEFORM_CODE['chirp']
S_KIND, S_AMPLITUDE, S_FREQUENCY, S_OFFSET, S_DELAY, S_F1, S_DURATION = range(7)
N_SIGNAL = 7


def signal_vector(waveform='sine', amplitude=0.0, frequency=1.0, offset=0.0,
                  start_delay=0.0, chirp_end_frequency=10.0, chirp_duration=10.0):
    """Pack a waveform description for :func:`signal_value`.

    Raises
    ------
    ValueError
        For an unknown waveform or a non-positive frequency/duration.
    """
    if waveform not in WAVEFORMS:
        raise ValueError(f'waveform = {waveform!r} refused: must be one of {WAVEFORMS}')
    if frequency <= 0.0 or chirp_end_frequency <= 0.0 or chirp_duration <= 0.0:
        raise ValueError('frequency, chirp_end_frequency and chirp_duration must be > 0')
    s = np.zeros(N_SIGNAL)
    s[S_KIND] = WAVEFORM_CODE[waveform]
    s[S_AMPLITUDE] = amplitude
    s[S_FREQUENCY] = frequency
    s[S_OFFSET] = offset
    s[S_DELAY] = start_delay
    s[S_F1] = chirp_end_frequency
    s[S_DURATION] = chirp_duration
    return s


@njit(cache=True, error_model='numpy')
def signal_value(s, t):
    """(θ_ref, ω_ref) of waveform vector ``s`` at time ``t`` (s).

    The formulas are in the module docstring; before ``start_delay`` every
    waveform is ``(offset, 0)``.

    Examples
    --------
    >>> s = signal_vector('sine', amplitude=2.0, frequency=0.25, offset=1.0)
    >>> [round(x, 12) for x in signal_value(s, 1.0)]   # a quarter period: the crest
    [3.0, 0.0]
    """
    kind = int(s[S_KIND])
    a = s[S_AMPLITUDE]
    off = s[S_OFFSET]
    tau = t - s[S_DELAY]
    if kind == W_CONSTANT or tau < 0.0:
        return off, 0.0
    w = 2.0 * math.pi * s[S_FREQUENCY]
    if kind == W_STEP:
        return off + a, 0.0
    if kind == W_SQUARE:
        v = math.sin(w * tau)
        return off + (a if v >= 0.0 else -a), 0.0
    if kind == W_SINE:
        return off + a * math.sin(w * tau), a * w * math.cos(w * tau)
    # W_CHIRP (signal_vector refuses any other name)
    f0 = s[S_FREQUENCY]
    f1 = s[S_F1]
    dur = s[S_DURATION]
    if tau <= dur:
        phase = 2.0 * math.pi * (f0 * tau + 0.5 * (f1 - f0) * tau * tau / dur)
        rate = 2.0 * math.pi * (f0 + (f1 - f0) * tau / dur)
    else:
        phase = (2.0 * math.pi * (f0 * dur + 0.5 * (f1 - f0) * dur)
                 + 2.0 * math.pi * f1 * (tau - dur))
        rate = 2.0 * math.pi * f1
    return off + a * math.sin(phase), a * rate * math.cos(phase)
