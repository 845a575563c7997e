"""Restarts that need no operator (simrig) and the one that must wait for an explicit reset (e-stop).

* simrig SIGKILL + restart on the same port (a power-cycled rig): the gateway reports the CAN
  outage, reconnects, notices the rig clock restarted, safe-stops; the controller re-tags and
  drills again -- automatic, because nothing latched is lost.
* e-stop (``cmd/estop``) while drilling: both axes stop, and nothing moves again by itself --
  not after waiting, not after the controller notices -- until an explicit ``cmd/reset``.
* e-stop, then the gateway restarts: the latch must survive (``--latch-file``, as deployed with
  systemd's StateDirectory), so the restarted gateway starts in ESTOP and the controller waits.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

import pytest

from gateway.config import Limits
from gateway.contract.payloads import EstopCommand, ResetCommand
from simrig.labconfig import LabRigConfig
from simrig.node import SimRigNode
from tests.fault.harness import CanTap, RigProcesses, report, wait_until

pytestmark = [pytest.mark.fault, pytest.mark.timeout(150)]

LIMITS = Limits()
RIG = LabRigConfig()
TAG_SPEED_M_S = 0.005  # tests/fault/harness.py CONTROLLER_TOML


def test_simrig_restart_while_drilling(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig()
    rig.wait_drilling()
    assert rig.simrig is not None and rig.tap is not None
    tel = rig.telemetry
    wall_cut = time.monotonic()
    rig.simrig.send(signal.SIGKILL)
    rig.simrig.kill()
    rig.tap.close()
    wait_until(lambda: tel.gateway_state().get("state") == "LINK_LOST", 10.0, "LINK_LOST after the rig died")
    lost_wall = next(w for w, st in tel.gateway_states if w >= wall_cut and st.get("state") == "LINK_LOST")
    wait_until(lambda: tel.controller_phase() == "halted", 10.0, "the controller to halt")
    report("simrig SIGKILL: gateway reports the CAN outage", (lost_wall - wall_cut) * rig.opts.speed,
           "LINK_LOST (wall delay x speed); controller halts")

    rig.start_simrig()
    rig.tap = CanTap(rig.sim_url, rig.codec)
    wait_until(lambda: tel.gateway_state().get("can", {}).get("link_up") is True, 15.0, "the gateway to reconnect")
    m = rig.wait_drilling(timeout_s=60.0)
    back = tel.gateway_state()
    assert back["can"]["reconnects"] >= 1 and back["can_outages"][-1]["end_s"] is not None
    report("simrig restart (rig clock from 0)", m.t,
           f"gateway reconnects ({back['can']['reconnects']}), controller re-tags and drills again (automatic)")


def send_estop(rig: RigProcesses, active: bool, seq: int) -> None:
    rig.telemetry.put(rig.keys.cmd_estop, EstopCommand(active, seq, rig.telemetry.rig_t()).to_payload())


def send_reset(rig: RigProcesses, seq: int) -> None:
    rig.telemetry.put(rig.keys.cmd_reset, ResetCommand(seq, rig.telemetry.rig_t()).to_payload())


def hoist_enabled_after(rig: RigProcesses, wall_s: float) -> list[float]:
    """Rig times of HOIST_CMD frames with enable = 1 put on the bus after ``wall_s`` (this process's
    monotonic time), by their bus timestamps: the tap of a busy test process may receive a frame
    sent before ``wall_s`` after it."""
    assert rig.tap is not None
    epoch = wall_s + (time.time() - time.monotonic())
    return [f.rig_t for f in rig.tap.named("HOIST_CMD", wall_s - 5.0)
            if f.bus_s >= epoch and f.signals and f.signals["enable"] >= 0.5]


def test_estop_waits_for_explicit_reset(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig()
    tel = rig.telemetry
    rig.wait_drilling()
    t_estop = tel.rig_t()
    wall_estop = time.monotonic()
    for seq in range(1, 4):  # the first put after discovery can be lost; repeats are harmless
        send_estop(rig, True, seq)
    wait_until(lambda: any(m.state == "ESTOP" for m in tel.meas_between(t_estop)), 5.0, "ESTOP in meas")
    stop = next(m for m in tel.meas_between(t_estop) if m.state == "ESTOP")
    report("cmd/estop while drilling", stop.t - t_estop, "ESTOP: hoist quick stop (enable 0), top drive stop")
    time.sleep(0.3)  # frames in flight
    wall_settled = time.monotonic()
    rig.wait_rig_time(5.0)
    assert tel.latest_meas().state == "ESTOP"  # type: ignore[union-attr]
    assert tel.controller_phase() == "halted"
    assert not hoist_enabled_after(rig, wall_settled), "a drive was enabled while e-stopped"
    # Releasing the e-stop alone does not restart anything either.
    send_estop(rig, False, 10)
    rig.wait_rig_time(1.0)
    assert tel.latest_meas().state == "ESTOP"  # type: ignore[union-attr]
    t_reset = tel.rig_t()
    wall_reset = time.monotonic()
    for seq in range(11, 14):
        send_reset(rig, seq)
    wait_until(lambda: tel.gateway_state().get("state") != "ESTOP", 10.0, "the gateway to leave ESTOP on cmd/reset")
    wait_until(lambda: tel.controller_phase() not in ("halted", "wait_gateway"), 20.0, "the controller to resume")
    rig.wait_rig_time(5.0)
    after = [s["state"] for s in tel.gateway_states_since(wall_reset)]
    # The resumed controller re-approaches (tag speed, velocity mode) a bit the e-stop left on
    # bottom: the gateway stops lowering at limits.max_wob_kg in velocity mode too. The hoist's
    # velocity lag (tau) plus one rig cycle let the WOB overshoot by v * k * (tau + cycle).
    lag_kg = TAG_SPEED_M_S * RIG.stiffness_kg_m * (RIG.hoist_tau_s + SimRigNode.STEP_S)
    wob_max = max(m.wob_filt_kg for m in tel.meas_between(t_reset))
    assert wob_max <= LIMITS.max_wob_kg + lag_kg, f"filtered WOB reached {wob_max:.1f} kg after the reset"
    report("e-stop: wait for an explicit cmd/reset", None,
           f"ESTOP held {t_reset - stop.t:.1f} s rig (released too) without motion; cmd/reset -> "
           f"{' -> '.join(dict.fromkeys(after))}, controller resumed ({tel.controller_phase()}), "
           f"max WOB after reset {wob_max:.1f} kg (limit {LIMITS.max_wob_kg:g} + hoist lag {lag_kg:.0f})")
    # While held, the gateway was alive and commanding the drives -- disabled -- at its cycle rate
    # (not silent: a dead gateway would also "enable nothing").
    assert rig.tap is not None
    held = [f for f in rig.tap.named("HOIST_CMD", wall_settled) if f.wall_s < wall_reset and f.signals]
    assert len(held) >= 50 * (t_reset - stop.t - 1.0) * 0.5, f"only {len(held)} HOIST_CMD frames while held"
    assert all(f.signals["enable"] < 0.5 for f in held)
    # ... and the first state other than ESTOP after its ESTOP (in the gateway's order of publishing,
    # stamped by its clock) came only after the reset was sent
    states = [st for w, st in tel.gateway_states if w >= wall_estop]
    first_estop = next(i for i, st in enumerate(states) if st.get("state") == "ESTOP")
    left = [st["wall_t"] for st in states[first_estop:] if st.get("state") != "ESTOP"]
    reset_epoch = wall_reset + (time.time() - time.monotonic())
    assert left and min(left) >= reset_epoch, "the gateway left ESTOP before cmd/reset"


def test_estop_latch_survives_a_gateway_restart(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig()
    tel = rig.telemetry
    rig.wait_drilling()
    t_estop = tel.rig_t()
    for seq in range(1, 4):
        send_estop(rig, True, seq)
    wait_until(lambda: any(m.state == "ESTOP" for m in tel.meas_between(t_estop)), 5.0, "ESTOP in meas")
    assert rig.gateway is not None
    rig.gateway.send(signal.SIGKILL)
    rig.gateway.kill()
    wall_restart = time.monotonic()
    rig.start_gateway()
    # Rig time ran on while the gateway was down: wait for the new gateway itself (its state/gateway
    # at 5 Hz wall, then 5 s of rig time by its own meas), not for a rig time already passed.
    wait_until(lambda: len(tel.gateway_states_since(wall_restart)) >= 10, 30.0, "state/gateway of the new gateway")
    rig.wait_rig_time(5.0)
    states = {s["state"] for s in tel.gateway_states_since(wall_restart)}
    enabled = hoist_enabled_after(rig, wall_restart)
    report("e-stop, then gateway restart", None,
           f"new gateway states {sorted(states)}; hoist enabled in {len(enabled)} frames without cmd/reset")
    assert states <= {"ESTOP"}, f"the restarted gateway left the e-stop: {sorted(states)}"
    assert not enabled
    # The new gateway did start (an absent one would pass the two checks above): it published
    # ESTOP with the persisted latch as its reason, and it commands the drives, disabled.
    new_states = tel.gateway_states_since(wall_restart)
    assert len(new_states) >= 10 and states == {"ESTOP"}
    assert any("estop:persisted" in s.get("reasons", []) for s in new_states), new_states[-1].get("reasons")
    assert rig.tap is not None and len(rig.tap.named("HOIST_CMD", wall_restart)) >= 50
    # It holds the latch until an explicit reset, and then leaves it (so the latch, not a dead
    # process, is what held the e-stop).
    for seq in range(100, 103):
        send_reset(rig, seq)
    wait_until(lambda: tel.gateway_state().get("state") != "ESTOP", 10.0, "the new gateway to leave ESTOP on reset")
