"""Exact, O(1)-per-sample sequence-gap accounting per key and per publisher (pure).

Every rigbus telemetry payload carries ``seq``, increasing by exactly 1 per publisher. A
*stream* is one (key, publisher) pair; the publisher is the zenoh source id (``<zid>/<eid>``)
when the sample carries source info (advanced publishers), else the zid of the sample's zenoh
timestamp (every sample has one when timestamping is on, as ``make_config`` sets), else
``"?"``. Per stream, with ``last`` the previous ``seq``:

* ``seq == last + 1``: in order;
* ``seq > last + 1``: a *gap*; ``seq - last - 1`` samples are counted as *missed*;
* ``seq <= last`` and ``seq <= RESTART_SEQ_MAX``: the publisher *restarted* (same zid, e.g. a
  process that re-created its publisher); counting starts again, nothing is missed;
* otherwise a *duplicate / reordered* sample, counted and ignored for the gap count.

A new publisher on a key (a restarted process has a new zid) opens a new stream; when a key had
an earlier stream this counts as a restart too. The first sample of a stream is never a gap:
what was published before the recorder started is not its loss.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

#: Largest ``seq`` taken as "the publisher started counting again" rather than a duplicate.
RESTART_SEQ_MAX = 16


class SeqEvent(StrEnum):
    """Classification of one sample's ``seq``."""

    FIRST = "first"
    IN_ORDER = "in_order"
    GAP = "gap"
    RESTART = "restart"
    DUPLICATE = "duplicate"


@dataclass(slots=True)
class KeyStats:
    """Counters of one key, summed over its publishers."""

    samples: int = 0
    gaps: int = 0  # gap events
    missed: int = 0  # samples missing inside gaps
    restarts: int = 0
    duplicates: int = 0
    no_seq: int = 0  # samples without a usable seq (not counted in the gap accounting)
    publishers: int = 0
    last_seq: int | None = None

    def as_dict(self) -> dict[str, int | None]:
        return {"samples": self.samples, "gaps": self.gaps, "missed": self.missed, "restarts": self.restarts,
                "duplicates": self.duplicates, "no_seq": self.no_seq, "publishers": self.publishers,
                "last_seq": self.last_seq}


@dataclass(slots=True)
class SequenceTracker:
    """Classify ``seq`` per (key, publisher) and keep :class:`KeyStats` per key."""

    restart_seq_max: int = RESTART_SEQ_MAX
    keys: dict[str, KeyStats] = field(default_factory=dict)
    _last: dict[tuple[str, str], int] = field(default_factory=dict)

    def observe(self, key: str, publisher: str, seq: int) -> tuple[SeqEvent, int]:
        """Account one sample; return its classification and the number of samples it shows missing."""
        stats = self.keys.get(key)
        if stats is None:
            stats = self.keys[key] = KeyStats()
        stats.samples += 1
        stats.last_seq = seq
        stream = (key, publisher)
        last = self._last.get(stream)
        self._last[stream] = seq
        if last is None:
            stats.publishers += 1
            if stats.publishers > 1:
                stats.restarts += 1
                return SeqEvent.RESTART, 0
            return SeqEvent.FIRST, 0
        if seq == last + 1:
            return SeqEvent.IN_ORDER, 0
        if seq > last + 1:
            missed = seq - last - 1
            stats.gaps += 1
            stats.missed += missed
            return SeqEvent.GAP, missed
        if seq <= self.restart_seq_max:
            stats.restarts += 1
            return SeqEvent.RESTART, 0
        # Keep the higher mark so one stray old sample does not make the next one look like a gap.
        self._last[stream] = last
        stats.duplicates += 1
        return SeqEvent.DUPLICATE, 0

    def observe_without_seq(self, key: str) -> None:
        """Count a sample that had no valid ``seq`` (bad payload, delete, foreign publisher)."""
        stats = self.keys.get(key)
        if stats is None:
            stats = self.keys[key] = KeyStats()
        stats.samples += 1
        stats.no_seq += 1

    @property
    def total_gaps(self) -> int:
        return sum(s.gaps for s in self.keys.values())

    @property
    def total_missed(self) -> int:
        return sum(s.missed for s in self.keys.values())
