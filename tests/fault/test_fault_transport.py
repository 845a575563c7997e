"""CAN transport outage: kill the python-can-remote server between gateway and rig, bring it back.

The gateway must report the outage (``state/gateway``: LINK_LOST, ``can.link_up`` false, an
entry in ``can_outages``), never move anything while it lasts (the simrig's drive timeouts stop
both axes), reconnect by itself, go through SAFE_STOP, and move again only on *fresh* commands:
commands stamped before the outage stay rejected. The test is the controller here (velocity
commands), so "fresh" and "stale" are under its control.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

import pytest

from tests.fault.harness import CommandSender, RigProcesses, report, wait_until
from tests.fault.test_fault_gateway import check_drive_timeout

pytestmark = [pytest.mark.fault, pytest.mark.timeout(150)]

LOWER_M_S = 0.001  # slow lowering, off bottom (the bit starts 5 cm above the rock)
RPM = 60.0
OUTAGE_WALL_S = 1.5


def stale_count(state: dict) -> int:
    return int(state.get("counters", {}).get("commands_rejected", {}).get("stale", 0))


def test_can_transport_outage_and_reconnect(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig(controller=False, transport=True)
    tel, tap = rig.telemetry, rig.tap
    assert tap is not None and rig.transport is not None
    wait_until(lambda: tel.latest_meas() is not None, 20.0, "meas")

    fresh = CommandSender(tel, LOWER_M_S, RPM).start()
    wait_until(lambda: any(f.signals and f.signals["velocity_setpoint"] > 0 for f in tap.named("HOIST_CMD")),
               15.0, "the hoist lowering on the bus")
    wait_until(lambda: tel.gateway_state().get("state") == "ACTIVE" and (tel.latest_meas().rpm or 0) > RPM - 5,  # type: ignore[union-attr]
               10.0, "gateway ACTIVE, top drive at speed")
    seq = fresh.stop()
    t_before = tel.rig_t()
    # From here on the "controller" keeps publishing, but only what it computed before the outage.
    stale = CommandSender(tel, LOWER_M_S, RPM, t_source=lambda: t_before, seq0=seq).start()

    wall_cut = time.monotonic()
    rig.transport.send(signal.SIGKILL)
    rig.transport.kill()
    wait_until(lambda: tel.gateway_state().get("state") == "LINK_LOST", 10.0, "LINK_LOST in state/gateway")
    lost = tel.gateway_state()
    assert lost["can"]["link_up"] is False and lost["can_outages"][-1]["end_s"] is None, lost
    check_drive_timeout(tap, wall_cut, "CAN transport killed")
    # The gateway has no rig clock while cut off: its detection delay is measured in wall time
    # (kill -> LINK_LOST at the test's router) and scaled by --speed.
    wall_lost = next(w for w, st in tel.gateway_states if w >= wall_cut and st.get("state") == "LINK_LOST")
    report("CAN transport killed: gateway reports the outage", (wall_lost - wall_cut) * rig.opts.speed,
           f"LINK_LOST, can.link_up false, outage cause {lost['can_outages'][-1]['cause'][:40]!r}")

    time.sleep(OUTAGE_WALL_S)
    # Judged by the gateway's own stamp (wall_t), not by when this busy process received a state.
    cut_epoch = wall_cut + (time.time() - time.monotonic())
    assert all(s["state"] == "LINK_LOST" for _, s in tel.gateway_states if s["wall_t"] >= cut_epoch + 0.2)
    wall_back = time.monotonic()
    t_back = tap.rig_t
    rig.start_transport()
    wait_until(lambda: tel.gateway_state().get("can", {}).get("link_up") is True, 15.0, "the gateway to reconnect")
    back = tel.gateway_state()
    assert back["can"]["reconnects"] >= 1 and back["can_outages"][-1]["end_s"] is not None, back
    # Back, but not moving: safe stop, then IDLE; the stale commands keep being rejected.
    wait_until(lambda: tel.gateway_state().get("state") == "IDLE", 30.0, "gateway IDLE after the outage")
    rejected_before = stale_count(tel.gateway_state())
    # The stand-in keeps publishing its stale commands (a thread of this busy process): some arrive.
    wait_until(lambda: stale_count(tel.gateway_state()) > rejected_before, 5.0, "stale commands rejected")
    stale.stop()
    states_after = [s["state"] for s in tel.gateway_states_since(wall_back)]
    assert "ACTIVE" not in states_after, states_after
    down_after = [f for f in tap.named("HOIST_CMD", wall_back) if f.signals and f.signals["velocity_setpoint"] > 0]
    assert not down_after, f"{len(down_after)} lowering frames after the reconnect without a fresh command"
    wait_until(lambda: bool(tap.named("HOIST_CMD", wall_back)), 10.0, "the tap to see the reconnected gateway")
    t_reconnect = min(f.rig_t for f in tap.named("HOIST_CMD", wall_back))
    report(f"CAN transport back after {OUTAGE_WALL_S * rig.opts.speed:.0f} s rig: reconnect, safe stop, wait",
           t_reconnect - t_back,
           f"reconnects={back['can']['reconnects']}, SAFE_STOP -> IDLE, {stale_count(tel.gateway_state())} "
           "stale commands rejected, no motion")

    wall_fresh = time.monotonic()
    fresh = CommandSender(tel, LOWER_M_S, RPM, seq0=stale.seq).start()
    try:
        wait_until(lambda: any(f.signals and f.signals["velocity_setpoint"] > 0
                               for f in tap.named("HOIST_CMD", wall_fresh)), 10.0, "lowering on fresh commands")
    finally:
        fresh.stop()
    first_down = next(f for f in tap.named("HOIST_CMD", wall_fresh) if f.signals and f.signals["velocity_setpoint"] > 0)
    report("CAN transport back: fresh commands", None,
           f"moves again only on fresh commands (first lowering frame at rig t={first_down.rig_t:.2f} s)")
