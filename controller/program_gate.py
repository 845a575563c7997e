"""Acceptance of the operator's ``cmd/program`` commands: parse, then judge age and order.

Pure: :meth:`ProgramGate.check` takes the raw payload and the controller's rig time ``now_s``
(the newest ``meas.t``, None before the first one); no clock, no I/O. Rules (rig seconds):

* malformed (not msgpack, missing/wrong-typed field, unknown action, NaN/inf) -> ``malformed``
* ``start`` with no rig time yet -> ``no_clock`` (nothing can be judged fresh)
* ``t < now_s - ttl_s`` -> ``stale``; ``t > now_s + future_tolerance_s`` -> ``future``
* ``seq`` not greater than the last accepted ``seq`` -> ``out_of_order``, unless the last
  accepted command is older than ``ttl_s`` (a new operator stream: anything older is stale anyway).
* ``stop`` is never rejected for age or order: finishing (pull off, stop rotation) is the safe
  direction, as an active ``cmd/estop`` is at the gateway.

Every rejection is counted by reason; the loop publishes the counters in ``state/controller``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum

from gateway.contract.errors import PayloadError
from gateway.contract.payloads import ProgramAction, ProgramCommand

#: Default age limit of a ``cmd/program`` command, rig s (the operator CLI stamps the newest
#: ``meas.t`` and re-sends with a fresh one until the controller's state confirms).
PROGRAM_TTL_S = 5.0
#: Default limit of how far a command may be ahead of the controller's rig time, rig s.
PROGRAM_FUTURE_TOLERANCE_S = 1.0


class ProgramReject(StrEnum):
    """Why a ``cmd/program`` command was not acted on (counter names in ``state/controller``)."""

    MALFORMED = "malformed"
    NO_CLOCK = "no_clock"
    STALE = "stale"
    FUTURE = "future"
    OUT_OF_ORDER = "out_of_order"


@dataclass(frozen=True, slots=True)
class ProgramVerdict:
    """The outcome of :meth:`ProgramGate.check`."""

    command: ProgramCommand | None
    reason: ProgramReject | None = None
    message: str = ""

    @property
    def accepted(self) -> bool:
        return self.reason is None


@dataclass
class ProgramGate:
    """Sequence memory and counters of the ``cmd/program`` stream."""

    ttl_s: float = PROGRAM_TTL_S
    future_tolerance_s: float = PROGRAM_FUTURE_TOLERANCE_S
    accepted: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    #: The last rejection's message ("" if none yet), published for the operator.
    last_reject: str = ""
    _last_seq: int | None = None
    _last_accept_s: float | None = None

    def check(self, data: bytes | bytearray | memoryview, now_s: float | None) -> ProgramVerdict:
        """Parse and judge one ``cmd/program`` payload received at rig time ``now_s``."""
        try:
            cmd = ProgramCommand.from_payload(data)
        except PayloadError as e:
            return self._reject(None, ProgramReject.MALFORMED, str(e))
        if cmd.action is ProgramAction.STOP:
            return self._accept(cmd, now_s)
        if now_s is None:
            return self._reject(cmd, ProgramReject.NO_CLOCK, "no measurement (rig time) received yet")
        age_s = now_s - cmd.t
        if age_s > self.ttl_s:
            return self._reject(cmd, ProgramReject.STALE, f"t={cmd.t:.3f} s is {age_s:.3f} s old (ttl {self.ttl_s} s)")
        if -age_s > self.future_tolerance_s:
            return self._reject(cmd, ProgramReject.FUTURE,
                                f"t={cmd.t:.3f} s is {-age_s:.3f} s ahead of rig time {now_s:.3f} s")
        stream_alive = self._last_accept_s is not None and now_s - self._last_accept_s < self.ttl_s
        if self._last_seq is not None and cmd.seq <= self._last_seq and stream_alive:
            return self._reject(cmd, ProgramReject.OUT_OF_ORDER,
                                f"seq {cmd.seq} is not greater than the last accepted seq {self._last_seq}")
        return self._accept(cmd, now_s)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def _accept(self, cmd: ProgramCommand, now_s: float | None) -> ProgramVerdict:
        self.accepted += 1
        if cmd.action is ProgramAction.STOP and self._last_seq is not None:
            # A stop accepted out of order must not lower the bar for later starts.
            self._last_seq = max(self._last_seq, cmd.seq)
        else:
            self._last_seq = cmd.seq
        if now_s is not None:
            self._last_accept_s = now_s
        return ProgramVerdict(cmd)

    def _reject(self, cmd: ProgramCommand | None, reason: ProgramReject, message: str) -> ProgramVerdict:
        self.rejected[reason.value] += 1
        self.last_reject = f"{reason.value}: {message}"
        return ProgramVerdict(cmd, reason, message)
