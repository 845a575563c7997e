"""Scheduled rig faults (``simrig run --fault KIND@T``): what breaks on the simulated rig, and when.

Pure: :func:`parse_fault` turns a spec into a :class:`Fault`, :class:`FaultSchedule` answers,
for a rig time, what the node must do (:meth:`~FaultSchedule.clock_time`,
:meth:`~FaultSchedule.clock_speed`, :meth:`~FaultSchedule.silenced`,
:meth:`~FaultSchedule.overload`, :meth:`~FaultSchedule.events`). No clock, no bus: the node asks
at its own rig time (the physics' time, not the RIG_CLOCK it reports).

Spec: ``KIND@T`` (from rig second T to the end of the run) or ``KIND@T+D`` (for D rig seconds,
then the rig is healthy again). Kinds (``FAULT_KINDS``):

============================ ==========================================================================
``clock-freeze``             RIG_CLOCK keeps coming but its ``time`` stays at its value at T; after D it
                             counts on from that value (the clock lost D seconds)
``clock-back``               RIG_CLOCK ``time`` jumps back by ``CLOCK_JUMP_S`` at T and counts on from
                             there (after D it jumps forward again)
``clock-forward``            the same, forward by ``CLOCK_JUMP_S``
``clock-stop``               no RIG_CLOCK frames (the rig's I/O node stopped sending its clock)
``clock-speed0``             RIG_CLOCK ``speed`` = 0 (``time`` still counts)
``interlocks-silent``        no INTERLOCKS frames
``estop-press``              the rig's e-stop is pressed at T (released at T+D; the drives stay in
                             ESTOP until a reset)
``loadcell-overload``        LOADCELL ``overload`` = 1
``status-silent:AXIS``       no HOIST_STATUS / TOPDRIVE_STATUS / LOADCELL frames
                             (AXIS ``hoist`` / ``topdrive`` / ``loadcell``)
``drive-fault:AXIS``         the hoist / top drive latches fault bit ``drive_fault`` at T (state FAULT
                             until a reset; no ``+D``: a latched fault ends with a reset)
============================ ==========================================================================

Several faults may overlap; clock offsets and freezes add up.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum

from gateway.contract.errors import ConfigError

#: How far ``clock-back`` / ``clock-forward`` move RIG_CLOCK ``time``, s.
CLOCK_JUMP_S = 5.0
#: Rig times this close count as equal: the node's rig time is a sum of 20 ms steps (float).
TIME_EPS_S = 1e-6

#: Frame each silencing fault stops.
SILENCED_FRAME = {
    "clock-stop": "RIG_CLOCK",
    "interlocks-silent": "INTERLOCKS",
    "status-silent:hoist": "HOIST_STATUS",
    "status-silent:topdrive": "TOPDRIVE_STATUS",
    "status-silent:loadcell": "LOADCELL",
}
#: Every kind ``--fault`` accepts, as written on the command line.
FAULT_KINDS: tuple[str, ...] = (
    "clock-freeze", "clock-back", "clock-forward", "clock-stop", "clock-speed0", "interlocks-silent",
    "estop-press", "loadcell-overload", "status-silent:hoist", "status-silent:topdrive",
    "status-silent:loadcell", "drive-fault:hoist", "drive-fault:topdrive",
)
#: Kinds that latch in the rig and so take no duration.
LATCHED_KINDS = frozenset({"drive-fault:hoist", "drive-fault:topdrive"})

_SPEC = re.compile(r"^(?P<kind>[a-z0-9:-]+)@(?P<t>[^+]+)(?:\+(?P<d>.+))?$")


class FaultAction(StrEnum):
    """One-shot things the node does at a fault's start or end (:meth:`FaultSchedule.events`)."""

    PRESS_ESTOP = "press_estop"
    RELEASE_ESTOP = "release_estop"
    HOIST_DRIVE_FAULT = "hoist_drive_fault"
    TOPDRIVE_DRIVE_FAULT = "topdrive_drive_fault"


@dataclass(frozen=True, slots=True)
class Fault:
    """One scheduled fault: ``kind`` from rig time ``start_s`` for ``duration_s`` (None: to the end)."""

    kind: str
    start_s: float
    duration_s: float | None = None

    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s - TIME_EPS_S <= t_s < self.end_s - TIME_EPS_S

    def __str__(self) -> str:
        return f"{self.kind}@{self.start_s:g}" + ("" if self.duration_s is None else f"+{self.duration_s:g}")


def _seconds(text: str, what: str, spec: str, positive: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"--fault {spec!r}: {what} {text!r} is not a number of rig seconds") from None
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ConfigError(f"--fault {spec!r}: {what} must be a finite number {'> 0' if positive else '>= 0'}, "
                          f"got {text}")
    return value


