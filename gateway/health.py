"""Health counters of the gateway: rejected commands, bad frames, bus errors, link outages.

Plain counters (no I/O, no clock); :meth:`Health.snapshot` gives the nested dict that goes
into ``state/gateway``. Counter names are stable: they are part of the Zenoh contract.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from gateway.contract.errors import (
    CounterError,
    CrcError,
    FrameError,
    FrameLengthError,
    SignalRangeError,
    UnknownFrameError,
)

#: Bad-frame counter name per codec error (most specific first).
_FRAME_ERROR_NAMES: tuple[tuple[type[FrameError], str], ...] = (
    (UnknownFrameError, "unknown_id"),
    (FrameLengthError, "bad_length"),
    (CrcError, "crc"),
    (CounterError, "counter"),
    (SignalRangeError, "range"),
)


def frame_error_name(err: FrameError) -> str:
    """Counter name of a codec error."""
    for cls, name in _FRAME_ERROR_NAMES:
        if isinstance(err, cls):
            return name
    return "other"


@dataclass
class Outage:
    """One CAN link outage (wall seconds since the gateway started; end None while ongoing)."""

    start_s: float
    end_s: float | None = None
    cause: str = ""


@dataclass
class Health:
    """All counters; mutate only from the control-loop thread (reads may race harmlessly)."""

    #: How many past outages ``state/gateway`` lists.
    OUTAGE_HISTORY = 10

    commands_accepted: Counter[str] = field(default_factory=Counter)
    commands_rejected: Counter[str] = field(default_factory=Counter)  # by reason
    commands_rejected_by_key: Counter[str] = field(default_factory=Counter)
    clamps: Counter[str] = field(default_factory=Counter)  # by field
    frames_rx: int = 0
    frames_tx: int = 0
    bad_frames: Counter[str] = field(default_factory=Counter)  # by frame_error_name
    frames_missed: int = 0  # counter jumps: frames lost on the bus
    error_frames: int = 0
    bus_errors: Counter[str] = field(default_factory=Counter)  # recv / send failures
    tares: int = 0  # accepted tares
    tare_refused: Counter[str] = field(default_factory=Counter)  # by gateway.tare.TareRefusal
    resets_refused: Counter[str] = field(default_factory=Counter)  # interlocks_unknown / estop_pressed
    commands_expired: Counter[str] = field(default_factory=Counter)  # stored setpoints that aged out
    interlock_clamps: int = 0  # hoist velocity zeroed at a travel limit
    reconnects: int = 0
    cycles: int = 0
    outages: list[Outage] = field(default_factory=list)

    def count_frame_error(self, err: FrameError) -> str:
        name = frame_error_name(err)
        self.bad_frames[name] += 1
        return name

    def outage_started(self, t_s: float, cause: str) -> None:
        if self.outages and self.outages[-1].end_s is None:
            return
        self.outages.append(Outage(t_s, None, cause))
        del self.outages[: -self.OUTAGE_HISTORY]

    def outage_ended(self, t_s: float) -> None:
        if self.outages and self.outages[-1].end_s is None:
            self.outages[-1].end_s = t_s
            self.reconnects += 1

    def snapshot(self) -> dict[str, Any]:
        """Counters as plain msgpack-able values."""
        return {
            "commands_accepted": dict(self.commands_accepted),
            "commands_rejected": dict(self.commands_rejected),
            "commands_rejected_total": sum(self.commands_rejected.values()),
            "commands_rejected_by_key": dict(self.commands_rejected_by_key),
            "clamps": dict(self.clamps),
            "frames_rx": self.frames_rx,
            "frames_tx": self.frames_tx,
            "bad_frames": dict(self.bad_frames),
            "bad_frames_total": sum(self.bad_frames.values()),
            "crc_errors": self.bad_frames.get("crc", 0),
            "counter_errors": self.bad_frames.get("counter", 0),
            "frames_missed": self.frames_missed,
            "error_frames": self.error_frames,
            "bus_errors": dict(self.bus_errors),
            "bus_errors_total": sum(self.bus_errors.values()),
            "interlock_clamps": self.interlock_clamps,
            "commands_expired": dict(self.commands_expired),
            "tares": self.tares,
            "resets_refused": dict(self.resets_refused),
            "tare_refused": dict(self.tare_refused),
            "reconnects": self.reconnects,
            "cycles": self.cycles,
        }

    def outages_snapshot(self) -> list[dict[str, Any]]:
        return [{"start_s": o.start_s, "end_s": o.end_s, "cause": o.cause} for o in self.outages]
