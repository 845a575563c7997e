"""Where rig time comes from: the RIG_CLOCK frame, bus timestamps, or extrapolation when the clock dies.

:class:`RigClockSource` is pure: callers pass the monotonic wall time ``now_mono_s``. Rules:

* RIG_CLOCK frames seen recently (``clock_timeout_s``): rig time is the frame's ``time``
  (set by :class:`~gateway.control.ControlCore` itself); no timer cycles.
* never a RIG_CLOCK (a real rig): rig time follows the frames' bus (kernel) timestamps, and
  cycles run on a ``fallback_cycle_hz`` timer.
* RIG_CLOCK went silent (the rig process died) or is not trusted (frozen, see
  :mod:`gateway.clockguard`): rig time is extrapolated at the guard's bounded speed on the same
  timer, so every rig-time timeout still fires.
"""

from __future__ import annotations

from enum import Enum

from gateway.config import LinkConfig


class ClockSource(Enum):
    RIG_CLOCK = "rig_clock"
    EXTRAPOLATED = "extrapolated"
    BUS = "bus"


class RigClockSource:
    """Tracks the clock frames and decides when a timer cycle is due."""

    def __init__(self, cfg: LinkConfig) -> None:
        self.cfg = cfg
        self.source = ClockSource.BUS
        self._clock_mono_s: float | None = None
        self._bus_ts0: float | None = None
        self._next_cycle_mono_s = 0.0
        self._trusted = True

    @property
    def clock_seen(self) -> bool:
        return self._clock_mono_s is not None

    def on_clock_frame(self, now_mono_s: float, trusted: bool = True) -> None:
        """A RIG_CLOCK frame; an untrusted one (frozen) does not pace the cycles: the timer does, at once."""
        self._trusted = trusted
        if trusted:
            self._clock_mono_s = now_mono_s
            self.source = ClockSource.RIG_CLOCK
        elif self._clock_mono_s is None:
            self._clock_mono_s = now_mono_s  # seen, never trusted: extrapolate from now

    def bus_time(self, timestamp_s: float) -> float | None:
        """Rig time for a non-clock frame on a rig without RIG_CLOCK (None once a clock was seen)."""
        if self.clock_seen:
            return None
        if self._bus_ts0 is None:
            self._bus_ts0 = timestamp_s
        return timestamp_s - self._bus_ts0

    def timer_step(self, now_mono_s: float, speed: float) -> float | None:
        """Rig seconds to advance for a timer cycle due now, or None (clock alive / not due)."""
        if self._trusted and self._clock_mono_s is not None and \
                now_mono_s - self._clock_mono_s < self.cfg.clock_timeout_s:
            self._next_cycle_mono_s = 0.0
            return None
        if self._next_cycle_mono_s and now_mono_s < self._next_cycle_mono_s:
            return None
        period = 1.0 / self.cfg.fallback_cycle_hz
        self._next_cycle_mono_s = max(self._next_cycle_mono_s + period, now_mono_s)
        if self.clock_seen:
            self.source = ClockSource.EXTRAPOLATED
        return period * speed

    def next_due_mono_s(self) -> float | None:
        """When the next timer cycle is due (None while the rig clock drives the cycles)."""
        return self._next_cycle_mono_s or None
