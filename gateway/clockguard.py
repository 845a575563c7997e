"""Trust in the rig clock: RIG_CLOCK judged against the gateway's own monotonic clock.

Pure: every call takes the gateway's monotonic time ``now_mono_s``; nothing here reads a clock.
:class:`RigClockGuard` unwraps RIG_CLOCK ``time`` (:class:`~gateway.contract.rigclock.ClockUnwrapper`)
and raises a fault, each with its own ``state/gateway`` reason (:class:`ClockFault`), when

* ``rig_clock:frozen`` - frames keep coming but ``time`` has not advanced for ``frozen_after_s``
  (wall); such frames no longer set rig time (:attr:`ClockReading.trusted` is false);
* ``rig_clock:jump`` - ``time`` went back (any step back), or ran ahead of what the declared
  ``speed`` allows in the wall time that passed by more than ``jump_tolerance_s``;
* ``rig_clock:speed`` - the declared ``speed`` is not finite or outside [``min_speed``, ``max_speed``]
  (0 included);
* ``rig_clock:silent`` - no RIG_CLOCK frame for ``silent_after_s`` (wall) after one was seen
  (judged on every call: a cycle of the fallback timer, or the frame that ends the silence).

A fault stays raised ``recover_s`` (wall) after its cause is gone, so one safe stop runs to its
end instead of flapping. The forward check compares each frame with the earliest arrival seen
(the largest ``time - speed * own time``; between frames it is forgotten at up to half the
declared rate, so a rig that falls behind its speed is followed), so frames that are merely late
(a burst after a stall) never look like a jump; only a clock that runs ahead does.

The gateway's **own time** (:meth:`~RigClockGuard.own_s`) is its monotonic time, less any
time during which the gateway itself holds the rig (a lock-step rig waiting for the gateway's
answer, :meth:`~RigClockGuard.set_held`). An own-time interval counts
:attr:`~RigClockGuard.speed_eff` rig seconds per second: the declared speed bounded to
[1, ``max_speed``], so whatever the clock claims, the gateway's timeouts never last longer in
wall time than at real time. They never trip sooner than ``min_own_timeout_s`` of own time either
(:meth:`~RigClockGuard.own_age_rig_s`): at ``--speed 4`` the 0.1 s status timeout would be 25 ms
of wall time, which the scheduler of a loaded machine takes now and then between two frames.
:meth:`~RigClockGuard.own_at` maps a rig time to the own time at
which the gateway first saw the rig there, so a command stamped ``t`` can be aged by the
gateway's clock (:meth:`~RigClockGuard.own_age_s`).

**Lock-step** (RIG_CLOCK ``lockstep`` = 1, a simulator that steps only when every participant
has answered): rig time then stands still whenever any participant is slow, so the own-time
timeouts and the silence check are off and rig time rules (``gateway/lockstep.py`` judges a
silent lock-step rig); frozen, jump and a zero speed are still faults. A real rig never sets it.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum

from gateway.config import RigClockConfig
from gateway.contract.rigclock import ClockUnwrapper

#: A step back smaller than this is rounding, not a jump, s (RIG_CLOCK resolution is 1 ms).
BACK_EPS_S = 0.0005
#: How fast the earliest-arrival reference is forgotten, as a fraction of the declared speed:
#: a rig may fall behind its declared speed by up to half without the forward check going stale.
REFERENCE_DECAY = 0.5
#: RIG_CLOCK arrivals kept for :meth:`RigClockGuard.mono_at` (20 rig s at the rig's 50 Hz).
HISTORY_FRAMES = 1024


class ClockFault(StrEnum):
    """Reasons in ``state/gateway`` (cross-team names)."""

    FROZEN = "rig_clock:frozen"
    JUMP = "rig_clock:jump"
    SPEED = "rig_clock:speed"
    SILENT = "rig_clock:silent"


@dataclass(frozen=True, slots=True)
class ClockReading:
    """One RIG_CLOCK frame as the guard judged it."""

    time_s: float  # unwrapped rig time
    speed: float  # declared speed, as received
    trusted: bool  # may set rig time and pace cycles (false while frozen)
    jumped_back_s: float = 0.0  # > 0: time went back by this much


class RigClockGuard:
    """Judges RIG_CLOCK frames and keeps the map rig time -> the gateway's monotonic time."""

    def __init__(self, cfg: RigClockConfig) -> None:
        self.cfg = cfg
        self._unwrap = ClockUnwrapper()
        self._held_until: dict[ClockFault, float] = {}
        self._frozen = False
        self._speed_bad = False
        self._held_total_s = 0.0
        self._held_since: float | None = None
        self.lockstep = False  # the last RIG_CLOCK asked for lock-step (a simulator that waits for us)
        self.reset()

    def reset(self) -> None:
        """A new epoch (the CAN link came back: the rig may have restarted): forget the clock's history."""
        self._unwrap.reset()
        self._last_t: float | None = None
        self._last_own: float | None = None
        self._advance_own: float | None = None
        self._ref_offset: float | None = None
        self._ref_mono = 0.0
        self._ref_speed = 0.0
        self._frozen = False
        self.declared_speed = 1.0
        self._times: deque[float] = deque(maxlen=HISTORY_FRAMES)
        self._owns: deque[float] = deque(maxlen=HISTORY_FRAMES)

    # --- the gateway's own time ---------------------------------------------------------------
    def own_s(self, now_mono_s: float) -> float:
        """The gateway's own time now: monotonic time minus the time it held the rig (lock-step).

        Only for the current ``now_mono_s`` (holds only accumulate): keep own times, not mono times.
        """
        held = self._held_total_s + (now_mono_s - self._held_since if self._held_since is not None else 0.0)
        return now_mono_s - held

    def set_held(self, held: bool, now_mono_s: float) -> None:
        """The gateway holds the rig's time (a lock-step rig waits for its answer) from now / no longer."""
        if held and self._held_since is None:
            self._held_since = now_mono_s
        elif not held and self._held_since is not None:
            self._held_total_s += now_mono_s - self._held_since
            self._held_since = None

    @property
    def speed_eff(self) -> float:
        """Rig seconds per own second for the gateway's own timeouts: the declared speed in [1, max_speed]."""
        s = self.declared_speed
        return min(max(s, 1.0), self.cfg.max_speed) if math.isfinite(s) else 1.0

    def rig_seconds(self, own_elapsed_s: float) -> float:
        """An own-time interval in rig seconds."""
        return own_elapsed_s * self.speed_eff

    def own_age_rig_s(self, own_elapsed_s: float, limit_s: float) -> float:
        """An own-time age in rig seconds as judged against a rig-time ``limit_s``.

        Exceeds ``limit_s`` only once ``own_elapsed_s`` exceeds both ``limit_s / speed_eff`` and
        ``min_own_timeout_s`` (below that floor it is capped at the limit).
        """
        age = own_elapsed_s * self.speed_eff
        if self.lockstep:  # the rig's time stands still while any participant is slow: rig time rules
            return min(age, limit_s)
        return age if own_elapsed_s > self.cfg.min_own_timeout_s else min(age, limit_s)

    def own_at(self, t_s: float) -> float | None:
        """Own time at which the gateway first saw rig time reach ``t_s`` (None: no clock frame yet).

        Older than the history, or newer than the newest frame (rig time extrapolated while the
        clock is silent or frozen): extrapolated from the nearest frame at :attr:`speed_eff`.
        """
        if not self._times:
            return None
        if t_s > self._times[-1]:
            return self._owns[-1] + (t_s - self._times[-1]) / self.speed_eff
        i = bisect.bisect_left(self._times, t_s - 1e-9)
        if i == 0 and t_s < self._times[0]:
            return self._owns[0] - (self._times[0] - t_s) / self.speed_eff
        return self._owns[i]

    def own_age_s(self, t_s: float, now_mono_s: float, limit_s: float) -> float | None:
        """Age of rig time ``t_s`` by the gateway's own clock, rig seconds, judged against ``limit_s``
        (:meth:`own_age_rig_s`; < 0: ahead; None: no clock yet)."""
        own = self.own_at(t_s)
        return None if own is None else self.own_age_rig_s(self.own_s(now_mono_s) - own, limit_s)

    # --- frames -------------------------------------------------------------------------------
    def on_frame(self, wire_time_s: float, speed: float, now_mono_s: float, lockstep: bool = False) -> ClockReading:
        """Judge one RIG_CLOCK frame received at ``now_mono_s``.

        ``lockstep``: the rig steps only when the gateway lets it (RIG_CLOCK ``lockstep`` = 1), so a
        declared speed above ``max_speed`` (``--speed max`` declares the DBC maximum) is plausible.
        """
        cfg = self.cfg
        t = self._unwrap.unwrap(wire_time_s)
        own = self.own_s(now_mono_s)
        self.lockstep = lockstep
        top = math.inf if lockstep else cfg.max_speed
        self._speed_bad = not (math.isfinite(speed) and cfg.min_speed <= speed <= top)
        if self._speed_bad:
            self._raise(ClockFault.SPEED, now_mono_s)
        self.declared_speed = speed
        last = self._last_t
        back = 0.0
        if self._last_own is not None and not lockstep and own - self._last_own > self.cfg.silent_after_s:
            self._raise(ClockFault.SILENT, now_mono_s)  # a silence ended with this frame
        if last is None or t > last:
            if last is not None and self._forward_jump(t, own):
                self._raise(ClockFault.JUMP, now_mono_s)
            self._frozen = False
            self._advance_own = own
            self._times.append(t)
            self._owns.append(own)
        elif t < last - BACK_EPS_S:
            back = last - t
            self._raise(ClockFault.JUMP, now_mono_s)
            self._ref_offset = None  # re-anchor the forward check on the new time line
            self._times.clear()
            self._owns.clear()
            self._times.append(t)
            self._owns.append(own)
            self._frozen = False
            self._advance_own = own
        else:  # no advance
            assert self._advance_own is not None
            if own - self._advance_own >= cfg.frozen_after_s:
                self._frozen = True
        if self._frozen:
            self._raise(ClockFault.FROZEN, now_mono_s)
        self._last_t, self._last_own = t, own
        self._update_reference(t, own)
        return ClockReading(t, speed, trusted=not self._frozen, jumped_back_s=back)

    def _bounded_speed(self) -> float:
        s = self.declared_speed
        return min(max(s, self.cfg.min_speed), self.cfg.max_speed) if math.isfinite(s) else 1.0

    def _forward_jump(self, t: float, own: float) -> bool:
        """Whether rig time ``t`` is further ahead than the declared speed allows since the earliest arrival."""
        if self._ref_offset is None or self._ref_speed != self._bounded_speed():
            return False
        # The reference is not decayed over the gap to this frame: a clock that kept its pace
        # through a silence is where it should be, however long the silence.
        if t - self._ref_speed * own > self._ref_offset + self.cfg.jump_tolerance_s:
            self._ref_offset = None  # re-anchor on the jumped time line
            return True
        return False

    def _update_reference(self, t: float, own: float) -> None:
        s = self._bounded_speed()
        offset = t - s * own
        if self._ref_offset is None or self._ref_speed != s:
            self._ref_offset, self._ref_mono, self._ref_speed = offset, own, s
            return
        decayed = self._ref_offset - REFERENCE_DECAY * s * (own - self._ref_mono)
        self._ref_offset, self._ref_mono = max(offset, decayed), own

    # --- faults -------------------------------------------------------------------------------
    def _raise(self, fault: ClockFault, now_mono_s: float) -> None:
        self._held_until[fault] = now_mono_s + self.cfg.recover_s

    @property
    def clock_seen(self) -> bool:
        return self._last_own is not None

    @property
    def trusted(self) -> bool:
        """Whether the last frame may pace the cycles (false while the clock is frozen)."""
        return not self._frozen

    def faults(self, now_mono_s: float) -> list[str]:
        """The clock faults raised at ``now_mono_s`` (sorted reasons; empty when the clock is trusted)."""
        # A lock-step rig is silent whenever a participant is slow; gateway/lockstep.py judges its silence.
        if self._last_own is not None and not self.lockstep and \
                self.own_s(now_mono_s) - self._last_own > self.cfg.silent_after_s:
            self._raise(ClockFault.SILENT, now_mono_s)
        if self._frozen:
            self._raise(ClockFault.FROZEN, now_mono_s)
        if self._speed_bad:
            self._raise(ClockFault.SPEED, now_mono_s)
        return sorted(str(f) for f, until in self._held_until.items() if now_mono_s < until)
