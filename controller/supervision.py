"""The controller's supervision of the gateway: a pure state machine over timestamps.

Inputs (from the loop, each with the loop's monotonic time ``now_s`` where it matters): the
gateway's liveliness token appearing or going, every ``state/gateway`` judged healthy or not
(:func:`controller.state_contract.gateway_health`), every measurement the program used, and a
periodic :meth:`GatewaySupervisor.tick`. Outputs: a :class:`Verdict` telling the loop what to do
with the program -- nothing, ``HALT`` (stop commanding, with the reason), ``START`` (leave
WAIT_GATEWAY: tare and tag) or ``RESUME`` (after a halt: a fresh seeker, then re-tag).

Rules:

* The gateway is **lost** when its token goes, it reports an unhealthy state (SAFE_STOP, ESTOP,
  LINK_LOST, an e-stop), its state is older than ``state_timeout_s``, or -- while the program
  commands -- no measurement came for ``meas_timeout_s``. A loss halts a commanding program
  (any phase but WAIT_START, WAIT_GATEWAY, HALTED and DONE) and is remembered.
* The gateway is **ready** when its token is present, its last state was healthy and fresh, and a
  measurement came within ``meas_timeout_s``. Ready in WAIT_GATEWAY -> ``START``. Ready in HALTED
  after a loss and with no stop requested -> ``RESUME``, at most ``max_resumes`` times; then the
  controller stays halted (:meth:`GatewaySupervisor.gave_up`).

The timeouts are wall time, not rig time: they detect a dead link or a hung gateway, which a
stopped rig clock must not hide. No clock is read here; tests step ``now_s`` by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from controller.program_types import SILENT_PHASES, Phase

#: Reasons of the losses this module detects itself (the others are the gateway's own).
TOKEN_GONE = "gateway liveliness token gone"
STATE_STALE = "state/gateway stale"
NO_MEASUREMENTS = "no measurements"


class Action(Enum):
    """What the loop should do to the program."""

    NONE = "none"
    HALT = "halt"  # program.halt(reason)
    START = "start"  # program.gateway_ready() from WAIT_GATEWAY
    RESUME = "resume"  # program.restart_seeker(); program.gateway_ready() from HALTED


@dataclass(frozen=True, slots=True)
class Verdict:
    action: Action
    reason: str = ""


NOTHING = Verdict(Action.NONE)


def commanding(phase: Phase) -> bool:
    """Phases in which the program sends commands (and so must be halted on a loss)."""
    return phase not in SILENT_PHASES and phase is not Phase.DONE


class GatewaySupervisor:
    """Gateway lost/ready, resume counting and the state/measurement timeouts (see module doc)."""

    def __init__(self, state_timeout_s: float = 2.0, meas_timeout_s: float = 2.0, max_resumes: int = 5) -> None:
        self.state_timeout_s = state_timeout_s
        self.meas_timeout_s = meas_timeout_s
        self.max_resumes = max_resumes
        self.alive = False
        self.healthy = False
        self.reason = "waiting for gateway"
        self.resumes = 0
        self._state_s: float | None = None
        self._meas_s: float | None = None
        #: A loss happened since the program last (re)started: a halt may be resumed.
        self._lost_since_start = True

    # --- events ---------------------------------------------------------------------------------
    def token(self, present: bool, phase: Phase) -> Verdict:
        """The gateway's liveliness token appeared (``present``) or went."""
        self.alive = present
        return NOTHING if present else self._lost(TOKEN_GONE, phase)

    def gateway_state(self, healthy: bool, reason: str, now_s: float, phase: Phase) -> Verdict:
        """A ``state/gateway`` sample, already judged (``reason`` says why it is not healthy)."""
        self._state_s = now_s
        self.healthy, self.reason = healthy, reason
        return NOTHING if healthy else self._lost(reason, phase)

    def measurement(self, now_s: float) -> None:
        """The program used a measurement."""
        self._meas_s = now_s

    def tick(self, now_s: float, phase: Phase, stopping: bool) -> Verdict:
        """Timeouts, then readiness; ``stopping``: a stop was requested (never resume then)."""
        if self.healthy and (self._state_s is None or now_s - self._state_s > self.state_timeout_s):
            self.healthy = False
            verdict = self._lost(STATE_STALE, phase)
            if verdict.action is Action.HALT:
                return verdict
        if commanding(phase) and not self._meas_fresh(now_s):
            return self._lost(NO_MEASUREMENTS, phase)
        if not (self.alive and self.healthy and self._meas_fresh(now_s)):
            return NOTHING
        if phase is Phase.WAIT_GATEWAY:
            self._lost_since_start = False
            return Verdict(Action.START)
        if phase is Phase.HALTED and self._lost_since_start and not stopping and self.resumes < self.max_resumes:
            self.resumes += 1
            self._lost_since_start = False
            return Verdict(Action.RESUME, f"gateway healthy again (resume {self.resumes})")
        return NOTHING

    def gave_up(self, phase: Phase) -> bool:
        """Halted with every resume used: the controller will not command again."""
        return phase is Phase.HALTED and self.resumes >= self.max_resumes

    # --- helpers --------------------------------------------------------------------------------
    def _meas_fresh(self, now_s: float) -> bool:
        return self._meas_s is not None and now_s - self._meas_s <= self.meas_timeout_s

    def _lost(self, reason: str, phase: Phase) -> Verdict:
        self._lost_since_start = True
        return Verdict(Action.HALT, reason) if commanding(phase) else NOTHING
