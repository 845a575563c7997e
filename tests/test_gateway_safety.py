"""Safety state machine (pure): watchdog, safe stop with lift-off, status timeout, e-stop latch, link loss."""

from __future__ import annotations

from gateway.config import GatewayConfig
from gateway.safety import (
    GatewayState,
    HoistAction,
    SafeStopPhase,
    SafetyInputs,
    SafetySupervisor,
    TopdriveAction,
)

CFG = GatewayConfig()
DT = 0.02
FRESH = {"HOIST_STATUS": 0.0, "TOPDRIVE_STATUS": 0.0, "LOADCELL": 0.0, "INTERLOCKS": 0.0}


def inputs(now: float, cmd_t: float | None = 0.0, **kw: object) -> SafetyInputs:
    base = dict(now_s=now, hoist_cmd_age_s=None if cmd_t is None else now - cmd_t, status_ages_s=dict(FRESH),
                wob_filt_kg=20.0, block_pos_m=0.9, rpm=200.0)
    base.update(kw)
    return SafetyInputs(**base)  # type: ignore[arg-type]


def active() -> SafetySupervisor:
    sup = SafetySupervisor(CFG)
    assert sup.step(inputs(0.0)).state is GatewayState.IDLE
    assert sup.on_hoist_command(0.0)
    return sup


def test_idle_holds_and_first_command_activates() -> None:
    sup = SafetySupervisor(CFG)
    d = sup.step(inputs(0.0, cmd_t=None))
    assert d.state is GatewayState.IDLE and d.hoist is HoistAction.HOLD and d.topdrive is TopdriveAction.HOLD_ZERO
    assert sup.on_hoist_command(0.0) and sup.step(inputs(0.02)).hoist is HoistAction.FOLLOW


def test_watchdog_trips_early_by_the_margin_in_rig_time() -> None:
    sup = active()
    trip_s = CFG.timeouts.watchdog_s - CFG.timeouts.watchdog_margin_s
    assert sup.step(inputs(trip_s - 0.01)).state is GatewayState.ACTIVE
    d = sup.step(inputs(trip_s + 0.01))
    assert d.state is GatewayState.SAFE_STOP and d.reasons == ("watchdog",) and d.hoist is HoistAction.QUICK_STOP


def test_safe_stop_sequence_halt_lift_clearance_spin_down_idle() -> None:
    sup = active()
    t, pos, wob, rpm = 0.6, 0.9, 20.0, 200.0
    phases = []
    for _ in range(3000):
        d = sup.step(inputs(t, wob_filt_kg=wob, block_pos_m=pos, rpm=rpm))
        phases.append(d.phase)
        if d.hoist is HoistAction.LIFT:
            pos -= CFG.safe_stop.liftoff_speed_m_s * DT
            wob = max(0.0, wob - 20.0 * CFG.safe_stop.liftoff_speed_m_s * 1000 * DT)  # 20 kg/mm string
        if d.topdrive is TopdriveAction.SPIN_DOWN:
            rpm = max(0.0, rpm - 100 * DT)
        if d.state is GatewayState.IDLE:
            break
        t += DT
    assert d.state is GatewayState.IDLE
    order = list(dict.fromkeys(phases))
    # DONE and IDLE fall on the same cycle when no condition is left
    assert order == [SafeStopPhase.HALT, SafeStopPhase.LIFT_OFF, SafeStopPhase.SPIN_DOWN, SafeStopPhase.NONE]
    # lifted until WOB below the threshold, then the clearance on top of that
    lifted_m = 0.9 - pos
    assert lifted_m >= (20.0 - CFG.safe_stop.wob_threshold_kg) / 20.0 / 1000 + CFG.safe_stop.clearance_m - 1e-6


def test_top_drive_keeps_turning_while_lifting() -> None:
    sup = active()
    sup.step(inputs(0.6))
    d = sup.step(inputs(0.6 + CFG.safe_stop.halt_s + 0.01))
    assert d.phase is SafeStopPhase.LIFT_OFF and d.topdrive is TopdriveAction.KEEP


