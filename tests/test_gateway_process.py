"""Cross-process: ``python -m gateway run`` against the simulated rig over python-can-remote.

The client here knows only the Zenoh contract (keys, msgpack payloads): it holds 20 kg WOB at
200 rpm in concrete A, watches ``meas`` at the 50 Hz rig rate, sends malformed commands, stops
commanding (watchdog -> stop lowering, lift off) and exercises the e-stop latch. A second test
kills the python-can-remote server under a running gateway and checks safe stop, reconnect and
recovery. Everything binds 127.0.0.1, every wait is bounded.
"""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest

from gateway.contract.payloads import (
    EstopCommand,
    HoistMode,
    ResetCommand,
    pack,
)
from simrig.node import SimRigNode
from simrig.plant import LabRig
from tests.support.ports import free_port, wait_port
from tests.support.procs import Proc
from tests.support.rig_client import RigClient as Client
from tests.support.rig_client import gateway_args, spawn_python

pytestmark = pytest.mark.slow


def spawn(args: list[str], log: Path) -> Proc:
    return spawn_python(args, log)


def stop(proc: Proc) -> None:
    proc.stop(timeout_s=10.0)


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    return tmp_path


def test_done_when_client_against_simrig_and_gateway_processes(workdir: Path) -> None:
    can_port, z_port = free_port(), free_port()
    can_url = f"ws://127.0.0.1:{can_port}/"
    endpoint = f"tcp/127.0.0.1:{z_port}"
    record = workdir / "gateway.blf"
    sim = spawn(["-m", "simrig", "run", "--serve-can", f"127.0.0.1:{can_port}", "--speed", "2", "--seed", "7"],
                workdir / "simrig.log")
    gw = None
    client = None
    try:
        wait_port(can_port)
        gw = spawn(gateway_args(can_url, endpoint, "--record", str(record)), workdir / "gateway.log")
        wait_port(z_port)
        client = Client(endpoint)
        client.run_until(lambda: len(client.meas) > 25, rig_s=1e9)

        hold = client.drill_and_hold(20.0, 200.0, active_s=16.0)  # tag bottom, then 16 s uninterrupted
        window = [m for m in client.meas if m.t > client.t - 8.0]  # the last 8 s of 16 s uninterrupted
        wob_filt = np.array([m.wob_filt_kg for m in window])
        assert abs(wob_filt - 20.0).max() < 2.0
        assert all(abs(m.rpm - 200.0) < 5.0 for m in window)
        ts = np.array([m.t for m in window])
        assert np.median(np.diff(ts)) == pytest.approx(0.02, abs=1e-6)  # meas at the 50 Hz rig rate
        assert len(window) >= 0.95 * (ts[-1] - ts[0]) / 0.02

        # malformed commands are counted and ignored
        before = client.last_state()["counters"]["commands_rejected_total"]
        for payload in (b"\xc1garbage", pack({"mode": "wob", "seq": 10**9, "t": client.t, "wob_kg": "heavy"}),
                        pack({"mode": "velocity", "seq": 10**9, "t": client.t - 5.0, "velocity_m_s": 0.05})):
            client.put(client.keys.cmd_hoist, payload)
        client.run_until(lambda: client.last_state()["counters"]["commands_rejected_total"] >= before + 3,
                         rig_s=5.0, every=hold)
        assert client.last_state()["state"] == "ACTIVE"

        # stop commanding: the hoist stops lowering within 0.5 s (rig) and lifts off bottom
        hold()
        t_last = client.t
        client.run_until(lambda: client.meas[-1].hoist_vel_m_s <= 0.0, rig_s=2.0)
        stopped = next(m for m in client.meas if m.t > t_last and m.hoist_vel_m_s <= 0.0)
        assert stopped.t - t_last <= 0.5 + 1e-6
        client.run_until(lambda: not client.meas[-1].on_bottom and client.meas[-1].block_pos_m < stopped.block_pos_m
                         - 0.002, rig_s=30.0)
        client.run_until(lambda: client.meas[-1].state == "IDLE" and abs(client.meas[-1].rpm) < 2.0, rig_s=30.0)

        # e-stop latches until a reset
        client.hoist(HoistMode.VELOCITY, -0.001)
        client.run_until(lambda: client.meas[-1].state == "ACTIVE", rig_s=2.0,
                         every=lambda: client.hoist(HoistMode.VELOCITY, -0.001))
        client.seq += 1
        client.put(client.keys.cmd_estop, EstopCommand(True, client.seq, client.t).to_payload())
        client.run_until(lambda: client.meas[-1].state == "ESTOP", rig_s=2.0)
        t_estop = client.t
        client.run_until(lambda: client.t > t_estop + 2.0, rig_s=3.0,
                         every=lambda: client.hoist(HoistMode.VELOCITY, -0.001))
        assert all(m.state == "ESTOP" for m in client.meas if m.t > t_estop + 0.1)
        assert abs(client.meas[-1].hoist_vel_m_s) < 1e-9
        client.seq += 1
        client.put(client.keys.cmd_reset, ResetCommand(client.seq, client.t).to_payload())
        client.run_until(lambda: client.meas[-1].state == "IDLE", rig_s=2.0)
    finally:
        if client is not None:
            client.close()
        if gw is not None:
            stop(gw)
        stop(sim)
    assert gw.returncode == 0, gw.log()[-3000:]
    frames = list(can.BLFReader(str(record)))
    names = {f.arbitration_id for f in frames}
    assert {0x080, 0x100, 0x110, 0x200, 0x210, 0x220} <= names  # received and sent frames recorded


