"""Command acceptance: parse, then reject stale / future / out-of-order commands, clamp the rest.

Pure: :meth:`CommandGate.check` takes the raw payload and the rig time ``now_s``; no clock, no I/O.
Rules (rig seconds, see :class:`~gateway.config.Timeouts`):

* malformed (not msgpack, missing/wrong-typed field, unknown mode, NaN/inf) -> ``malformed``
* ``t < now_s - command_ttl_s`` -> ``stale``, also when the gateway's own clock says so (the caller
  passes ``own_age_s``: a frozen or stopped rig clock cannot keep a command fresh);
  ``t > now_s + future_tolerance_s`` -> ``future``
* ``seq`` not greater than the last accepted ``seq`` of the same key -> ``out_of_order``.
  A new stream (a publisher restarted, seq from 0) is accepted once the old stream is dead:
  no command accepted on that key for ``watchdog_s``, or the gateway went through a stop
  (:meth:`CommandGate.new_epoch`), whichever comes first.
* a command stamped before the last stop (``t <`` the rig time of :meth:`CommandGate.new_epoch`)
  -> ``stale``: after a stop, nothing sent before it is replayed, even within its TTL.
* ``cmd/estop`` with ``active = true`` is never rejected for age or order: stopping is always
  the safe direction. Releasing (``active = false``) follows the normal rules.

Accepted setpoints are clamped to :class:`~gateway.config.Limits` (WOB to [0, max], hoist
velocity to +-max speed, RPM to [0, max]: a drill string is never turned backwards) and each
clamp is reported so it can be counted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import StrEnum

from gateway.config import Limits, Timeouts
from gateway.contract.errors import PayloadError
from gateway.contract.payloads import EstopCommand, HoistCommand, HoistMode, ResetCommand, TopdriveCommand

Command = HoistCommand | TopdriveCommand | EstopCommand | ResetCommand


class CommandKind(StrEnum):
    """The four command keys (``cmd/<kind>``)."""

    HOIST = "hoist"
    TOPDRIVE = "topdrive"
    ESTOP = "estop"
    RESET = "reset"


class RejectReason(StrEnum):
    """Why a command was not acted on (counter names in ``state/gateway``)."""

    MALFORMED = "malformed"
    STALE = "stale"
    FUTURE = "future"
    OUT_OF_ORDER = "out_of_order"
    NO_CLOCK = "no_clock"  # no rig time yet: nothing can be judged fresh
    NOT_READY = "not_ready"  # the gateway is stopping / e-stopped / link lost


_PARSERS = {
    CommandKind.HOIST: HoistCommand.from_payload,
    CommandKind.TOPDRIVE: TopdriveCommand.from_payload,
    CommandKind.ESTOP: EstopCommand.from_payload,
    CommandKind.RESET: ResetCommand.from_payload,
}


@dataclass(frozen=True, slots=True)
class Verdict:
    """The outcome of :meth:`CommandGate.check`."""

    kind: CommandKind
    command: Command | None
    reason: RejectReason | None = None
    message: str = ""
    clamped: tuple[str, ...] = ()

    @property
    def accepted(self) -> bool:
        return self.reason is None


class CommandGate:
    """Per-key sequence memory plus the acceptance and clamping rules."""

    def __init__(self, limits: Limits, timeouts: Timeouts) -> None:
        self.limits = limits
        self.timeouts = timeouts
        self._last_seq: dict[CommandKind, int] = {}
        self._last_accept_s: dict[CommandKind, float] = {}
        self._epoch_s: float | None = None

    def new_epoch(self, now_s: float | None = None) -> None:
        """Forget all streams (the gateway stopped at rig time ``now_s``): the next command of each
        key starts a new stream, and nothing stamped before ``now_s`` is accepted any more.
        ``now_s = None`` (rig restarted: old stamps mean nothing) drops that floor."""
        self._last_seq.clear()
        self._last_accept_s.clear()
        self._epoch_s = now_s

    def check(self, kind: CommandKind, data: bytes | bytearray | memoryview, now_s: float | None,
              own_age_s: Callable[[float], float | None] | None = None) -> Verdict:
        """Parse and judge one command payload received at rig time ``now_s``.

        ``own_age_s(t)``: the age of rig time ``t`` by the gateway's own clock, rig seconds (None:
        no bound); the TTL holds in it too, so a rig clock that stops cannot keep a command fresh.
        """
        try:
            command = _PARSERS[kind](data)
        except PayloadError as e:
            return Verdict(kind, None, RejectReason.MALFORMED, str(e))
        safe_direction = isinstance(command, EstopCommand) and command.active
        if now_s is None:
            if safe_direction:
                return self._accept(kind, command, None, keep_max=True)
            return Verdict(kind, command, RejectReason.NO_CLOCK, "no rig time received yet")
        if not safe_direction:
            age_s = now_s - command.t
            own = own_age_s(command.t) if own_age_s is not None else None
            if own is not None and own > self.timeouts.command_ttl_s and own > age_s:
                return Verdict(kind, command, RejectReason.STALE,
                               f"t={command.t:.3f} s is {own:.3f} s old by the gateway's own clock "
                               f"(ttl {self.timeouts.command_ttl_s} s; rig clock says {age_s:.3f} s)")
            if age_s > self.timeouts.command_ttl_s:
                return Verdict(kind, command, RejectReason.STALE,
                               f"t={command.t:.3f} s is {age_s:.3f} s old (ttl {self.timeouts.command_ttl_s} s)")
            if -age_s > self.timeouts.future_tolerance_s:
                return Verdict(kind, command, RejectReason.FUTURE,
                               f"t={command.t:.3f} s is {-age_s:.3f} s ahead of rig time {now_s:.3f} s")
            if self._epoch_s is not None and command.t < self._epoch_s:
                return Verdict(kind, command, RejectReason.STALE,
                               f"t={command.t:.3f} s was sent before the stop at {self._epoch_s:.3f} s")
            last = self._last_seq.get(kind)
            stream_alive = now_s - self._last_accept_s.get(kind, -float("inf")) < self.timeouts.watchdog_s
            if last is not None and command.seq <= last and stream_alive:
                return Verdict(kind, command, RejectReason.OUT_OF_ORDER,
                               f"seq {command.seq} is not greater than the last accepted seq {last}")
        return self._accept(kind, command, now_s, keep_max=safe_direction)

    def _accept(self, kind: CommandKind, command: Command, now_s: float | None, keep_max: bool) -> Verdict:
        if now_s is not None:
            # An e-stop accepted out of order must not lower the bar for later releases.
            last = self._last_seq.get(kind, -1)
            self._last_seq[kind] = max(command.seq, last) if keep_max else command.seq
            self._last_accept_s[kind] = now_s
        command, clamped = self._clamp(command)
        return Verdict(kind, command, None, "", clamped)

    def _clamp(self, command: Command) -> tuple[Command, tuple[str, ...]]:
        lim = self.limits
        if isinstance(command, HoistCommand):
            if command.mode is HoistMode.WOB and command.wob_kg is not None:
                wob = min(lim.max_wob_kg, max(0.0, command.wob_kg))
                if wob != command.wob_kg:
                    return replace(command, wob_kg=wob), ("wob_kg",)
            if command.mode is HoistMode.VELOCITY and command.velocity_m_s is not None:
                vmax = lim.max_hoist_speed_m_s
                vel = min(vmax, max(-vmax, command.velocity_m_s))
                if vel != command.velocity_m_s:
                    return replace(command, velocity_m_s=vel), ("velocity_m_s",)
        elif isinstance(command, TopdriveCommand):
            rpm = min(lim.max_rpm, max(0.0, command.rpm))
            if rpm != command.rpm:
                return replace(command, rpm=rpm), ("rpm",)
        return command, ()