def test_lift_off_never_blind_and_stops_at_the_upper_limit() -> None:
    sup = active()
    sup.step(inputs(0.6))
    stale = dict(FRESH, LOADCELL=1.0)
    d = sup.step(inputs(0.8, status_ages_s=stale))
    assert d.state is GatewayState.SAFE_STOP and d.phase is SafeStopPhase.HALT and d.hoist is HoistAction.QUICK_STOP
    assert "status_timeout:LOADCELL" in d.reasons
    sup2 = active()
    sup2.step(inputs(0.6))
    assert sup2.step(inputs(0.8)).phase is SafeStopPhase.LIFT_OFF
    assert sup2.step(inputs(0.82, upper_limit=True)).phase is SafeStopPhase.SPIN_DOWN


def test_status_timeout_stops_and_names_the_frame() -> None:
    sup = active()
    ages = dict(FRESH, TOPDRIVE_STATUS=CFG.timeouts.status_timeout_s + 0.02)
    d = sup.step(inputs(0.1, cmd_t=0.1, status_ages_s=ages))
    assert d.state is GatewayState.SAFE_STOP and d.reasons == ("status_timeout:TOPDRIVE_STATUS",)
    assert d.topdrive is TopdriveAction.SPIN_DOWN  # cannot watch the top drive: spin it down at once
    assert not sup.accepts_motion


def test_drive_fault_stops() -> None:
    sup = active()
    d = sup.step(inputs(0.1, cmd_t=0.1, topdrive_fault=0b10, topdrive_state=2))
    assert d.state is GatewayState.SAFE_STOP and d.reasons == ("topdrive_fault:0x02",)


def test_estop_latches_until_reset_with_interlock_released() -> None:
    sup = active()
    sup.on_estop("zenoh", 0.1)
    d = sup.step(inputs(0.12, cmd_t=0.12))
    assert d.state is GatewayState.ESTOP
    assert d.hoist is HoistAction.QUICK_STOP and d.topdrive is TopdriveAction.QUICK_STOP
    assert not sup.on_hoist_command(0.14)  # commands do not clear it
    assert sup.step(inputs(5.0, cmd_t=5.0)).state is GatewayState.ESTOP  # neither does time
    assert not sup.on_reset(5.0, estop_input=True)
    assert sup.state is GatewayState.ESTOP
    assert sup.on_reset(5.0, estop_input=False) and sup.state is GatewayState.IDLE


def test_interlock_estop_latches_even_when_released_again() -> None:
    sup = active()
    assert sup.step(inputs(0.1, cmd_t=0.1, estop_input=True)).state is GatewayState.ESTOP
    d = sup.step(inputs(0.12, cmd_t=0.12, estop_input=False))
    assert d.state is GatewayState.ESTOP and "estop:interlock" in d.reasons


def test_link_loss_then_safe_stop_then_idle() -> None:
    sup = active()
    d = sup.step(inputs(0.1, cmd_t=0.1, link_up=False))
    assert d.state is GatewayState.LINK_LOST and d.reasons == ("link_lost",) and not sup.accepts_motion
    d = sup.step(inputs(0.2, cmd_t=0.2, link_up=True))
    assert d.state is GatewayState.SAFE_STOP and "link_lost" in d.reasons


def test_safe_stop_off_bottom_does_not_lift() -> None:
    sup = active()
    sup.step(inputs(0.6, wob_filt_kg=0.5))
    d = sup.step(inputs(0.6 + CFG.safe_stop.halt_s + 0.01, wob_filt_kg=0.5))
    assert d.phase is SafeStopPhase.SPIN_DOWN and d.hoist is HoistAction.HOLD


def test_interlock_silence_never_lifts_blind_and_spins_down() -> None:
    sup = active()
    stale = dict(FRESH, INTERLOCKS=CFG.timeouts.status_timeout_s + 0.02)
    d = sup.step(inputs(0.1, cmd_t=0.1, status_ages_s=stale))  # on bottom (20 kg)
    assert d.state is GatewayState.SAFE_STOP and d.reasons == ("status_timeout:INTERLOCKS",)
    for k in range(1, 100):
        d = sup.step(inputs(0.1 + k * DT, cmd_t=0.1, status_ages_s=stale))
        assert d.hoist is HoistAction.QUICK_STOP and d.topdrive is TopdriveAction.SPIN_DOWN
    assert sup.step(inputs(2.1, cmd_t=0.1)).phase is SafeStopPhase.LIFT_OFF  # back: lift off now


def test_loadcell_overload_is_a_condition() -> None:
    sup = active()
    d = sup.step(inputs(0.1, cmd_t=0.1, loadcell_overload=True))
    assert d.state is GatewayState.SAFE_STOP and d.reasons == ("loadcell:overload",)
