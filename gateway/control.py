"""The gateway's control cycle: latest frames + accepted commands -> drive commands and ``meas``.

Pure and single-threaded: :class:`ControlCore` is fed decoded frames (:meth:`ingest`) and raw
command payloads (:meth:`on_command`) and, once per rig cycle, :meth:`cycle` runs the safety
supervisor and the autodriller and returns the HOIST_CMD / TOPDRIVE_CMD signals to send plus the
``meas`` sample. Rig time comes from RIG_CLOCK frames (unwrapped and judged by
:class:`~gateway.clockguard.RigClockGuard`); a rig without one calls :meth:`advance_time` with
bus timestamps. Every entry point takes the caller's monotonic time ``now_mono_s``: the
watchdog, the command TTL and the status timeouts hold in the gateway's own time too, so no
rig-clock behaviour can keep a command acting. No clock, no bus, no Zenoh in here.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from gateway.autodriller import Autodriller, LowPass
from gateway.clockguard import RigClockGuard
from gateway.commands import CommandGate, CommandKind, RejectReason, Verdict
from gateway.config import GatewayConfig
from gateway.contract.codec import DecodedFrame
from gateway.contract.payloads import EstopCommand, HoistCommand, HoistMode, Measurement, TopdriveCommand
from gateway.contract.reports import TareReply
from gateway.contract.states import (
    HOIST_STOP_FAULTS,
    TOPDRIVE_STOP_FAULTS,
    GatewayState,
    HoistFault,
    TopdriveFault,
)
from gateway.health import Health
from gateway.measurement import build_measurement
from gateway.rig_inputs import RigInputs
from gateway.safety import (
    HoistAction,
    SafetyDecision,
    SafetyInputs,
    SafetySupervisor,
    TopdriveAction,
)
from gateway.snapshot import CoreSnapshot
from gateway.tare import TareGuard, TareInputs

logger = logging.getLogger(__name__)

#: Fault bit 0 of both drive status frames: comm_timeout (DBC CM_ BO_ 512 / 528).
#: Status frames whose age the supervisor watches (status_timeout_s).
WATCHED_FRAMES = ("HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL")
#: Frames whose age the supervisor watches: the step's data plus INTERLOCKS (e-stop input, limit
#: switches), which must be as fresh as the drive status frames (status_timeout_s).
SUPERVISED_FRAMES = (*WATCHED_FRAMES, "INTERLOCKS")
CLOCK_FRAME = "RIG_CLOCK"
#: Frames whose age ``state/gateway`` reports (``frame_ages_s``).
REPORTED_AGES = (*WATCHED_FRAMES, CLOCK_FRAME, "INTERLOCKS")


@dataclass(frozen=True, slots=True)
class DriveCommands:
    """Signals of the two drive command frames (``None``: send nothing, the link is down)."""

    hoist: dict[str, float | int] | None
    topdrive: dict[str, float | int] | None
    pump: dict[str, float | int] | None = None  # only when due (DBC cycle 100 ms) or on a state change


CycleResult = tuple[DriveCommands, Measurement | None]


class ControlCore:
    """Everything the gateway decides, driven by frames, commands and rig cycles."""

    #: Largest dt a cycle integrates over, rig seconds (a gap in the clock is not a long step).
    MAX_DT_S = 0.1
    #: Rig time this far behind the core's means a new epoch (rig restarted, clock jumped back), s.
    CLOCK_JUMP_S = 1.0
    #: Rig seconds between two warnings about rejected commands of the same reason (others: DEBUG).
    REJECT_LOG_INTERVAL_S = 1.0
    #: PUMP_CMD goes out every this many cycles (its DBC cycle time is 100 ms).
    PUMP_EVERY_CYCLES = 5
    #: Minimum rig time between automatic resets of a comm_timeout-only drive fault, s.
    AUTO_RESET_INTERVAL_S = 0.5

    def __init__(self, cfg: GatewayConfig, health: Health | None = None) -> None:
        self.cfg = cfg
        self.health = health if health is not None else Health()
        self.gate = CommandGate(cfg.limits, cfg.timeouts)
        self.supervisor = SafetySupervisor(cfg)
        self.autodriller = Autodriller(cfg.autodriller, cfg.limits)
        self.wob_filter = LowPass(cfg.loadcell.wob_filter_tau_s)
        self.torque_filter = LowPass(cfg.loadcell.torque_filter_tau_s)
        self.tare_kg = cfg.loadcell.tare_kg
        self.tare_guard = TareGuard(cfg.loadcell)
        self.rig_time_s: float | None = None
        self.speed = 1.0
        self.clock_guard = RigClockGuard(cfg.rig_clock)
        self.mono_s = 0.0  # monotonic time of the event being handled (the caller's)
        self.rx_own_s: dict[str, float] = {}  # the gateway's own time of each frame's arrival
        self.hoist_cmd_own_s: float | None = None  # own time the hoist command was stamped at (or received)
        self.link_up = True
        self.signals: dict[str, dict[str, float]] = {}
        self._rig: RigInputs | None = None  # decoded lazily from ``signals`` (frames come at ~250/s)
        self.rx_time_s: dict[str, float] = {}
        self.hoist_cmd: HoistCommand | None = None
        self.hoist_cmd_time_s: float | None = None
        self.rpm_target = 0.0
        self.rpm_cmd_time_s: float | None = None  # stamp of the top-drive command behind rpm_target
        self.rpm_out = 0.0
        self.velocity_out_m_s = 0.0
        self.decision: SafetyDecision = self.supervisor.decide()
        self._reset_cycles = 0
        self._last_auto_reset_s = -float("inf")
        self.auto_resets = 0
        self.cycle_pending = False
        self._reject_logged_s: dict[str, float] = {}
        self._since_cycle: set[str] = set()
        self._last_cycle_s: float | None = None
        self.meas_seq = 0
        #: Stop conditions the drive profile reports (set by the bridge before each cycle).
        self.drive_conditions: tuple[str, ...] = ()

    # --- inputs -------------------------------------------------------------------------------
    def ingest(self, frame: DecodedFrame, now_mono_s: float) -> list[CycleResult]:
        """Store a decoded frame received at ``now_mono_s`` and run the cycles that are due (0, 1 or 2).

        A rig step is complete once its RIG_CLOCK and a fresh HOIST_STATUS, TOPDRIVE_STATUS and
        LOADCELL are in, whatever order the rig sends them in: the cycle runs on the last of
        them, so ``meas`` holds the data of one rig step. A new clock frame first flushes a cycle
        still pending from the step before (a status frame was lost). A RIG_CLOCK the guard does
        not trust (frozen) sets no rig time and paces no cycle: the caller's fallback timer does.
        """
        self.mono_s = now_mono_s
        results: list[CycleResult] = []
        if frame.name == CLOCK_FRAME:
            sig = frame.signals
            reading = self.clock_guard.on_frame(sig["time"], sig.get("speed", 1.0), now_mono_s,
                                                lockstep=self.lockstep_granted(sig))
            self.speed = reading.speed
            if self.cycle_pending:
                results.append(self.cycle(now_mono_s))
            if reading.trusted:
                if self.rig_time_s is not None and reading.time_s < self.rig_time_s - self.CLOCK_JUMP_S:
                    # The rig restarted or its clock jumped back (the guard raised rig_clock:jump): a
                    # new epoch. Less than that is our own extrapolation overshooting a late clock.
                    logger.warning("rig time went back %.3f -> %.3f s: new epoch", self.rig_time_s, reading.time_s)
                    self.forget_frames()
                    self.gate.new_epoch(None)
                    self._last_cycle_s = None
                self.rig_time_s = reading.time_s
                self.cycle_pending = True
        self.signals[frame.name] = frame.signals
        self._rig = None
        if self.rig_time_s is not None:
            self.rx_time_s[frame.name] = self.rig_time_s
        self.rx_own_s[frame.name] = self.clock_guard.own_s(now_mono_s)
        if frame.name in WATCHED_FRAMES:
            self._since_cycle.add(frame.name)
        if self.cycle_pending and self._since_cycle.issuperset(WATCHED_FRAMES):
            results.append(self.cycle(now_mono_s))
        return results

    def advance_time(self, now_s: float) -> None:
        """Set rig time from the bus (rigs without a RIG_CLOCK frame)."""
        self.rig_time_s = now_s

    def set_link(self, up: bool, now_mono_s: float) -> None:
        """CAN link up/down: a lost link is handled at once (LINK_LOST), not at the next cycle."""
        self.mono_s = now_mono_s
        self.link_up = up
        before = self.supervisor.state
        if up:
            self.forget_frames()
            self.clock_guard.reset()  # the rig may have restarted meanwhile: a new time line
            if before is GatewayState.LINK_LOST and self.rig_time_s is not None:
                self.decision = self.supervisor.step(self._inputs(self.rig_time_s))  # -> SAFE_STOP at once
                logger.warning("state %s -> %s (CAN link back)", before, self.decision.state)
            return
        self.decision = self.supervisor.step(self._inputs(self.rig_time_s or 0.0))
        if self.decision.state is not before:
            logger.warning("state %s -> %s (CAN link lost)", before, self.decision.state)
        self._stop_everything()

    def forget_frames(self) -> None:
        """After a link outage: nothing received before it counts as fresh."""
        self.signals.clear()
        self._rig = None
        self.rx_time_s.clear()
        self.rx_own_s.clear()
        self.tare_guard.forget()

    def on_command(self, kind: CommandKind, data: bytes, now_mono_s: float) -> Verdict:
        """Judge and apply one command received at ``now_mono_s``; rejected ones are counted, never acted on."""
        self.mono_s = now_mono_s
        now = self.rig_time_s
        guard = self.clock_guard
        ttl = self.cfg.timeouts.command_ttl_s
        verdict = self.gate.check(kind, data, now, lambda t: guard.own_age_s(t, now_mono_s, ttl))
        motion = kind in (CommandKind.HOIST, CommandKind.TOPDRIVE)
        if verdict.accepted and motion and not self.supervisor.accepts_motion:
            verdict = Verdict(kind, verdict.command, RejectReason.NOT_READY, f"gateway is {self.supervisor.state}")
        if not verdict.accepted:
            self.health.commands_rejected[str(verdict.reason)] += 1
            self.health.commands_rejected_by_key[str(kind)] += 1
            # A flood of bad commands must not flood the log: one warning per reason per rig second.
            t_log = now if now is not None else 0.0
            key = str(verdict.reason)
            if t_log - self._reject_logged_s.get(key, -float("inf")) >= self.REJECT_LOG_INTERVAL_S:
                self._reject_logged_s[key] = t_log
                logger.warning("rejected cmd/%s (%s): %s", kind, verdict.reason, verdict.message)
            else:
                logger.debug("rejected cmd/%s (%s): %s", kind, verdict.reason, verdict.message)
            return verdict
        self.health.commands_accepted[str(kind)] += 1
        for name in verdict.clamped:
            self.health.clamps[name] += 1
            logger.info("clamped cmd/%s field %s to the configured limit", kind, name)
        cmd = verdict.command
        t_now = now if now is not None else 0.0
        if isinstance(cmd, HoistCommand):
            self._expire_idle_topdrive(t_now)  # before IDLE -> ACTIVE: an aged setpoint is not applied
            if cmd.mode is HoistMode.WOB and (self.hoist_cmd is None or self.hoist_cmd.mode is not HoistMode.WOB):
                self.autodriller.reset(self.velocity_out_m_s)
            # The watchdog counts from the command's own stamp (never later than now): a late
            # command buys less time, so the stop still comes watchdog_s after the client sent it.
            self.hoist_cmd, self.hoist_cmd_time_s = cmd, min(cmd.t, t_now)
            # ... and in the gateway's own time from when it first saw rig time cmd.t (the client
            # cannot have sent it before): a frozen or stopped clock buys no time either.
            own_now, own_t = guard.own_s(now_mono_s), guard.own_at(cmd.t)
            self.hoist_cmd_own_s = own_now if own_t is None else min(own_t, own_now)
            self.supervisor.on_hoist_command(t_now)
        elif isinstance(cmd, TopdriveCommand):
            self.rpm_target, self.rpm_cmd_time_s = cmd.rpm, min(cmd.t, t_now)
        elif isinstance(cmd, EstopCommand):
            if cmd.active:
                self._stop_everything()
                self.supervisor.on_estop("zenoh", t_now)
        else:  # reset
            self._reset(t_now)
        self.decision = self.supervisor.decide()
        return verdict

    def _expire_idle_topdrive(self, now_s: float) -> None:
        """A top-drive setpoint stored in IDLE waits at most command_ttl_s for a hoist command.

        In IDLE the top drive is held at 0 and a cmd/topdrive is only stored; without this it
        would be applied whenever a hoist command came, however old.
        """
        t = self.rpm_cmd_time_s
        if self.supervisor.state is GatewayState.IDLE and t is not None and \
                now_s - t > self.cfg.timeouts.command_ttl_s:
            logger.info("stored cmd/topdrive (%.1f rpm, t=%.3f s) aged out in IDLE", self.rpm_target, t)
            self.rpm_target, self.rpm_cmd_time_s = 0.0, None
            self.health.commands_expired["topdrive"] += 1

    def _reset(self, now_s: float) -> None:
        """cmd/reset: only with a fresh INTERLOCKS frame whose e-stop input is released."""
        age = self.frame_age_s("INTERLOCKS")
        if age is None or age > self.cfg.timeouts.status_timeout_s:
            self.health.resets_refused["interlocks_unknown"] += 1
            logger.warning("cmd/reset ignored: no fresh INTERLOCKS frame, the e-stop input is unknown")
            return
        if self.rig.estop:
            self.health.resets_refused["estop_pressed"] += 1
            logger.warning("cmd/reset ignored: the e-stop interlock is still pressed")
            return
        self.supervisor.on_reset(now_s, estop_input=False)
        self._reset_cycles = 1

    def _stop_everything(self) -> None:
        self.hoist_cmd = None
        self.hoist_cmd_time_s = None
        self.hoist_cmd_own_s = None
        self.rpm_target = 0.0
        self.rpm_cmd_time_s = None
        self.gate.new_epoch(self.rig_time_s)

    def lockstep_granted(self, clock_signals: dict[str, float]) -> bool:
        """Whether this RIG_CLOCK's lock-step request is honoured (only if ``[lockstep] allowed``)."""
        return clock_signals.get("lockstep", 0) >= 0.5 and self.cfg.lockstep.allowed

    @property
    def rig(self) -> RigInputs:
        """The latest status signals, typed (the only decoding of DBC signal names)."""
        if self._rig is None:
            self._rig = RigInputs.from_signals(self.signals)
        return self._rig

    # --- the cycle -------------------------------------------------------------------------------
    def frame_age_s(self, name: str) -> float | None:
        t = self.rx_time_s.get(name)
        return None if t is None or self.rig_time_s is None else self.rig_time_s - t

    def own_age_s(self, rig_age_s: float | None, own_then_s: float | None, limit_s: float) -> float | None:
        """The larger of a rig-time age and the same age by the gateway's own clock, judged against
        the rig-time ``limit_s`` (rig seconds; see :meth:`RigClockGuard.own_age_rig_s`)."""
        if own_then_s is None:
            return rig_age_s
        guard = self.clock_guard
        own = guard.own_age_rig_s(guard.own_s(self.mono_s) - own_then_s, limit_s)
        return own if rig_age_s is None else max(rig_age_s, own)

    def _inputs(self, now_s: float) -> SafetyInputs:
        rig = self.rig
        cmd_age = None if self.hoist_cmd_time_s is None else now_s - self.hoist_cmd_time_s
        to = self.cfg.timeouts
        return SafetyInputs(
            now_s=now_s,
            link_up=self.link_up,
            hoist_cmd_age_s=None if cmd_age is None else
            self.own_age_s(cmd_age, self.hoist_cmd_own_s, to.watchdog_s - to.watchdog_margin_s),
            status_ages_s={name: self.own_age_s(self.frame_age_s(name), self.rx_own_s.get(name), to.status_timeout_s)
                           for name in SUPERVISED_FRAMES},
            clock_faults=tuple(self.clock_guard.faults(self.mono_s)),
            estop_input=rig.estop,
            hoist_fault=int(rig.hoist_fault),
            topdrive_fault=int(rig.topdrive_fault),
            hoist_state=rig.hoist_state,
            topdrive_state=rig.topdrive_state,
            wob_filt_kg=self.wob_filter.value or 0.0,
            block_pos_m=rig.block_pos_m if rig.block_pos_m is not None else 0.0,
            rpm=rig.rpm,
            upper_limit=rig.upper_limit,
            loadcell_overload=rig.loadcell_overload,
            drive_conditions=self.drive_conditions,
        )

    def cycle(self, now_mono_s: float) -> CycleResult:
        """One rig cycle at the current rig time: safety, autodriller, drive commands, ``meas``."""
        self.mono_s = now_mono_s
        self.cycle_pending = False
        self._since_cycle.clear()
        now = self.rig_time_s
        if now is None:
            return DriveCommands(None, None), None
        dt = 0.0 if self._last_cycle_s is None else min(self.MAX_DT_S, max(0.0, now - self._last_cycle_s))
        self._last_cycle_s = now
        self.health.cycles += 1
        hookload = self.rig.hookload_kg
        if hookload is not None:
            self.wob_filter.step(hookload - self.tare_kg, dt)
            self.tare_guard.on_sample(now, hookload)
        self.torque_filter.step(self.rig.torque_nm, dt)
        previous_state = self.supervisor.state
        self.decision = self.supervisor.step(self._inputs(now))
        if self.decision.state is not previous_state:
            logger.warning("state %s -> %s (%s)", previous_state, self.decision.state, ", ".join(self.decision.reasons))
            if self.decision.state in (GatewayState.SAFE_STOP, GatewayState.ESTOP, GatewayState.LINK_LOST):
                self._stop_everything()
        self._auto_reset(now)
        self._expire_idle_topdrive(now)
        commands = self.drive_commands(dt)
        pump_due = self.health.cycles % self.PUMP_EVERY_CYCLES == 0 or self.decision.state is not previous_state
        if commands.hoist is not None and pump_due:
            commands = DriveCommands(commands.hoist, commands.topdrive, self.pump_command())
        return commands, self.measurement(now)

    def _auto_reset(self, now_s: float) -> None:
        """Clear a drive fault that is only comm_timeout (our own silence, e.g. a link outage).

        Any other latched fault (stall, overload, drive fault) waits for an explicit cmd/reset.
        """
        if self.decision.state is GatewayState.ESTOP or now_s - self._last_auto_reset_s < self.AUTO_RESET_INTERVAL_S:
            return
        hoist, td = self.rig.hoist_fault, self.rig.topdrive_fault
        others = hoist & HOIST_STOP_FAULTS or td & TOPDRIVE_STOP_FAULTS
        if (HoistFault.COMM_TIMEOUT in hoist or TopdriveFault.COMM_TIMEOUT in td) and not others:
            logger.warning("drive comm_timeout latched (faults 0x%02X/0x%02X): sending a reset pulse",
                           int(hoist), int(td))
            self._reset_cycles = 1
            self._last_auto_reset_s = now_s
            self.auto_resets += 1

    def drive_commands(self, dt_s: float = 0.0) -> DriveCommands:
        """Drive command signals for the current decision; ``dt_s = 0`` for an immediate resend."""
        if not self.link_up:
            return DriveCommands(None, None)
        d = self.decision
        velocity = self._hoist_velocity(d.hoist, dt_s)
        self.velocity_out_m_s = velocity
        self._ramp_rpm(d.topdrive, dt_s)
        reset = 1 if self._reset_cycles > 0 else 0
        if dt_s > 0 and self._reset_cycles > 0:
            self._reset_cycles -= 1
        hoist = {"velocity_setpoint": velocity, "enable": int(d.hoist is not HoistAction.QUICK_STOP), "reset": reset}
        td = {"rpm_setpoint": self.rpm_out, "enable": int(d.topdrive is not TopdriveAction.QUICK_STOP), "reset": reset}
        return DriveCommands(hoist, td)

    def pump_command(self) -> dict[str, float | int]:
        """PUMP_CMD signals: circulate while drilling or stopping safely, off otherwise."""
        on = self.decision.state in (GatewayState.ACTIVE, GatewayState.SAFE_STOP) and self.cfg.pump.flow_lpm > 0
        return {"flow_setpoint": self.cfg.pump.flow_lpm if on else 0.0, "enable": int(on)}

    def _hoist_velocity(self, action: HoistAction, dt_s: float) -> float:
        lim = self.cfg.limits
        if action is HoistAction.LIFT:
            v = -self.cfg.safe_stop.liftoff_speed_m_s
        elif action is not HoistAction.FOLLOW or self.hoist_cmd is None:
            v = 0.0
        elif self.hoist_cmd.mode is HoistMode.VELOCITY:
            v = self.hoist_cmd.velocity_m_s or 0.0
        elif self.hoist_cmd.mode is HoistMode.WOB:
            if dt_s > 0:
                v = self.autodriller.step(self.hoist_cmd.wob_kg or 0.0, self.wob_filter.value or 0.0,
                                          self.torque_filter.value or 0.0, dt_s)
            else:
                v = self.autodriller.components.output_m_s
        else:
            v = 0.0
        v = min(lim.max_hoist_speed_m_s, max(-lim.max_hoist_speed_m_s, v))
        pos = self.rig.block_pos_m
        at_bottom = self.rig.lower_limit or (pos is not None and pos >= lim.travel_max_m)
        at_top = self.rig.upper_limit or (pos is not None and pos <= lim.travel_min_m)
        if (v > 0 and at_bottom) or (v < 0 and at_top):
            if dt_s > 0:
                self.health.interlock_clamps += 1
            v = 0.0
        # limits.max_wob_kg bounds the WOB in every hoist mode, not only WOB setpoints: never lower
        # further while the WOB is at the limit (the raw value too: the filtered one lags a fast
        # build-up, e.g. a velocity-mode approach onto a bit already on bottom).
        # Judged with the configured frame weight too (whichever tare shows more WOB): a tare can
        # move the zero by max_tare_drift_kg, the limit on the true WOB does not move with it.
        hookload = self.rig.hookload_kg
        lowest_tare_kg = min(self.tare_kg, self.cfg.loadcell.tare_kg)
        raw_wob_kg = hookload - lowest_tare_kg if hookload is not None else 0.0
        filt_wob_kg = (self.wob_filter.value or 0.0) + self.tare_kg - lowest_tare_kg
        if v > 0 and max(raw_wob_kg, filt_wob_kg) >= lim.max_wob_kg:
            if dt_s > 0:
                self.health.clamps["wob_limit"] += 1
            v = 0.0
        if v > 0:
            self.tare_guard.on_lowering(self.rig_time_s)
        return v

    def _ramp_rpm(self, action: TopdriveAction, dt_s: float) -> None:
        if action is TopdriveAction.QUICK_STOP:
            self.rpm_out = 0.0
            return
        if action is TopdriveAction.KEEP:
            return
        target = self.rpm_target if action is TopdriveAction.FOLLOW else 0.0
        rate = self.cfg.safe_stop.rpm_ramp_down_rpm_s if action is TopdriveAction.SPIN_DOWN \
            else self.cfg.limits.rpm_ramp_rpm_s
        step = rate * dt_s
        self.rpm_out += max(-step, min(step, target - self.rpm_out))

    # --- outputs ------------------------------------------------------------------------------
    @property
    def on_bottom(self) -> bool:
        return (self.wob_filter.value or 0.0) > self.cfg.loadcell.on_bottom_kg

    def snapshot(self) -> CoreSnapshot:
        """A frozen view of the core now (what ``meas`` and ``state/gateway`` are built from)."""
        d = self.decision
        age = None
        if self.hoist_cmd_time_s is not None and self.rig_time_s is not None:
            age = self.rig_time_s - self.hoist_cmd_time_s
        return CoreSnapshot(
            t_s=self.rig_time_s, meas_seq=self.meas_seq, inputs=self.rig,
            tare_kg=self.tare_kg, wob_filt_kg=self.wob_filter.value or 0.0,
            torque_filt_nm=self.torque_filter.value or 0.0, on_bottom=self.on_bottom, state=d.state,
            phase=d.phase, reasons=d.reasons, speed=self.speed, link_up=self.link_up, hoist_cmd=self.hoist_cmd,
            hoist_cmd_age_s=age, lockstep=self.rig.clock_lockstep and self.cfg.lockstep.allowed,
            rpm_target=self.rpm_target, rpm_out=self.rpm_out,
            velocity_out_m_s=self.velocity_out_m_s,
            frame_ages_s={name: self.frame_age_s(name) for name in REPORTED_AGES},
            autodriller=self.autodriller.components,
        )

    def measurement(self, now_s: float) -> Measurement:
        """The ``meas`` sample of this cycle (see :func:`gateway.measurement.build_measurement`)."""
        meas = build_measurement(self.snapshot(), now_s)
        self.meas_seq += 1
        return meas

    def tare(self) -> TareReply:
        """Re-zero the load cell if the bit hangs free and still (:mod:`gateway.tare`); the reply."""
        decision = self.tare_guard.decide(self._tare_inputs())
        reply = decision.reply
        if decision.new_tare_kg is None:
            self.health.tare_refused[reply.reason or ""] += 1
            logger.warning("tare refused (%s)", reply.error)
            return reply
        logger.warning("tare %.3f kg -> %.3f kg", self.tare_kg, decision.new_tare_kg)
        self.tare_kg = decision.new_tare_kg
        self.wob_filter.reset(decision.wob_filter_kg)
        self.health.tares += 1
        return reply

    def _tare_inputs(self) -> TareInputs:
        """What the tare guard judges: frame freshness, hook load, hoist motion, the command in force."""
        limit = self.cfg.timeouts.status_timeout_s
        load_age, hoist_age = self.frame_age_s("LOADCELL"), self.frame_age_s("HOIST_STATUS")
        filtered_wob = self.wob_filter.value
        cmd = self.hoist_cmd if self.supervisor.state is GatewayState.ACTIVE else None
        lowering = cmd is not None and (cmd.mode is HoistMode.WOB or
                                        (cmd.mode is HoistMode.VELOCITY and (cmd.velocity_m_s or 0.0) > 0.0))
        return TareInputs(
            now_s=self.rig_time_s if self.rig_time_s is not None else 0.0,
            loadcell_fresh=load_age is not None and load_age <= limit and self.rig.hookload_kg is not None,
            hoist_status_fresh=hoist_age is not None and hoist_age <= limit,
            overload=self.rig.loadcell_overload,
            filtered_hookload_kg=None if filtered_wob is None else filtered_wob + self.tare_kg,
            filtered_wob_kg=filtered_wob or 0.0,
            hoist_velocity_m_s=self.rig.hoist_vel_m_s,
            lowering_commanded=lowering,
            tare_kg=self.tare_kg,
        )
