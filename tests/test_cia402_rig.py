"""CiA 402 drive profile end to end in one process: gateway master, emulated drives, a second master.

The harness (:mod:`gateway_rig`) with ``drives="cia402"``: the gateway boots nodes 2 and 3 by NMT
and SDO, drives them by PDO, watches their heartbeat and EMCY. A held-out CANopen master (a
``canopen.RemoteNode`` on its own virtual bus, the shipped EDS) reads the drives' object
dictionaries by SDO while the gateway runs, and measures how fast the drives stop when the gateway
dies. Boot with a drive that answers late, never answers, refuses an object, or is in fault.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator

import canopen
import pytest
from gateway_rig import RigHarness

from gateway.config import GatewayConfig
from gateway.contract.p402 import State402, decode_statusword
from gateway.contract.payloads import HoistMode
from gateway.drives.config import Cia402Config, DrivesConfig
from simrig.cia402_drive import DriveQuirks
from simrig.cia402_rig import eds_path

STEP_S = 0.02


def cia402_cfg(**cia402: object) -> GatewayConfig:
    """The shipped CiA 402 defaults plus overrides."""
    return GatewayConfig(drives=DrivesConfig(profile="cia402", cia402=dataclasses.replace(Cia402Config(), **cia402)))


class Master:
    """A CANopen master other than the gateway: reads by SDO on its own bus (its own notifier thread)."""

    def __init__(self, channel: str) -> None:
        self.network = canopen.Network()
        self.network.connect(interface="virtual", channel=channel)
        self.nodes = {n: self.network.add_node(n, str(eds_path(name))) for n, name in ((2, "hoist"), (3, "topdrive"))}

    def read(self, node_id: int, index: int) -> int:
        return int(self.nodes[node_id].sdo[index].raw)

    def close(self) -> None:
        self.network.disconnect()


def in_background(rig: RigHarness, work: Callable[[], object], poll_gateway: bool = True,
                  wall_step_s: float = 0.0, timeout_s: float = 30.0) -> object:
    """Run ``work`` (SDO reads block) on a thread while this thread steps the rig; return its result."""
    result: list[object] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            result.append(work())
        except BaseException as e:  # handed to the test thread
            errors.append(e)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout_s
    while thread.is_alive() and time.monotonic() < deadline:
        if poll_gateway:
            rig.step(1)
        else:
            rig.node.step()
        time.sleep(wall_step_s or 0.001)
    thread.join(timeout=1.0)
    if errors:
        raise errors[0]
    assert result, "the background master did not finish"
    return result[0]


@pytest.fixture
def master_rig() -> Iterator[tuple[RigHarness, Master]]:
    # 1 s: one thread steps rig, gateway and client here; a loaded machine (load 15 on 2 cores seen)
    # must not starve the heartbeat while drilling. The process test times the 250 ms default.
    rig = RigHarness(cia402_cfg(consumer_heartbeat_ms=1000, heartbeat_timeout_s=2.0), seed=11)
    master = Master(rig.node_bus.channel_info.split()[-1])
    yield rig, master
    master.close()
    rig.close()


def test_second_master_reads_the_drives_by_sdo_while_drilling_then_gateway_death_stops_them(
        master_rig: tuple[RigHarness, Master]) -> None:
    rig, master = master_rig
    rig.tag_bottom()
    def hold() -> None:
        rig.hoist(HoistMode.WOB, 20.0)
        rig.topdrive(200.0)
    for i in range(round(6.0 / STEP_S)):
        rig.step(1, hold if i % 5 == 0 else None)
    assert rig.state == "ACTIVE"

    def read_all() -> dict[tuple[int, int], int]:
        return {(n, i): master.read(n, i) for n in (2, 3) for i in (0x6041, 0x6061, 0x606C)}

    seen = in_background(rig, read_all)
    assert isinstance(seen, dict)
    for n in (2, 3):
        assert decode_statusword(seen[(n, 0x6041)]) is State402.OPERATION_ENABLED
        assert seen[(n, 0x6061)] == 3  # profile velocity
    assert abs(seen[(3, 0x606C)] / 10.0 - 200.0) < 10.0  # velocity actual in 0.1 rpm: the top drive turns at 200
    assert rig.state == "ACTIVE"

    # The gateway dies: no more heartbeat, no more PDOs. The master times the drives' reaction.
    consumer_s = rig.cfg.drives.cia402.consumer_heartbeat_ms / 1000.0
    assert rig.drives is not None
    timeouts_before = [d.heartbeat_timeouts for d in rig.drives.drives]
    t_dead = time.monotonic()  # the gateway's last poll (its last heartbeat went out at or before it)

    def until_both_stopped() -> float:
        stopped_after_s: dict[int, float] = {}
        while len(stopped_after_s) < 2:
            for n in (2, 3):
                state, velocity = decode_statusword(master.read(n, 0x6041)), master.read(n, 0x606C)
                if n not in stopped_after_s and state is not State402.OPERATION_ENABLED and velocity == 0:
                    stopped_after_s[n] = time.monotonic() - t_dead  # stamped after the reads: an upper bound
            assert time.monotonic() - t_dead < 5.0, stopped_after_s
        return max(stopped_after_s.values())

    elapsed_s = in_background(rig, until_both_stopped, poll_gateway=False, wall_step_s=STEP_S)
    assert isinstance(elapsed_s, float)
    print(f"\ncia402 (one process): drives stopped {elapsed_s:.3f} s after the gateway went silent "
          f"(consumer heartbeat {consumer_s} s)")
    assert consumer_s * 0.9 < elapsed_s <= consumer_s + 0.1, elapsed_s  # the drives waited, then stopped in time
    assert [d.heartbeat_timeouts for d in rig.drives.drives] == [n + 1 for n in timeouts_before]
    assert 0x8130 in rig.drives.hoist.active_emcy  # heartbeat-error EMCY


def test_lost_drive_heartbeat_safe_stops_with_the_axis_in_the_reason() -> None:
    rig = RigHarness(cia402_cfg(consumer_heartbeat_ms=5000, heartbeat_timeout_s=0.3), seed=12)
    try:
        rig.hoist(HoistMode.VELOCITY, 0.001)
        rig.step(5, lambda: rig.hoist(HoistMode.VELOCITY, 0.001))
        assert rig.state == "ACTIVE"
        assert rig.drives is not None
        rig.drives.topdrive.node.nmt.stop_heartbeat()  # the top drive's heartbeat producer dies
        t0 = time.monotonic()
        while rig.state == "ACTIVE" and time.monotonic() - t0 < 5.0:
            rig.step(1, lambda: rig.hoist(HoistMode.VELOCITY, 0.001))
            time.sleep(0.005)
        assert rig.state == "SAFE_STOP" and "heartbeat:topdrive" in rig.gateway.core.decision.reasons
        assert 0.3 - 0.05 <= time.monotonic() - t0 < 1.5  # its last beat went out up to one 50 ms period before t0
        assert rig.latest_state()["reasons"].count("heartbeat:topdrive") == 1
    finally:
        rig.close()


def test_drive_fault_raises_emcy_in_the_reasons_and_is_reset_only_by_cmd_reset() -> None:
    rig = RigHarness(seed=13, drives="cia402")
    try:
        rig.hoist(HoistMode.VELOCITY, 0.001)
        rig.step(5, lambda: rig.hoist(HoistMode.VELOCITY, 0.001))
        rig.node.rig.trip_drive_fault(hoist=True)
        rig.step(3)
        reasons = rig.gateway.core.decision.reasons
        assert rig.state == "SAFE_STOP" and "emcy:hoist:0x5000" in reasons, reasons
        rig.step(200)  # the safe stop finishes, but the fault stays: no blind fault reset
        assert rig.gateway.drives.snapshot()["hoist"]["state"] == "FAULT"
        assert rig.state == "SAFE_STOP" and rig.node.rig.state.hoist_vel_m_s == 0.0
        rig.reset()
        rig.wait_for(lambda: rig.state == "IDLE", steps=100)
        assert rig.gateway.drives.snapshot()["hoist"]["emcy"] == ""  # the drive sent the EMCY error reset
        rig.wait_drives_ready()
        rig.step(5, lambda: rig.hoist(HoistMode.VELOCITY, 0.001))
        assert rig.state == "ACTIVE" and rig.node.rig.state.hoist_vel_m_s > 0.0
    finally:
        rig.close()


def boot_harness(quirks: dict[str, DriveQuirks], **cia402: object) -> RigHarness:
    # SDO timeout 1 s: a loaded machine must not turn a slow reply into a second boot attempt here
    cfg = cia402_cfg(consumer_heartbeat_ms=5000, heartbeat_timeout_s=5.0, sdo_timeout_s=1.0, **cia402)
    return RigHarness(cfg, seed=14, quirks=quirks, wait_ready=False)


def step_wall(rig: RigHarness, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rig.step(1)
        time.sleep(0.002)


def test_boot_waits_for_a_drive_that_answers_late() -> None:
    rig = boot_harness({"hoist": DriveQuirks(bootup_delay_s=1.0)}, boot_timeout_s=2.0)
    try:
        rig.wait_drives_ready()
        snap = rig.gateway.drives.snapshot()
        assert snap["hoist"]["boot_attempts"] == 1 and snap["hoist"]["booted"]
    finally:
        rig.close()


def test_boot_of_a_silent_drive_fails_by_timeout_and_the_rig_stays_stopped() -> None:
    rig = boot_harness({"topdrive": DriveQuirks(silent=True)}, boot_timeout_s=0.3, boot_retries=2,
                       boot_retry_interval_s=0.2)
    try:
        step_wall(rig, 2.5)
        snap = rig.gateway.drives.snapshot()
        assert not snap["topdrive"]["booted"] and snap["topdrive"]["boot_attempts"] >= 2
        assert "no boot-up message (0x703)" in snap["topdrive"]["boot_error"]
        assert snap["hoist"]["booted"]  # the other drive is not held up
        assert rig.state == "SAFE_STOP" and "boot:topdrive" in rig.gateway.core.decision.reasons
        rig.hoist(HoistMode.VELOCITY, 0.001)
        rig.step(10)
        assert rig.node.rig.state.hoist_vel_m_s == 0.0  # no motion without both drives
    finally:
        rig.close()


def test_boot_error_names_the_refused_object_and_never_hangs() -> None:
    rig = boot_harness({"hoist": DriveQuirks(refuse_index=0x6060)}, boot_retries=1, boot_retry_interval_s=5.0)
    try:
        t0 = time.monotonic()
        while not rig.gateway.drives.snapshot()["hoist"]["boot_error"] and time.monotonic() - t0 < 10.0:
            rig.step(1)
            time.sleep(0.002)
        error = rig.gateway.drives.snapshot()["hoist"]["boot_error"]
        assert "SDO write 0x6060:00" in error and "aborted" in error, error
        while not rig.gateway.drives.snapshot()["topdrive"]["booted"] and time.monotonic() - t0 < 20.0:
            rig.step(1)
            time.sleep(0.002)
        assert rig.gateway.drives.snapshot()["topdrive"]["booted"]  # the other drive boots regardless
        assert not rig.gateway.drives.snapshot()["hoist"]["booted"] and rig.state == "SAFE_STOP"
    finally:
        rig.close()


def test_drive_in_fault_at_boot_stays_faulted_until_cmd_reset() -> None:
    rig = boot_harness({"hoist": DriveQuirks(fault_at_boot=0x3220)})
    try:
        t0 = time.monotonic()
        while rig.gateway.drives.snapshot()["hoist"]["state"] != "FAULT" and time.monotonic() - t0 < 10.0:
            rig.step(1)
            time.sleep(0.002)
        step_wall(rig, 0.3)
        assert rig.gateway.drives.snapshot()["hoist"]["state"] == "FAULT"
        assert "emcy:hoist:0x3220" in rig.gateway.core.decision.reasons and rig.state == "SAFE_STOP"
        assert rig.drives is not None and rig.drives.hoist.state is State402.FAULT
        rig.reset()  # the under-voltage of the quirk is gone: the fault reset clears it
        rig.wait_drives_ready()
    finally:
        rig.close()
