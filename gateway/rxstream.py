"""Receive counters checked against rig time: a replayed burst of recorded frames is not the live stream.

CAN has no authentication; the 8-bit rolling counter is all a receiver has. A plain counter check
(:class:`gateway.contract.codec.CounterTracker`) rejects repeated and older counters and accepts
any jump ahead as lost frames. That leaves two holes that :class:`LiveStreamTracker` closes:

* **A burst ahead of the live counter.** Frames recorded ``256 k + 1 ...`` frames earlier carry
  counters just ahead of the live ones; injected back to back they would all be accepted. A live
  node sends one frame per DBC cycle (``GenMsgCycleTime``), so the counter can advance only as
  fast as rig time: per frame id, the frames accepted since an *anchor* (re-set every
  ``ANCHOR_S`` of rig time, so a slightly fast sender never accumulates drift) may be at most
  ``round(elapsed / cycle) + JITTER_FRAMES``. A burst gets at most ``JITTER_FRAMES`` (1) frame
  in; the rest is rejected as a :class:`CounterError` ("faster than its cycle").
* **A burst behind the live counter taken as a re-sync.** After a forged jump the real node's
  frames look old; :class:`gateway.contract.rxcounter.ResyncingCounterTracker` follows a run of
  ``RESYNC_FRAMES`` consecutive rejected counters. A replayed burst of 3 recorded frames is such a
  run too. Here a run re-syncs only if the tracked stream has also been **silent** (nothing of
  that id accepted) for ``RESYNC_SILENCE_CYCLES`` cycles of rig time: a live stream never is,
  a replay injected while the node is alive never re-syncs.

Rig time is the gateway's (``now_s``, from RIG_CLOCK or the bus); without it (None, no clock yet)
only the plain counter rules apply. RIG_CLOCK itself is given no cycle here (it *is* the
reference: a lost clock frame would otherwise freeze rig time and every budget); a replayed clock
frame carries an old ``time`` and is the rig-clock checks' business. When the receiver drops
frames itself (its queue overflowed), :meth:`relax` restarts the budgets. Pure: no clock, no I/O.

Residual limit: a single recorded frame whose counter is exactly the next one (recorded a multiple
of 256 frames earlier, 5.12 s at 50 Hz) is accepted once, and displaces the live frame with that
counter; a replay timed at the real cadence *instead of* a silenced real node cannot be told from
it. Both need authenticated frames (a MAC, e.g. AUTOSAR SecOC), which rig.dbc does not have.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from gateway.contract.codec import COUNTER_MODULO, DecodedFrame
from gateway.contract.errors import CounterError


@dataclass(slots=True)
class _Stream:
    last_counter: int
    accepted_s: float | None  # rig time of the last accepted frame
    anchor_s: float | None  # rig time of the anchor ...
    since_anchor: int = 0  # ... and counter steps accepted since it
    run_last: int | None = None  # last rejected counter of a consecutive run
    run_length: int = 0


class LiveStreamTracker:
    """Per frame id: counter continuity, counter rate against rig time, re-sync only after silence."""

    #: Counters this far behind the last one (mod 256) are replays (as CounterTracker).
    REPLAY_WINDOW = COUNTER_MODULO // 2
    #: Consecutive rejected counters that, after a silence of the tracked stream, are the real node.
    RESYNC_FRAMES = 3
    #: Cycles of rig time without an accepted frame before a rejected run may be the real node.
    RESYNC_SILENCE_CYCLES = 3
    #: Frames a live sender may be ahead of rig time (its jitter); a burst gets no more in.
    JITTER_FRAMES = 1
    #: The rate budget restarts from the current frame this often, rig s.
    ANCHOR_S = 1.0

    def __init__(self, cycle_s: Mapping[int, float] | None = None) -> None:
        self.cycle_s = {fid: c for fid, c in (cycle_s or {}).items() if c > 0}
        self._streams: dict[int, _Stream] = {}
        self.resyncs = 0
        self.too_fast = 0  # frames rejected because the counter ran ahead of rig time

    def reset(self, frame_id: int | None = None) -> None:
        """Forget the counters (all frames, or one), e.g. after a link outage."""
        if frame_id is None:
            self._streams.clear()
        else:
            self._streams.pop(frame_id, None)

    def relax(self) -> None:
        """The receiver itself lost frames (its queue overflowed): restart every rate budget.

        Lost frames make the live counters jump and can hold rig time back (a lost RIG_CLOCK), so
        the next frame of each stream becomes its new anchor instead of being judged.
        """
        for s in self._streams.values():
            s.anchor_s, s.since_anchor = None, 0

    def check(self, frame: DecodedFrame, now_s: float | None = None) -> int:
        """Frames missed before ``frame`` (at rig time ``now_s``); raises :class:`CounterError` otherwise."""
        fid = frame.frame_id
        s = self._streams.get(fid)
        if s is None:
            self._streams[fid] = _Stream(frame.counter, now_s, now_s)
            return 0
        if now_s is not None and s.anchor_s is not None and now_s < s.anchor_s:
            s.anchor_s, s.since_anchor = now_s, 0  # rig time went back (restart): restart the budget
        delta = (frame.counter - s.last_counter) % COUNTER_MODULO
        if delta == 0 or delta >= self.REPLAY_WINDOW:
            return self._rejected(s, frame, now_s, f"was {frame.counter} after {s.last_counter}: repeated or replayed")
        cycle = self.cycle_s.get(fid)
        if cycle is not None and now_s is not None and s.anchor_s is not None:
            budget = math.floor((now_s - s.anchor_s) / cycle + 0.5) + self.JITTER_FRAMES
            if s.since_anchor + delta > budget:
                self.too_fast += 1
                return self._rejected(s, frame, now_s, (
                    f"advanced {delta} after {s.since_anchor} in {now_s - s.anchor_s:.3f} s of rig time "
                    f"(cycle {cycle * 1000:.0f} ms): faster than its cycle, not the live stream"))
        self._accept(s, frame.counter, delta, now_s)
        return delta - 1

    def _accept(self, s: _Stream, counter: int, delta: int, now_s: float | None) -> None:
        s.last_counter, s.run_last, s.run_length = counter, None, 0
        s.accepted_s = now_s if now_s is not None else s.accepted_s
        if now_s is not None and (s.anchor_s is None or now_s - s.anchor_s >= self.ANCHOR_S):
            s.anchor_s, s.since_anchor = now_s, 0
        else:
            s.since_anchor += delta

    def _rejected(self, s: _Stream, frame: DecodedFrame, now_s: float | None, why: str) -> int:
        consecutive = s.run_last is not None and frame.counter == (s.run_last + 1) % COUNTER_MODULO
        s.run_last, s.run_length = frame.counter, s.run_length + 1 if consecutive else 1
        cycle = self.cycle_s.get(frame.frame_id)
        silent = (now_s is None or cycle is None or s.accepted_s is None
                  or now_s - s.accepted_s >= self.RESYNC_SILENCE_CYCLES * cycle - 1e-9)
        if s.run_length >= self.RESYNC_FRAMES and silent:
            self.resyncs += 1
            s.anchor_s, s.since_anchor = now_s, 0
            self._accept(s, frame.counter, 0, now_s)
            return 0
        raise CounterError(f'Counter of message "{frame.name}" (0x{frame.frame_id:03X}) {why}')
