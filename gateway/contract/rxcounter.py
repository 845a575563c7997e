"""Receive-side rolling counters that recover from a forged or replayed frame that jumped them ahead.

:class:`gateway.contract.codec.CounterTracker` accepts any jump ahead (lost frames) and rejects
repeated or older counters. A single forged frame with a counter far ahead would then make the
real node's next ~128 frames look like replays, and the drive-status timeout would stop the rig.
:class:`ResyncingCounterTracker` follows the real stream again once ``RESYNC_FRAMES`` rejected
frames in a row carry consecutive counters (a live sender, not a replay): the tracker is reset to
that stream and the frame is accepted. Every rejected frame is still reported (and counted).
"""

from __future__ import annotations

from gateway.contract.codec import COUNTER_MODULO, CounterTracker, DecodedFrame
from gateway.contract.errors import CounterError


class ResyncingCounterTracker:
    """A :class:`CounterTracker` that re-synchronises to a steady stream of "old" counters."""

    #: Consecutive in-sequence rejected frames after which the stream is taken as the real one.
    RESYNC_FRAMES = 3

    def __init__(self) -> None:
        self._tracker = CounterTracker()
        self._rejected: dict[int, tuple[int, int]] = {}  # frame id -> (last rejected counter, run length)
        self.resyncs = 0

    def reset(self, frame_id: int | None = None) -> None:
        self._tracker.reset(frame_id)
        if frame_id is None:
            self._rejected.clear()
        else:
            self._rejected.pop(frame_id, None)

    def check(self, frame: DecodedFrame) -> int:
        """Frames missed before ``frame``; raises :class:`CounterError` for a repeat or replay."""
        try:
            missed = self._tracker.check(frame)
        except CounterError:
            last, run = self._rejected.get(frame.frame_id, (None, 0))
            run = run + 1 if last is not None and frame.counter == (last + 1) % COUNTER_MODULO else 1
            if run >= self.RESYNC_FRAMES:
                self._rejected.pop(frame.frame_id, None)
                self._tracker.reset(frame.frame_id)
                self._tracker.check(frame)
                self.resyncs += 1
                return 0
            self._rejected[frame.frame_id] = (frame.counter, run)
            raise
        self._rejected.pop(frame.frame_id, None)
        return missed
