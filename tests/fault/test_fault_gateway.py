"""Gateway SIGKILL while drilling: the simrig's drive timeout stops both axes; a restarted gateway resumes.

Measured on the CAN bus (a python-can-remote tap on the simrig's server), in rig time from the
RIG_CLOCK frames: the last HOIST_CMD the gateway sent, then the first HOIST_STATUS /
TOPDRIVE_STATUS with fault bit 0 (comm_timeout), the hoist velocity and the top-drive speed.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

import pytest

from simrig.node import SimRigNode
from tests.fault.harness import CanTap, RigProcesses, TapFrame, report, wait_until

pytestmark = [pytest.mark.fault, pytest.mark.timeout(150)]

COMM_TIMEOUT_BIT = 0b1
#: Bound on "last command frame -> status frame showing comm_timeout", rig s: the drive holds in
#: the status frames stamped 100 ms after the step that applied its last command. One step of slack
#: covers a last frame that crossed the transport late and was applied one step after its stamp.
DRIVE_TIMEOUT_S = SimRigNode.COMMAND_TIMEOUT_S + SimRigNode.STEP_S
#: Hoist velocity that counts as stopped, m/s (drilling lowers at ~1e-3 m/s; resolution 2e-6).
HOIST_STOPPED_M_S = 1e-4


def first(frames: list[TapFrame], predicate: Callable[[TapFrame], bool]) -> TapFrame:
    found = next((f for f in frames if predicate(f)), None)
    assert found is not None, "no such frame on the bus"
    return found


def check_drive_timeout(tap: CanTap, wall_cut_s: float, fault: str) -> float:
    """Both drives trip comm_timeout within DRIVE_TIMEOUT_S of the last command frame; hoist stops.

    ``wall_cut_s``: this process's monotonic time just before the cut. Whether a command frame
    came after the cut is judged by its bus timestamp (``time.time()`` where the simrig's server
    put it on its bus), not by when this busy process's tap got round to it.
    """
    cut_epoch = wall_cut_s + (time.time() - time.monotonic())
    # Frames still in flight when the process died, and the tap's own backlog: wait until the tap
    # holds what the simrig sent 0.1 s after the cut.
    wait_until(lambda: bool(tap.frames) and tap.frames[-1].bus_s >= cut_epoch + 0.1, 10.0, "the tap past the cut")
    cmds = tap.named("HOIST_CMD")
    assert cmds, "the gateway never commanded the hoist"
    t_last = cmds[-1].rig_t
    wait_until(lambda: any(f.signals and int(f.signals["fault"]) & COMM_TIMEOUT_BIT and f.rig_t > t_last
                           for f in tap.named("TOPDRIVE_STATUS", wall_cut_s)), 10.0, "comm_timeout on the bus")
    time.sleep(0.5)  # let the top drive ramp down on the bus
    hoist = [f for f in tap.named("HOIST_STATUS", wall_cut_s) if f.rig_t > t_last]
    topdrive = [f for f in tap.named("TOPDRIVE_STATUS", wall_cut_s) if f.rig_t > t_last]
    h_trip = first(hoist, lambda f: bool(int(f.signals["fault"]) & COMM_TIMEOUT_BIT))  # type: ignore[index]
    td_trip = first(topdrive, lambda f: bool(int(f.signals["fault"]) & COMM_TIMEOUT_BIT))  # type: ignore[index]
    # No command frame reached the bus after the cut (else the timeout would not be ours).
    assert all(f.bus_s <= cut_epoch + 0.05 for f in tap.named("HOIST_CMD", wall_cut_s))
    reaction_s = max(h_trip.rig_t, td_trip.rig_t) - t_last
    assert reaction_s <= DRIVE_TIMEOUT_S + 1e-6, f"drives tripped {reaction_s * 1000:.0f} ms rig after the last frame"
    h_still = first(hoist, lambda f: f.rig_t >= h_trip.rig_t and abs(f.signals["velocity"]) < HOIST_STOPPED_M_S)  # type: ignore[index]
    assert h_still.rig_t - t_last <= DRIVE_TIMEOUT_S + SimRigNode.STEP_S
    rpm_at_trip = td_trip.signals["rpm"]  # type: ignore[index]
    later = [f.signals["rpm"] for f in topdrive if f.rig_t > td_trip.rig_t + 0.1]  # type: ignore[index]
    assert later and later[-1] < rpm_at_trip - 10.0, "the top drive is not ramping down"
    report(f"{fault}: simrig drive timeout, both axes", reaction_s,
           f"comm_timeout on both drives; hoist still at +{(h_still.rig_t - t_last) * 1000:.0f} ms; "
           f"top drive ramps {rpm_at_trip:.0f} -> {later[-1]:.0f} rpm")
    return t_last


def test_gateway_sigkill_while_drilling_then_restart(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig()
    rig.wait_drilling()
    rig.wait_rig_time(1.0)
    assert rig.gateway is not None and rig.tap is not None
    wall_cut = time.monotonic()
    rig.gateway.send(signal.SIGKILL)
    rig.gateway.kill()
    check_drive_timeout(rig.tap, wall_cut, "gateway SIGKILL")
    wait_until(lambda: rig.telemetry.alive("gateway") is False, 5.0, "the gateway's token to vanish")
    wait_until(lambda: rig.telemetry.controller_phase() == "halted", 10.0, "the controller to halt")

    rig.start_gateway()
    t_restart = rig.tap.rig_t
    m = rig.wait_drilling(timeout_s=60.0)
    resets = [s["counters"] for s in rig.telemetry.gateway_states_since(wall_cut)]
    report("gateway restart", m.t - t_restart,
           f"new gateway clears the drives' comm_timeout itself; controller re-tags and drills "
           f"({resets[-1]['frames_rx']} frames rx)")
