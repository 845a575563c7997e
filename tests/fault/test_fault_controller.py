"""Controller faults while drilling: SIGKILL, SIGSTOP/SIGCONT, restart (simrig, gateway, controller processes).

The gateway must safe-stop within its watchdog (rig time, from ``meas``), never let the filtered
WOB exceed ``limits.max_wob_kg``, lift the bit off bottom and spin the top drive down; a new or
resumed controller brings the rig back to drilling without operator action.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

import pytest

from gateway.config import GatewayConfig, LoadcellConfig, SafeStopConfig
from gateway.contract.payloads import HoistCommand
from tests.fault.harness import RigProcesses, report, wait_until

pytestmark = [pytest.mark.fault, pytest.mark.timeout(150)]

CFG = GatewayConfig()
WATCHDOG_S = 0.5  # tests/fault/harness.py GATEWAY_TOML
#: Slack on top of the watchdog, rig s: one rig cycle plus how far the test's view of rig time
#: (the newest ``meas``) can lag the gateway at --speed 4.
SLACK_S = 0.1
SAFE_STOP: SafeStopConfig = CFG.safe_stop
LOADCELL: LoadcellConfig = CFG.loadcell


def last_hoist_command_t(rig: RigProcesses) -> float:
    """``t`` of the newest cmd/hoist the controller published (as the test's router saw it)."""
    cmds = [HoistCommand.from_payload(p) for _, k, p in rig.telemetry.commands if k == rig.keys.cmd_hoist]
    assert cmds, "the controller never published cmd/hoist"
    return cmds[-1].t


def check_safe_stop(rig: RigProcesses, t_fault: float, fault: str) -> None:
    """Safe stop within the watchdog, WOB bounded, lift-off, spin-down, back to IDLE; report rows."""
    tel = rig.telemetry
    wait_until(lambda: any(m.state == "SAFE_STOP" for m in tel.meas_between(t_fault)), 10.0, "SAFE_STOP in meas")
    stop = next(m for m in tel.meas_between(t_fault) if m.state == "SAFE_STOP")
    reaction_s = stop.t - t_fault
    assert reaction_s <= WATCHDOG_S + SLACK_S, f"safe stop {reaction_s:.3f} s rig after the fault"
    reasons = [s.get("reasons", []) for s in tel.gateway_states_since(0.0) if s.get("state") == "SAFE_STOP"]
    assert any("watchdog" in r for r in reasons), reasons

    def lifted_clear() -> bool:
        after = tel.meas_between(stop.t)
        return any(m.hoist_vel_m_s < -0.5 * SAFE_STOP.liftoff_speed_m_s for m in after) and \
            after[-1].wob_filt_kg < SAFE_STOP.wob_threshold_kg

    wait_until(lifted_clear, 30.0, "lift-off: upward hoist velocity and filtered WOB below the threshold")
    lift = next(m for m in tel.meas_between(stop.t) if m.hoist_vel_m_s < -0.5 * SAFE_STOP.liftoff_speed_m_s)
    wait_until(lambda: tel.latest_meas().state == "IDLE" and abs(tel.latest_meas().rpm) < 2.0, 30.0,  # type: ignore[union-attr]
               "gateway IDLE with the top drive stopped")
    idle = tel.latest_meas()
    assert idle is not None
    after = tel.meas_between(stop.t, idle.t)
    assert min(m.block_pos_m for m in after) <= stop.block_pos_m - SAFE_STOP.clearance_m / 2, "no lift-off"
    # Nothing drove the bit down once the safe stop began (beyond the hoist's 50 ms velocity lag).
    assert all(m.hoist_vel_m_s <= 1e-4 for m in after if m.t > stop.t + 0.2)
    wob_max = max(m.wob_filt_kg for m in tel.meas_between(0.0))
    assert wob_max <= CFG.limits.max_wob_kg, f"filtered WOB reached {wob_max:.1f} kg"
    report(f"{fault}: gateway safe stop (watchdog {WATCHDOG_S * 1000:.0f} ms)", reaction_s,
           f"SAFE_STOP, max WOB {wob_max:.1f} kg <= {CFG.limits.max_wob_kg:g}")
    report(f"{fault}: lift-off and spin-down", lift.t - t_fault,
           f"lifted {(stop.block_pos_m - min(m.block_pos_m for m in after)) * 1000:.1f} mm, IDLE at "
           f"+{(idle.t - t_fault):.1f} s, rpm {idle.rpm:.1f}")


def test_controller_sigkill_while_drilling_then_restart(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig()
    rig.wait_drilling()
    rig.wait_rig_time(1.0)
    assert rig.controller is not None
    t_kill = rig.telemetry.rig_t()
    rig.controller.send(signal.SIGKILL)
    rig.controller.kill()
    assert last_hoist_command_t(rig) <= t_kill + 0.2
    check_safe_stop(rig, t_kill, "controller SIGKILL")
    wait_until(lambda: rig.telemetry.alive("controller") is False, 5.0, "the controller's token to vanish")

    t_restart = rig.telemetry.rig_t()
    rig.start_controller()
    m = rig.wait_drilling(timeout_s=60.0)
    report("controller restart", m.t - t_restart, "new controller re-tares, re-tags and drills again (automatic)")


def test_controller_sigstop_while_drilling_then_sigcont(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig()
    rig.wait_drilling()
    rig.wait_rig_time(1.0)
    assert rig.controller is not None
    t_stop = rig.telemetry.rig_t()
    rig.controller.send(signal.SIGSTOP)
    check_safe_stop(rig, t_stop, "controller SIGSTOP")
    # The hung controller's token lives until the link lease (1 s wall) runs out.
    wait_until(lambda: rig.telemetry.alive("controller") is False, 5.0, "the hung controller's token to expire")
    stale_before = rig.telemetry.gateway_state().get("counters", {}).get("commands_rejected", {}).get("stale", 0)
    t_cont = rig.telemetry.rig_t()
    wall_cont = time.monotonic()
    rig.controller.send(signal.SIGCONT)
    m = rig.wait_drilling(timeout_s=60.0)
    # The backlog the controller computed from old measurements was stale, so the gateway must
    # have moved only on fresh commands: from SIGCONT until it is ACTIVE again it stays IDLE and
    # commands no lowering, and every cmd/hoist stamped well before SIGCONT was rejected as stale.
    tel = rig.telemetry
    after_cont = tel.meas_between(t_cont)
    first_active = next(x for x in after_cont if x.state == "ACTIVE")
    before_active = [x for x in after_cont if x.t < first_active.t]
    assert before_active and {x.state for x in before_active} == {"IDLE"}, {x.state for x in before_active}
    assert all(float(x.extra.get("hoist_cmd_m_s", 0.0)) <= 0.0 for x in before_active), "a stale command moved"
    backlog = [c for c in (HoistCommand.from_payload(p) for w, k, p in tel.commands
                           if w >= wall_cont and k == rig.keys.cmd_hoist) if c.t < t_cont - 1.0]
    states = tel.gateway_states_since(0.0)
    stale_after = states[-1].get("counters", {}).get("commands_rejected", {}).get("stale", 0)
    assert stale_after - stale_before >= len(backlog), (stale_after - stale_before, len(backlog))
    report("controller SIGCONT (resumed)", m.t - t_cont,
           f"{stale_after - stale_before} stale commands rejected ({len(backlog)} stamped before SIGCONT), none "
           "acted on (IDLE, no lowering until fresh commands); controller re-tags and drills again")
