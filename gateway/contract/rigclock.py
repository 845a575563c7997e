"""RIG_CLOCK ``time`` on the wire: a 32-bit count of milliseconds that wraps, and how to unwrap it.

The DBC gives RIG_CLOCK ``time`` 32 bits at 0.001 s, range [0, 4294967.295] s. A rig that runs
longer than that (49.7 days) does not saturate: it sends rig time modulo
:data:`RIG_CLOCK_WRAP_S` (:func:`wrap_time_s`), and a consumer unwraps it
(:class:`ClockUnwrapper`) into a continuous rig time. Both sides are pure arithmetic on the
millisecond count, so the unwrapped time is exact (no float drift across a wrap).

Unwrapping takes the shorter way round: a step of less than half the range forward or backward
is taken as it is, so a wrap (4294967.290 -> 0.010) is +0.020 s and a rig restart (1000 -> 0)
is -1000 s. A restart within half a range of the wrap point cannot be told from a wrap.
"""

from __future__ import annotations

#: RIG_CLOCK ``time`` resolution (DBC scale), s.
RIG_CLOCK_RESOLUTION_S = 0.001
#: Counts of the 32-bit ``time`` signal.
RIG_CLOCK_COUNTS = 1 << 32
#: RIG_CLOCK ``time`` wraps to 0 here (2^32 ms = 4294967.296 s, one more count than the DBC maximum).
RIG_CLOCK_WRAP_S = RIG_CLOCK_COUNTS * RIG_CLOCK_RESOLUTION_S


def time_counts(t_s: float) -> int:
    """Rig time in whole milliseconds (rounded), unwrapped."""
    return round(t_s / RIG_CLOCK_RESOLUTION_S)


def wrap_time_s(t_s: float) -> float:
    """The RIG_CLOCK ``time`` value to send for rig time ``t_s`` >= 0: modulo the 32-bit range."""
    return (time_counts(t_s) % RIG_CLOCK_COUNTS) * RIG_CLOCK_RESOLUTION_S


class ClockUnwrapper:
    """Turns received RIG_CLOCK ``time`` values into a continuous rig time (see the module text)."""

    def __init__(self) -> None:
        self._last_counts: int | None = None
        self._wraps = 0

    def reset(self) -> None:
        """Forget the history (a new rig epoch: the next value is taken as it is)."""
        self._last_counts = None
        self._wraps = 0

    def unwrap(self, wire_time_s: float) -> float:
        """Continuous rig time for the next received ``time`` value."""
        counts = time_counts(wire_time_s) % RIG_CLOCK_COUNTS
        last = self._last_counts
        if last is not None:
            half = RIG_CLOCK_COUNTS // 2
            if counts - last < -half:
                self._wraps += 1  # forward across the wrap point
            elif counts - last > half:
                self._wraps -= 1  # backward across it (a jump back just after a wrap)
        self._last_counts = counts
        return (self._wraps * RIG_CLOCK_COUNTS + counts) * RIG_CLOCK_RESOLUTION_S
