"""The drilling program: an explicit, pure state machine from tagging bottom to pulling off.

Sequence (Article 2 §5.2, "autonomous mode")::

    WAIT_START --(operator: cmd/program start, or --start)--> WAIT_GATEWAY
    WAIT_GATEWAY -> TARE -> TAG_BOTTOM -> RAMP_RPM -> RAMP_WOB -> EXCITE -> OPTIMIZE
                 -> PULL_OFF -> STOP_ROTATION -> DONE
    any drilling phase --(gateway lost / e-stop / stall)--> HALTED --(gateway healthy)--> TARE
    any phase --(stop: cmd/program stop, SIGTERM)--> PULL_OFF / STOP_ROTATION / DONE

* WAIT_START: silent (no command, no tare) until :meth:`DrillingProgram.start`; a process
  restart always begins here (IEC 60204-1 §7.5: no unexpected start).
* TARE: off bottom first (lift if the bit is on bottom), stand still, then ask the loop to
  query the gateway's ``tare`` queryable (:attr:`Commands.tare`); wait for
  :meth:`DrillingProgram.on_tare_result`.
* TAG_BOTTOM: lower slowly in velocity mode until the (tared) WOB rises above the tag WOB.
* RAMP_RPM: hold a light WOB on bottom and ramp RPM to the seeker's RPM0.
* RAMP_WOB: ramp the WOB setpoint linearly to WOB0, then drill a few seconds at constant WOB.
* EXCITE: one excitation period without adaptation (the seeker only observes).
* OPTIMIZE: the seeker's setpoints go to the autodriller until target depth or a stop request.
* PULL_OFF / STOP_ROTATION: lift off bottom with rotation on, then stop rotation.

Pure: no clock, no I/O. Time is ``meas.t`` (rig time) and the ``dt_s`` passed in. ROP comes
from the Kalman filter on ``block_pos_m``, so a simulated founder layer is seen as it would be
on the rig: through the block's motion.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TypeVar

from controller.estimators import RopKalmanFilter
from controller.founder_layer import founder_layer_m_h
from controller.objectives import bit_area_mm2, mse_mpa
from controller.phase_state import PhaseState, PullOffState, StopRotationState, TagState, TareState, fresh_state
from controller.program_types import (
    DRILLING_PHASES,
    SILENT,
    SILENT_PHASES,
    Commands,
    Phase,
    ProgramConfig,
    ProgramStatus,
    Seeker,
    SeekerFactory,
)
from controller.sample import Sample, Setpoint
from gateway.contract.payloads import HoistMode, Measurement

__all__ = [
    "DRILLING_PHASES", "SILENT", "SILENT_PHASES", "Commands", "DrillingProgram", "Phase", "ProgramConfig",
    "ProgramStatus", "Seeker", "SeekerFactory",
]

logger = logging.getLogger(__name__)

_S = TypeVar("_S", TareState, TagState, PullOffState, StopRotationState)


class DrillingProgram:
    """``step(meas, dt_s) -> Commands``; see the module docstring for the sequence.

    ``seeker_factory(wob0_kg, rpm0)`` builds a fresh seeker each time drilling (re)starts, so
    that a resume after a halt continues from the last WOB0/RPM0 with a clean history.
    """

    def __init__(self, config: ProgramConfig, seeker_factory: SeekerFactory, wob0_kg: float, rpm0: float) -> None:
        self.config = config
        self._factory = seeker_factory
        self._rop = RopKalmanFilter(config.rop_process_noise_m_s2, config.rop_position_noise_m)
        self._bit_area_mm2 = bit_area_mm2(config.bit_diameter_in)
        self._wob0_kg = wob0_kg
        self._rpm0 = rpm0
        self.seeker: Seeker = seeker_factory(wob0_kg, rpm0)
        self.status = ProgramStatus(wob0_kg=wob0_kg, rpm0=rpm0)
        self._phase_t0 = 0.0
        self._t = 0.0
        self._stop_requested = False
        self._tared_once = False
        #: What the current phase remembers (a fresh object per visit, controller.phase_state).
        self._state: PhaseState = fresh_state(self.status.phase)
        # Shared by the phases after tagging: where depth counts from (the first tag) and the
        # filtered WOB off bottom (the level tagging and pull-off judge "loaded" against).
        self._depth_datum_m: float | None = None
        self._wob_baseline_kg = 0.0
        # Setpoints ramped across phases.
        self._rpm_cmd = 0.0
        self._wob_cmd = 0.0
        self._rop_m_h = 0.0

    # --- events from the loop ----------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self.status.phase

    def start(self) -> bool:
        """The operator's start: leave WAIT_START (True), or ignore it in any other phase (False)."""
        if self.phase is not Phase.WAIT_START:
            return False
        self._enter(Phase.WAIT_GATEWAY, "started: waiting for gateway")
        return True

    def gateway_ready(self) -> None:
        """The gateway is alive and healthy: leave WAIT_GATEWAY/HALTED by (re-)taring and tagging."""
        if self.phase in (Phase.WAIT_GATEWAY, Phase.HALTED):
            if self._stop_requested:
                self._enter(Phase.DONE, "stop requested")
                return
            self._start_sequence()

    def halt(self, reason: str) -> None:
        """Stop commanding at once (gateway gone, safe stop, e-stop); resume only by re-tagging."""
        if self.phase in (Phase.HALTED, Phase.DONE, Phase.WAIT_START):
            return
        if self.phase is Phase.WAIT_GATEWAY:
            self.status.reason = reason
            return
        logger.warning("program halted in %s: %s", self.phase.name, reason)
        self.status.halts += 1
        self._enter(Phase.HALTED, reason)

    def request_stop(self) -> None:
        """Finish: pull off bottom and stop rotation if drilling, otherwise go straight to DONE."""
        self._stop_requested = True
        if self.phase in DRILLING_PHASES:
            self._enter(Phase.PULL_OFF, "stop requested")
        elif self.phase in (Phase.TARE, Phase.TAG_BOTTOM):
            self._enter(Phase.STOP_ROTATION, "stop requested")
        elif self.phase in SILENT_PHASES:
            self._enter(Phase.DONE, "stop requested")

    def on_tare_result(self, ok: bool, detail: str = "") -> None:
        """Reply of the tare query the program asked for."""
        tare = self._state
        if self.phase is not Phase.TARE or not isinstance(tare, TareState) or not tare.pending:
            return
        tare.pending = False
        if ok:
            tare.done = self._tared_once = True
            logger.info("tare done %s", detail)
        else:
            logger.warning("tare refused (attempt %d): %s", tare.tries, detail)
            tare.still_since_s = None
            if tare.tries >= self.config.tare_attempts:
                self.halt(f"tare failed: {detail}")

    # --- the step -------------------------------------------------------------------------------
    def step(self, meas: Measurement, dt_s: float) -> Commands:
        """Advance by one measurement; ``dt_s`` is the rig time since the previous one."""
        self._t = meas.t
        st = self.status
        st.t, st.wob_kg, st.rpm, st.torque_nm = meas.t, meas.wob_filt_kg, meas.rpm, meas.torque_nm
        # The filter's height axis points up (h falls while drilling); block_pos_m grows downward.
        self._rop_m_h = self._rop.update(-meas.block_pos_m, dt_s) if dt_s > 0.0 else self._rop_m_h
        self.status.rop_m_h = self._rop_m_h
        self.status.mse_mpa = mse_mpa(self._wob_for_seeker(meas), meas.rpm, meas.torque_nm, self._rop_m_h,
                                      self._bit_area_mm2)
        if self._depth_datum_m is not None:
            self.status.depth_m = meas.block_pos_m - self._depth_datum_m
            self.status.max_depth_m = max(self.status.max_depth_m, self.status.depth_m)
        if self.phase not in SILENT_PHASES and self.phase is not Phase.DONE:
            fault = _fault_of(meas)
            if fault:
                self.halt(fault)
        handler = _HANDLERS[self.phase]
        cmd = handler(self, meas, dt_s)
        self.status.wob_sp_kg = cmd.wob_kg if cmd.wob_kg is not None else 0.0
        self.status.rpm_sp = cmd.rpm
        return cmd

    # --- phases ---------------------------------------------------------------------------------
    def _start_sequence(self) -> None:
        # Re-tare only if configured: after a halt the gateway's safe stop may leave the bit
        # barely off bottom, and tagging works relative to the off-bottom level anyway.
        self.status.tag_pos_m = None
        self._enter(Phase.TARE, "")
        self._phase_state(TareState).done = self._tared_once and not self.config.retare_on_resume

    def _enter(self, phase: Phase, reason: str) -> None:
        if phase is not self.status.phase:
            logger.info("phase %s -> %s at t=%.2f s %s", self.status.phase.name, phase.name, self._t, reason)
        self.status.phase = phase
        self.status.reason = reason
        self._phase_t0 = self._t
        self._state = fresh_state(phase)

    def _phase_state(self, kind: type[_S]) -> _S:
        """The current phase's state object, which must be a ``kind`` (else a bug in this module)."""
        state = self._state
        if not isinstance(state, kind):
            raise RuntimeError(f"phase {self.phase.name} has {type(state).__name__}, not {kind.__name__}")
        return state

    def _elapsed(self) -> float:
        return self._t - self._phase_t0

    def _silent(self, meas: Measurement, dt_s: float) -> Commands:
        self._rpm_cmd = 0.0
        return SILENT

    def _tare(self, meas: Measurement, dt_s: float) -> Commands:
        """Off bottom and standing still, then tare (first start only, unless configured)."""
        cfg = self.config
        st = self._phase_state(TareState)
        self._rpm_cmd = _ramp(self._rpm_cmd, 0.0, cfg.rpm_ramp_rpm_s * dt_s)
        if st.lift_start_pos_m is None:
            st.lift_start_pos_m = meas.block_pos_m
        lifted_m = st.lift_start_pos_m - meas.block_pos_m
        if self._loaded(meas) and lifted_m < cfg.tare_max_lift_m and not meas.upper_limit:
            # Taring or tagging on bottom would start from real bit load: lift first. The lift
            # is bounded: a load that does not go away when lifting is not bit load (e.g. an
            # untared frame weight).
            st.still_since_s = None
            return Commands(True, HoistMode.VELOCITY, velocity_m_s=-cfg.lift_speed_m_s, rpm=self._rpm_cmd)
        hold = Commands(True, HoistMode.HOLD, rpm=self._rpm_cmd)
        if st.done and st.still_since_s is not None and self._t - st.still_since_s >= cfg.tare_settle_s:
            self._enter(Phase.TAG_BOTTOM, "")
            return self._tag(meas, dt_s)
        if st.pending:
            if self._t - st.sent_t_s > cfg.tare_timeout_s:
                self.on_tare_result(False, "no reply")
            return hold
        still = abs(meas.hoist_vel_m_s) < 1e-4 and abs(meas.rpm) < cfg.stopped_rpm
        if not still:
            st.still_since_s = None
            return hold
        if st.still_since_s is None:
            st.still_since_s = self._t
        if self._t - st.still_since_s < cfg.tare_settle_s or st.done:
            return hold
        st.pending = True
        st.tries += 1
        st.sent_t_s = self._t
        return Commands(True, HoistMode.HOLD, rpm=self._rpm_cmd, tare=True)

    def _tag(self, meas: Measurement, dt_s: float) -> Commands:
        cfg = self.config
        # Tag on the filtered WOB (the raw load cell is far too noisy, Fig. 6) relative to its
        # off-bottom level, measured standing still: a tare taken from one noisy sample leaves
        # an offset. The approach is in WOB mode: the gateway's autodriller lowers (at its
        # max_down speed) and holds a light WOB on contact by itself, so a stalled controller
        # cannot keep pushing the bit into the rock the way a velocity command would.
        st = self._phase_state(TagState)
        if self._elapsed() < cfg.tag_baseline_s:
            st.add(meas.wob_filt_kg)
            return Commands(True, HoistMode.HOLD, rpm=0.0)
        baseline = st.baseline_kg
        if cfg.tag_speed_m_s is not None:
            approach = Commands(True, HoistMode.VELOCITY, velocity_m_s=cfg.tag_speed_m_s, rpm=0.0)
        else:
            approach = Commands(True, HoistMode.WOB, wob_kg=max(0.0, baseline + cfg.tag_wob_kg + cfg.tag_margin_kg),
                                rpm=0.0)
        if meas.wob_filt_kg - baseline >= cfg.tag_wob_kg:
            self._wob_baseline_kg = baseline
            self.status.tag_pos_m = meas.block_pos_m
            if self._depth_datum_m is None:
                self._depth_datum_m = meas.block_pos_m  # depth counts from the first tag
            self._wob_cmd = cfg.ramp_rpm_wob_kg
            self._enter(Phase.RAMP_RPM, f"tagged at {meas.block_pos_m:.4f} m")
            return self._ramp_rpm(meas, dt_s)
        if meas.lower_limit:
            self.halt("lower travel limit reached without tagging bottom")
            return SILENT
        return approach

    def _ramp_rpm(self, meas: Measurement, dt_s: float) -> Commands:
        cfg = self.config
        # Never spin up a loaded bit (the top drive would stall): while the autodriller takes the
        # WOB down to the ramp WOB (e.g. after a tag overshoot) the RPM command is held.
        unloaded = meas.wob_filt_kg - self._wob_baseline_kg <= cfg.ramp_rpm_wob_kg + cfg.tag_wob_kg
        if unloaded:
            self._rpm_cmd = _ramp(self._rpm_cmd, self._rpm0, cfg.rpm_ramp_rpm_s * dt_s)
        self._observe(meas, dt_s)
        if self._rpm_cmd == self._rpm0 and abs(meas.rpm - self._rpm0) <= cfg.rpm_tolerance_rpm:
            self._enter(Phase.RAMP_WOB, "")
        return Commands(True, HoistMode.WOB, wob_kg=self._wob_cmd, rpm=self._rpm_cmd)

    def _ramp_wob(self, meas: Measurement, dt_s: float) -> Commands:
        cfg = self.config
        before = self._wob_cmd
        self._wob_cmd = _ramp(self._wob_cmd, self._wob0_kg, cfg.wob_ramp_kg_s * dt_s)
        if self._wob_cmd == self._wob0_kg and before != self._wob0_kg:
            self._phase_t0 = self._t  # settle time counts from the end of the ramp
        self._observe(meas, dt_s)
        if self._wob_cmd == self._wob0_kg and self._elapsed() >= cfg.settle_s:
            self._enter(Phase.EXCITE, "")
        return self._drill_cmd(self._wob_cmd, self._rpm_cmd)

    def _excite(self, meas: Measurement, dt_s: float) -> Commands:
        # The seekers adapt only once a full excitation period has filled their window, so the
        # first period of ``step`` calls is the adaptation-free excitation; OPTIMIZE starts with
        # the first adapting step.
        cmd = self._seek(meas, dt_s)
        if self.seeker.state.adapting and self.phase is Phase.EXCITE:
            self._enter(Phase.OPTIMIZE, "")
        return cmd

    def _optimize(self, meas: Measurement, dt_s: float) -> Commands:
        return self._seek(meas, dt_s)

    def _seek(self, meas: Measurement, dt_s: float) -> Commands:
        if dt_s <= 0.0:
            return self._drill_cmd(self._wob_cmd, self._rpm_cmd)
        sp = self.seeker.step(self._sample(meas), dt_s)
        self._report(sp)
        self._wob_cmd = sp.wob
        return self._after_target(meas, self._drill_cmd(sp.wob, sp.rpm))

    def _pull_off(self, meas: Measurement, dt_s: float) -> Commands:
        cfg = self.config
        # Off bottom by the same criterion as tagging (the gateway's on_bottom flag carries any
        # tare offset); above the tag point the bit is off bottom whatever the load cell says.
        st = self._phase_state(PullOffState)
        if st.off_bottom_pos_m is None and meas.wob_filt_kg - self._wob_baseline_kg < cfg.tag_wob_kg:
            st.off_bottom_pos_m = meas.block_pos_m
        tag = self.status.tag_pos_m
        above_tag = tag is not None and meas.block_pos_m <= tag - cfg.pull_off_clearance_m
        if above_tag or (st.off_bottom_pos_m is not None
                         and meas.block_pos_m <= st.off_bottom_pos_m - cfg.pull_off_clearance_m):
            self._enter(Phase.STOP_ROTATION, self.status.reason)
            return self._stop_rotation(meas, dt_s)
        if meas.upper_limit:
            self._enter(Phase.STOP_ROTATION, "upper travel limit")
            return self._stop_rotation(meas, dt_s)
        return Commands(True, HoistMode.VELOCITY, velocity_m_s=-cfg.lift_speed_m_s, rpm=self._rpm_cmd)

    def _stop_rotation(self, meas: Measurement, dt_s: float) -> Commands:
        cfg = self.config
        st = self._phase_state(StopRotationState)
        self._rpm_cmd = _ramp(self._rpm_cmd, 0.0, cfg.rpm_ramp_rpm_s * dt_s)
        if self._rpm_cmd != 0.0 or abs(meas.rpm) >= cfg.stopped_rpm:
            st.still_since_s = None
        elif st.still_since_s is None:
            st.still_since_s = self._t
        elif self._t - st.still_since_s >= cfg.stopped_confirm_s:
            self._enter(Phase.DONE, self.status.reason)
        return Commands(True, HoistMode.HOLD, rpm=self._rpm_cmd)

    def _done(self, meas: Measurement, dt_s: float) -> Commands:
        self._rpm_cmd = 0.0
        return Commands(True, HoistMode.HOLD, rpm=0.0)

    # --- helpers ---------------------------------------------------------------------------------
    def _loaded(self, meas: Measurement) -> bool:
        """Bit on bottom: the gateway's flag, or (once tagged) the WOB over its off-bottom level."""
        over = self._depth_datum_m is not None and meas.wob_filt_kg - self._wob_baseline_kg >= self.config.tag_wob_kg
        return meas.on_bottom or over

    def _wob_for_seeker(self, meas: Measurement) -> float:
        return meas.wob_filt_kg if self.config.use_filtered_wob else meas.wob_kg

    def _sample(self, meas: Measurement) -> Sample:
        rop = founder_layer_m_h(self._rop_m_h) if self.config.founder_layer else self._rop_m_h
        return Sample(wob=self._wob_for_seeker(meas), rpm=meas.rpm, torque=meas.torque_nm, rop=rop)

    def _observe(self, meas: Measurement, dt_s: float) -> None:
        if dt_s > 0.0:
            self.seeker.observe(self._sample(meas), dt_s)
            self.status.seeker = self.seeker.state

    def _report(self, sp: Setpoint) -> None:
        self.status.seeker = self.seeker.state
        self.status.wob0_kg = sp.wob0
        self.status.rpm0 = sp.rpm0
        # A resume after a halt continues from where the seeker had got to.
        self._wob0_kg, self._rpm0 = sp.wob0, sp.rpm0

    def _drill_cmd(self, wob_kg: float, rpm: float) -> Commands:
        self._rpm_cmd = rpm
        return Commands(True, HoistMode.WOB, wob_kg=max(0.0, wob_kg), rpm=rpm)

    def _after_target(self, meas: Measurement, cmd: Commands) -> Commands:
        target = self.config.target_depth_m
        if meas.target_depth or (target is not None and self.status.depth_m >= target):
            self._enter(Phase.PULL_OFF, f"target depth reached at {self.status.depth_m:.3f} m")
            return self._pull_off(meas, 0.0)
        return cmd

    def restart_seeker(self) -> None:
        """Fresh seeker from the last WOB0/RPM0 (called when drilling restarts after a halt)."""
        self.seeker = self._factory(self._wob0_kg, self._rpm0)