def parse_fault(spec: str) -> Fault:
    """``KIND@T`` or ``KIND@T+D`` -> :class:`Fault`; a bad spec raises ConfigError naming the problem."""
    m = _SPEC.match(spec.strip())
    if m is None:
        raise ConfigError(f"--fault {spec!r}: expected KIND@T or KIND@T+D (T, D in rig seconds), "
                          f"KIND one of {', '.join(FAULT_KINDS)}")
    kind = m["kind"]
    if kind not in FAULT_KINDS:
        raise ConfigError(f"--fault {spec!r}: unknown kind {kind!r} (known: {', '.join(FAULT_KINDS)})")
    start = _seconds(m["t"], "T", spec, positive=False)
    duration = None if m["d"] is None else _seconds(m["d"], "duration D", spec, positive=True)
    if duration is not None and kind in LATCHED_KINDS:
        raise ConfigError(f"--fault {spec!r}: {kind} latches in the drive until a reset; it takes no +D")
    return Fault(kind, start, duration)


class FaultSchedule:
    """The faults of one run, asked by rig time."""

    def __init__(self, faults: Iterable[Fault] = ()) -> None:
        self.faults: tuple[Fault, ...] = tuple(sorted(faults, key=lambda f: f.start_s))
        self._silencing = [(f, SILENCED_FRAME[f.kind]) for f in self.faults if f.kind in SILENCED_FRAME]
        self._clock = [f for f in self.faults if f.kind in ("clock-freeze", "clock-back", "clock-forward")]

    @classmethod
    def parse(cls, specs: Sequence[str] | None) -> FaultSchedule:
        return cls(parse_fault(s) for s in specs or ())

    def __bool__(self) -> bool:
        return bool(self.faults)

    def clock_time(self, t_s: float) -> float:
        """RIG_CLOCK ``time`` to report at true rig time ``t_s`` (never below 0)."""
        value = t_s
        for f in self._clock:
            if t_s < f.start_s - TIME_EPS_S:
                continue
            if f.kind == "clock-freeze":
                value -= max(0.0, min(t_s, f.end_s) - f.start_s)  # the time lost while frozen
            elif f.active(t_s):
                value += CLOCK_JUMP_S if f.kind == "clock-forward" else -CLOCK_JUMP_S
        return max(0.0, value)

    def clock_speed(self, t_s: float, speed: float) -> float:
        """RIG_CLOCK ``speed`` to report."""
        return 0.0 if any(f.kind == "clock-speed0" and f.active(t_s) for f in self.faults) else speed

    def silenced(self, frame: str, t_s: float) -> bool:
        """Whether ``frame`` must not be sent at rig time ``t_s``."""
        return any(name == frame and f.active(t_s) for f, name in self._silencing)

    def overload(self, t_s: float) -> bool:
        """Whether LOADCELL ``overload`` is forced on."""
        return any(f.kind == "loadcell-overload" and f.active(t_s) for f in self.faults)

    def events(self, t0_s: float, t1_s: float) -> list[FaultAction]:
        """One-shot actions due in the step from ``t0_s`` to ``t1_s``: e-stop press/release, drive faults.

        A fault at T acts in the step that ends at or after T, so the frames stamped T show it,
        like the frames of every other kind.
        """
        out: list[FaultAction] = []
        t0_s, t1_s = t0_s + TIME_EPS_S, t1_s + TIME_EPS_S
        for f in self.faults:
            if f.kind == "estop-press":
                if t0_s < f.start_s <= t1_s:
                    out.append(FaultAction.PRESS_ESTOP)
                if t0_s < f.end_s <= t1_s:
                    out.append(FaultAction.RELEASE_ESTOP)
            elif f.kind in LATCHED_KINDS and t0_s < f.start_s <= t1_s:
                out.append(FaultAction.HOIST_DRIVE_FAULT if f.kind.endswith("hoist")
                           else FaultAction.TOPDRIVE_DRIVE_FAULT)
        return out

    def changes(self, t0_s: float, t1_s: float) -> list[str]:
        """Log lines for faults that begin or end in the step from ``t0_s`` to ``t1_s`` (as :meth:`events`)."""
        t0_s, t1_s = t0_s + TIME_EPS_S, t1_s + TIME_EPS_S
        lines = [f"fault {f} begins" for f in self.faults if t0_s < f.start_s <= t1_s]
        return lines + [f"fault {f} ends" for f in self.faults if t0_s < f.end_s <= t1_s]


def add_fault_argument(parser: argparse.ArgumentParser) -> None:
    """``--fault KIND@T[+D]`` (repeatable) on ``simrig run`` and ``simrig bench``; parse with
    :meth:`FaultSchedule.parse` (argparse only collects the strings, so a bad spec is one ``error:`` line)."""
    parser.add_argument("--fault", action="append", default=[], metavar="KIND@T",
                        help="break the rig at rig second T (repeatable; KIND@T+D: for D rig seconds). "
                             f"KIND: {', '.join(FAULT_KINDS)} (see docs/simrig.md)")
