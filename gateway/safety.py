"""The gateway's safety state machine: watchdog, status timeouts, safe stop with lift-off, e-stop latch.

Pure: :meth:`SafetySupervisor.step` takes one :class:`SafetyInputs` snapshot (rig time, ages,
measurements) per rig cycle and returns a :class:`SafetyDecision` telling the control cycle
what each axis may do. No clock, no I/O.

States (:class:`GatewayState`) and transitions::

    IDLE      --accepted hoist command-->                 ACTIVE
    ACTIVE    --no hoist command for watchdog_s - margin--> SAFE_STOP (reason "watchdog")
    IDLE/ACTIVE --status frame older than status_timeout_s / drive fault--> SAFE_STOP
    any       --CAN link lost-->                          LINK_LOST  (nothing can be sent)
    LINK_LOST --link back-->                              SAFE_STOP  (reason "link_lost")
    SAFE_STOP --sequence done and no condition left-->    IDLE
    any       --cmd/estop active or interlock estop-->    ESTOP      (latched)
    ESTOP     --cmd/reset with the interlock released-->  IDLE

Safe stop sequence (:class:`SafeStopPhase`): HALT (hoist quick stop for ``halt_s``), LIFT_OFF
if the bit is on bottom (hoist up at ``liftoff_speed_m_s`` until the filtered WOB is below
``wob_threshold_kg``, then ``clearance_m`` further; stops at the upper travel limit or after
``max_liftoff_s``), SPIN_DOWN
(top drive ramps to 0), DONE. Without fresh load-cell/hoist data, or while a ``rig_clock:*`` fault
is raised, it holds rather than lifts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from gateway.config import GatewayConfig
from gateway.contract.states import (
    HOIST_STOP_FAULTS,
    TOPDRIVE_STOP_FAULTS,
    DriveState,
    GatewayState,
    SafeStopPhase,
)


class HoistAction(StrEnum):
    FOLLOW = "follow"  # the commanded mode drives the hoist
    HOLD = "hold"  # velocity 0, drive enabled
    LIFT = "lift"  # slow lift-off (negative velocity)
    QUICK_STOP = "quick_stop"  # enable = 0


class TopdriveAction(StrEnum):
    FOLLOW = "follow"  # ramp to the commanded rpm
    KEEP = "keep"  # keep the current rpm target (rotate while lifting off)
    HOLD_ZERO = "hold_zero"  # ramp to / stay at 0 at the normal ramp rate
    SPIN_DOWN = "spin_down"  # ramp to 0 at the safe-stop ramp rate
    QUICK_STOP = "quick_stop"


#: Conditions under which the safe stop spins the top drive down at once instead of keeping it turning.
TOPDRIVE_CONDITIONS = ("status_timeout:TOPDRIVE", "topdrive_fault", "status_timeout:INTERLOCKS", "heartbeat:topdrive",
                       "emcy:topdrive", "boot:topdrive")


@dataclass(slots=True)
class SafetyInputs:
    """What the supervisor sees each cycle (ages in rig seconds, None = never received)."""

    now_s: float
    link_up: bool = True
    hoist_cmd_age_s: float | None = None
    status_ages_s: dict[str, float | None] = field(default_factory=dict)
    estop_input: bool = False
    hoist_fault: int = 0
    topdrive_fault: int = 0
    hoist_state: int = 1
    topdrive_state: int = 1
    wob_filt_kg: float = 0.0
    block_pos_m: float = 0.0
    rpm: float = 0.0
    upper_limit: bool = False
    loadcell_overload: bool = False  # LOADCELL overload bit: the hook load is beyond the cell's range
    drive_conditions: tuple[str, ...] = ()  # from the drive profile: heartbeat:<axis>, emcy:<axis>:0x..., boot:<axis>
    #: Rig-clock faults (``rig_clock:*``, gateway/clockguard.py): stop, and never lift on a clock not trusted.
    clock_faults: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class SafetyDecision:
    state: GatewayState
    phase: SafeStopPhase
    reasons: tuple[str, ...]
    hoist: HoistAction
    topdrive: TopdriveAction


class SafetySupervisor:
    """Holds the state; :meth:`step` once per cycle, the ``on_*`` methods on events."""

    def __init__(self, cfg: GatewayConfig) -> None:
        self.cfg = cfg
        self.state = GatewayState.IDLE
        self.phase = SafeStopPhase.NONE
        self.stop_reasons: list[str] = []
        self.conditions: list[str] = []
        self._estop_sources: set[str] = set()
        self._phase_start_s = 0.0
        self._below_threshold_pos_m: float | None = None
        self._entered_s = 0.0
        self.transitions = 0

    # --- events -----------------------------------------------------------------------------
    @property
    def accepts_motion(self) -> bool:
        """Whether a hoist/top-drive command may be acted on now."""
        return self.state in (GatewayState.IDLE, GatewayState.ACTIVE)

    def on_hoist_command(self, now_s: float) -> bool:
        """An accepted hoist command: IDLE -> ACTIVE. Returns whether it may be acted on."""
        if self.state is GatewayState.IDLE:
            self._enter(GatewayState.ACTIVE, now_s, [])
        return self.state is GatewayState.ACTIVE

    def on_estop(self, source: str, now_s: float) -> None:
        """Latch the e-stop (``source`` e.g. "zenoh" or "interlock")."""
        self._estop_sources.add(source)
        if self.state is not GatewayState.ESTOP:
            self._enter(GatewayState.ESTOP, now_s, [f"estop:{source}"])
        else:
            self.stop_reasons = sorted(set(self.stop_reasons) | {f"estop:{source}"})

    def on_reset(self, now_s: float, estop_input: bool) -> bool:
        """Explicit reset: clears a latched e-stop if the interlock is released. Returns success."""
        if self.state is not GatewayState.ESTOP:
            return True
        if estop_input:
            return False
        self._estop_sources.clear()
        self._enter(GatewayState.IDLE, now_s, [])
        return True

    def _enter(self, state: GatewayState, now_s: float, reasons: list[str]) -> None:
        self.state = state
        self.stop_reasons = reasons
        self._entered_s = now_s
        self.transitions += 1
        if state is GatewayState.SAFE_STOP:
            self._set_phase(SafeStopPhase.HALT, now_s)
        else:
            self._set_phase(SafeStopPhase.NONE, now_s)

    def _set_phase(self, phase: SafeStopPhase, now_s: float) -> None:
        self.phase = phase
        self._phase_start_s = now_s
        self._below_threshold_pos_m = None

    # --- per cycle ------------------------------------------------------------------------
    def _conditions(self, inp: SafetyInputs) -> list[str]:
        """Persistent conditions that forbid motion right now."""
        cond = []
        limit = self.cfg.timeouts.status_timeout_s
        for name, age in sorted(inp.status_ages_s.items()):
            if age is None or age > limit:
                cond.append(f"status_timeout:{name}")
        if inp.hoist_fault & HOIST_STOP_FAULTS or inp.hoist_state == DriveState.FAULT:
            cond.append(f"hoist_fault:0x{inp.hoist_fault:02X}")
        if inp.topdrive_fault & TOPDRIVE_STOP_FAULTS or inp.topdrive_state == DriveState.FAULT:
            cond.append(f"topdrive_fault:0x{inp.topdrive_fault:02X}")
        if inp.loadcell_overload:
            cond.append("loadcell:overload")
        cond.extend(inp.drive_conditions)
        cond.extend(inp.clock_faults)
        return cond

    def step(self, inp: SafetyInputs) -> SafetyDecision:
        """Advance the state machine by one cycle and decide what the axes may do."""
        now = inp.now_s
        if inp.estop_input and "interlock" not in self._estop_sources:
            self.on_estop("interlock", now)
        if not inp.link_up:
            if self.state not in (GatewayState.LINK_LOST, GatewayState.ESTOP):
                self._enter(GatewayState.LINK_LOST, now, ["link_lost"])
            self.conditions = ["link_lost"]
            return self.decide()
        if self.state is GatewayState.LINK_LOST:
            self._enter(GatewayState.SAFE_STOP, now, ["link_lost"])
        self.conditions = self._conditions(inp)
        if self.state in (GatewayState.IDLE, GatewayState.ACTIVE) and self.conditions:
            self._enter(GatewayState.SAFE_STOP, now, list(self.conditions))
        elif self.state is GatewayState.ACTIVE:
            age = inp.hoist_cmd_age_s
            to = self.cfg.timeouts
            # Trip early by the margin so the hoist has actually stopped when watchdog_s is up.
            if age is None or age > to.watchdog_s - to.watchdog_margin_s:
                self._enter(GatewayState.SAFE_STOP, now, ["watchdog"])
        if self.state is GatewayState.SAFE_STOP:
            self._advance_safe_stop(inp)
        return self.decide()

    def _advance_safe_stop(self, inp: SafetyInputs) -> None:
        ss = self.cfg.safe_stop
        now = inp.now_s
        ages = inp.status_ages_s
        fresh_limit = self.cfg.timeouts.status_timeout_s

        def fresh(name: str) -> bool:
            age = ages.get(name)
            return age is not None and age <= fresh_limit

        # Never lift with the e-stop input and the limit switches unknown (INTERLOCKS silent), nor on
        # a clock that is not trusted (the lift's timing is what the clock is wrong about).
        interlocks_ok = "INTERLOCKS" not in ages or fresh("INTERLOCKS")
        data_ok = fresh("LOADCELL") and fresh("HOIST_STATUS") and interlocks_ok and not inp.clock_faults
        if self.phase is SafeStopPhase.HALT and now - self._phase_start_s >= ss.halt_s and data_ok:
            # Lift only a bit that is on bottom: an idle rig hanging off bottom does not move.
            on_bottom = inp.wob_filt_kg >= ss.wob_threshold_kg
            self._set_phase(SafeStopPhase.LIFT_OFF if on_bottom else SafeStopPhase.SPIN_DOWN, now)
        elif self.phase is SafeStopPhase.HALT and (not fresh("HOIST_STATUS") or inp.clock_faults) \
                and now - self._phase_start_s >= ss.halt_s:
            self._set_phase(SafeStopPhase.SPIN_DOWN, now)  # hoist silent or clock untrusted: hold, do not lift
        elif self.phase is SafeStopPhase.LIFT_OFF:
            if not data_ok:
                self._set_phase(SafeStopPhase.HALT, now)  # never lift blind
            elif inp.upper_limit or inp.block_pos_m <= self.cfg.limits.travel_min_m:
                self._set_phase(SafeStopPhase.SPIN_DOWN, now)
            elif now - self._phase_start_s > ss.max_liftoff_s:
                self.stop_reasons = [*self.stop_reasons, "liftoff_timeout"]
                self._set_phase(SafeStopPhase.SPIN_DOWN, now)
            elif inp.wob_filt_kg < ss.wob_threshold_kg:
                if self._below_threshold_pos_m is None:
                    self._below_threshold_pos_m = inp.block_pos_m
                elif self._below_threshold_pos_m - inp.block_pos_m >= ss.clearance_m:
                    self._set_phase(SafeStopPhase.SPIN_DOWN, now)
            else:
                self._below_threshold_pos_m = None  # WOB came back: clearance counts from the last touch
        if self.phase is SafeStopPhase.SPIN_DOWN and fresh("TOPDRIVE_STATUS") and abs(inp.rpm) < ss.stopped_rpm:
            self._set_phase(SafeStopPhase.DONE, now)
        if self.phase is SafeStopPhase.DONE and not self.conditions:
            self._enter(GatewayState.IDLE, now, [])

    def decide(self) -> SafetyDecision:
        st = self.state
        if st is GatewayState.ACTIVE:
            hoist, td = HoistAction.FOLLOW, TopdriveAction.FOLLOW
        elif st is GatewayState.IDLE:
            hoist, td = HoistAction.HOLD, TopdriveAction.HOLD_ZERO
        elif st is GatewayState.SAFE_STOP:
            # HALT is a quick stop: the drive stops within one step instead of ramping its velocity loop.
            hoist = {SafeStopPhase.LIFT_OFF: HoistAction.LIFT, SafeStopPhase.HALT: HoistAction.QUICK_STOP}.get(
                self.phase, HoistAction.HOLD)
            td = (TopdriveAction.SPIN_DOWN if self.phase in (SafeStopPhase.SPIN_DOWN, SafeStopPhase.DONE)
                  or any(c.startswith(TOPDRIVE_CONDITIONS) for c in self.conditions)
                  else TopdriveAction.KEEP)
        else:  # ESTOP, LINK_LOST (nothing reaches the bus, the drives time out on their own)
            hoist, td = HoistAction.QUICK_STOP, TopdriveAction.QUICK_STOP
        reasons = tuple(dict.fromkeys([*self.stop_reasons, *self.conditions]))
        return SafetyDecision(st, self.phase, reasons, hoist, td)