def _fault_of(meas: Measurement) -> str:
    if meas.estop:
        return "e-stop active"
    if meas.stall:
        return "top drive stall"
    return ""


def _ramp(value: float, target: float, max_step: float) -> float:
    """Move ``value`` towards ``target`` by at most ``max_step``."""
    if not math.isfinite(max_step) or max_step <= 0.0:
        return value
    if abs(target - value) <= max_step:
        return target
    return value + math.copysign(max_step, target - value)


_HANDLERS: dict[Phase, Callable[[DrillingProgram, Measurement, float], Commands]] = {
    Phase.WAIT_START: DrillingProgram._silent,
    Phase.WAIT_GATEWAY: DrillingProgram._silent,
    Phase.HALTED: DrillingProgram._silent,
    Phase.TARE: DrillingProgram._tare,
    Phase.TAG_BOTTOM: DrillingProgram._tag,
    Phase.RAMP_RPM: DrillingProgram._ramp_rpm,
    Phase.RAMP_WOB: DrillingProgram._ramp_wob,
    Phase.EXCITE: DrillingProgram._excite,
    Phase.OPTIMIZE: DrillingProgram._optimize,
    Phase.PULL_OFF: DrillingProgram._pull_off,
    Phase.STOP_ROTATION: DrillingProgram._stop_rotation,
    Phase.DONE: DrillingProgram._done,
}