# python-can-remote cannot shut down a client whose server died; its __del__ complains.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_remote_can_server_killed_safe_stop_reconnect_recovery(workdir: Path) -> None:
    can_port, z_port = free_port(), free_port()
    can_url = f"ws://127.0.0.1:{can_port}/"
    endpoint = f"tcp/127.0.0.1:{z_port}"
    channel = f"rigbus-test-{uuid.uuid4().hex[:12]}"
    server_args = ["-m", "can_remote", "-i", "virtual", "-c", channel, "-H", "127.0.0.1", "-p", str(can_port)]
    server = spawn(server_args, workdir / "server1.log")
    gw = client = node_bus = None
    try:
        wait_port(can_port)
        node_bus = can.Bus(interface="remote", channel=can_url)
        node = SimRigNode(node_bus, LabRig(rng=5), speed=2.0)
        gw = spawn(gateway_args(can_url, endpoint), workdir / "gateway.log")
        wait_port(z_port)
        client = Client(endpoint)

        def pace(seconds_wall: float, every: Callable[[], None] | None = None) -> None:
            end = time.monotonic() + seconds_wall
            while time.monotonic() < end:
                node.step()
                if every is not None and node.steps % 5 == 0 and client.meas:
                    every()
                time.sleep(0.01)  # rig speed ~2

        pace(3.0)
        assert client.meas and client.meas[-1].state == "IDLE"
        pace(3.0, lambda: (client.hoist(HoistMode.VELOCITY, 0.002), client.topdrive(100.0)))
        assert client.meas[-1].state == "ACTIVE" and client.meas[-1].hoist_vel_m_s > 0.0

        server.kill()  # the python-can-remote server dies under both nodes (SIGKILL, reaped)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (client.states and client.last_state()["state"] == "LINK_LOST"):
            node.step()  # its sends fail: the rig's own watchdogs stop the drives
            time.sleep(0.01)
        st = client.last_state()
        assert st["state"] == "LINK_LOST" and st["can"]["link_up"] is False
        assert st["can_outages"] and st["can_outages"][-1]["end_s"] is None
        for _ in range(10):  # 0.2 s rig: the drive's own 100 ms comm timeout
            node.step()
        assert node.rig.state.hoist_vel_m_s == 0.0  # ... held the hoist

        server = spawn(server_args, workdir / "server2.log")
        wait_port(can_port)
        with contextlib.suppress(OSError):  # python-can-remote cannot say goodbye to a dead server
            node_bus.shutdown()
        can.BusABC.shutdown(node_bus)  # mark it shut down, so its __del__ does not try again
        node_bus = can.Bus(interface="remote", channel=can_url)
        node.bus = node_bus  # the rig side reconnects (python-can-remote clients never do)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (client.states and client.last_state()["can"]["link_up"]):
            pace(0.1)
        st = client.last_state()
        assert st["can"]["link_up"] is True and st["counters"]["reconnects"] >= 1
        assert st["can_outages"][-1]["end_s"] is not None
        assert st["state"] in ("SAFE_STOP", "IDLE")  # never straight back to ACTIVE
        assert client.meas[-1].state != "ACTIVE"

        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and client.meas[-1].state != "IDLE":
            pace(0.1)
        assert client.meas[-1].state == "IDLE"
        pace(2.0, lambda: (client.hoist(HoistMode.VELOCITY, -0.002), client.topdrive(100.0)))
        assert client.meas[-1].state == "ACTIVE" and client.meas[-1].hoist_vel_m_s < 0.0  # recovered
    finally:
        if client is not None:
            client.close()
        if gw is not None:
            stop(gw)
        if node_bus is not None:
            with contextlib.suppress(OSError, can.CanError):
                node_bus.shutdown()
        stop(server)
