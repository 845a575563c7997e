"""simrig across processes over python-can-remote: a client using only python-can + the DBC drives it.

* ``python -m simrig run --serve-can 127.0.0.1:0 --speed 10`` in a subprocess; the test is the
  rig's master on ``can.Bus(interface="remote", channel=url)``, paced by the RIG_CLOCK frames:
  enable, tag the rock, drill at 7 cm/min (WOB ≈ 28 kg, ROP 7 cm/min), lower at 10 cm/min (the
  founder layer caps the bit below that, so WOB climbs until the top drive stalls near 7.2 N·m),
  then go silent and see the hoist hold.
* ``python -m can.logger -i remote`` records the in-process server; ``cantools decode`` reads it.
* A node whose python-can-remote server is killed keeps stepping and counts link errors.
"""

from __future__ import annotations

import contextlib
import os
import re
import select
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from crccheck.crc import Crc8SaeJ1850

from gateway.contract.codec import default_dbc_path
from gateway.contract.errors import ConfigError
from simrig.bitrock import CM_MIN_TO_M_S, M_S_TO_CM_MIN
from simrig.canserver import parse_host_port, start_can_server
from simrig.drive import DriveState, HoistFault, TopdriveFault
from simrig.node import SimRigNode
from simrig.plant import LabRig
from tests.support.ports import free_port

TARE_KG = 30.0  # LabRigConfig default, what the client subtracts
URL_RE = re.compile(r"(ws://127\.0\.0\.1:\d+/)")


def read_line_matching(proc: subprocess.Popen[str], pattern: re.Pattern[str], timeout_s: float = 20.0) -> str:
    """The first stdout line of ``proc`` that matches ``pattern`` (bounded by ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:
            break
        match = pattern.search(line)
        if match:
            return match.group(1)
    raise AssertionError(f"no line matching {pattern.pattern} from {proc.args}")


@pytest.fixture
def simrig_process() -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "simrig", "run", "--serve-can", "127.0.0.1:0", "--speed", "10",
         "--duration", "300", "--formation", "A", "--seed", "4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


class RemoteMaster:
    """A master written with python-can, cantools and the DBC only (not our codec), following
    the rig clock. Counter and CRC-8 SAE J1850 per the DBC's comment, CRC from crccheck."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.db = cantools.database.load_file(str(default_dbc_path()))
        self.counters = {"HOIST_CMD": 0, "TOPDRIVE_CMD": 0}
        self.latest: dict[str, dict[str, float]] = {}
        self.t = 0.0
        self.recoveries = 0
        self._reset_sent = False

    def command(self, velocity_m_s: float, rpm: float, recover: bool = True) -> None:
        """Send both commands. With ``recover``, answer a comm_timeout fault with a reset pulse, as
        a real master does: at ``--speed 10`` the 100 ms rig-time watchdog is 10 ms of wall time,
        which a loaded 2-core machine can exceed now and then."""
        timed_out = any(int(self.latest.get(name, {}).get("fault", 0)) & HoistFault.COMM_TIMEOUT
                        for name in ("HOIST_STATUS", "TOPDRIVE_STATUS"))  # bit 0 in both frames
        reset = recover and timed_out and not self._reset_sent
        self.recoveries += reset
        self._reset_sent = reset
        self._send("HOIST_CMD", {"velocity_setpoint": velocity_m_s, "enable": 1, "reset": int(reset)})
        self._send("TOPDRIVE_CMD", {"rpm_setpoint": rpm, "enable": 1, "reset": int(reset)})

    def _send(self, name: str, signals: dict[str, float]) -> None:
        msg = self.db.get_message_by_name(name)
        counter = self.counters[name]
        self.counters[name] = (counter + 1) % 256
        data = bytearray(msg.encode({**signals, "counter": counter, "crc": 0}))
        data[7] = Crc8SaeJ1850.calc(bytes(data[:7]))
        self.bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))

    def tick(self) -> str:
        """Receive one frame; return its name (RIG_CLOCK updates the rig time)."""
        msg = self.bus.recv(timeout=5.0)
        assert msg is not None, "the rig went silent"
        assert Crc8SaeJ1850.calc(bytes(msg.data[:7])) == msg.data[7]
        frame = self.db.get_message_by_frame_id(msg.arbitration_id)
        signals = frame.decode(msg.data, decode_choices=False)
        self.latest[frame.name] = signals
        if frame.name == "RIG_CLOCK":
            self.t = signals["time"]
        return str(frame.name)

    def wob_kg(self) -> float:
        return self.latest["LOADCELL"]["hookload"] - TARE_KG


def test_client_drives_the_rig_over_serve_can(simrig_process: subprocess.Popen[str]) -> None:
    url = read_line_matching(simrig_process, URL_RE)
    with can.Bus(interface="remote", channel=url) as bus:
        m = RemoteMaster(bus)
        for _ in range(10_000):
            if "LOADCELL" in m.latest:
                break
            m.tick()
        # enable, 200 rpm, approach fast to 1 cm above the rock top of the default rig (0.85 m) ...
        while m.latest.get("HOIST_STATUS", {}).get("position", 0.0) < 0.84:
            assert m.t < 60.0, "the hoist did not approach the rock"
            if m.tick() == "RIG_CLOCK":
                m.command(0.01, 200.0)
        assert m.latest["HOIST_STATUS"]["state"] == DriveState.ENABLED
        assert m.latest["TOPDRIVE_STATUS"]["rpm"] == pytest.approx(200.0, abs=3.0)
        assert m.wob_kg() < 15.0  # off bottom: noise only

        # ... then lower at a constant 7 cm/min onto the rock: WOB rises to ≈ 28 kg and the block
        # advances at 7 cm/min
        t0 = m.t
        ts, pos, wob = [], [], []
        while m.t < t0 + 40.0:
            name = m.tick()
            if name == "RIG_CLOCK":
                m.command(7.0 * CM_MIN_TO_M_S, 200.0)
            elif name == "HOIST_STATUS" and m.t > t0 + 30.0:
                ts.append(m.t)
                pos.append(m.latest["HOIST_STATUS"]["position"])
            elif name == "LOADCELL" and m.t > t0 + 30.0:
                wob.append(m.wob_kg())
        assert statistics.fmean(wob) == pytest.approx(28.0, abs=1.5)
        assert np.polyfit(ts, pos, 1)[0] * M_S_TO_CM_MIN == pytest.approx(7.0, abs=0.3)

        # lower at 10 cm/min: above 7 cm/min the founder layer caps the bit near 8.2 cm/min, so WOB
        # keeps climbing (no equilibrium; without it 34 kg would do) until the top drive stalls
        t1 = m.t
        torque: list[float] = []
        peak_wob = 0.0
        while not int(m.latest["TOPDRIVE_STATUS"]["fault"]) & TopdriveFault.STALL:
            assert m.t < t1 + 60.0, "no stall"
            name = m.tick()
            if name == "RIG_CLOCK":
                m.command(10.0 * CM_MIN_TO_M_S, 200.0)
            elif name == "TOPDRIVE_STATUS":
                torque = [*torque[-24:], m.latest["TOPDRIVE_STATUS"]["torque"]]
            elif name == "LOADCELL":
                peak_wob = max(peak_wob, m.wob_kg())
        assert peak_wob > 45.0
        assert statistics.fmean(torque[:-1]) == pytest.approx(7.2, abs=0.4)  # the half second before the stall
        assert m.latest["TOPDRIVE_STATUS"]["state"] == DriveState.FAULT

        # stop lowering for a second, then go silent: the hoist holds and reports comm_timeout
        t2 = m.t
        while m.t < t2 + 1.0:
            if m.tick() == "RIG_CLOCK":
                m.command(0.0, 0.0, recover=False)  # a reset would also clear the stall
        t_silent = m.t
        while not int(m.latest["HOIST_STATUS"]["fault"]) & HoistFault.COMM_TIMEOUT:
            assert m.t < t_silent + 0.5, "no command timeout"
            m.tick()
        assert m.t - t_silent == pytest.approx(0.12, abs=0.06)
        held = m.latest["HOIST_STATUS"]["position"]
        while m.t < t_silent + 2.0:
            m.tick()
        hoist = m.latest["HOIST_STATUS"]
        assert hoist["state"] == DriveState.FAULT and hoist["velocity"] == 0.0
        assert hoist["position"] == pytest.approx(held, abs=5e-5)
    simrig_process.send_signal(signal.SIGTERM)
    out, err = simrig_process.communicate(timeout=20)
    assert simrig_process.returncode == 0, err
    assert "stopped at rig time" in out and "0 bad frames" in out


def test_can_logger_and_cantools_decode_read_the_served_bus(tmp_path: Path) -> None:
    log_file = tmp_path / "rig.log"
    with start_can_server() as server, can.Bus(interface="virtual", channel=server.channel) as bus:
        node = SimRigNode(bus, LabRig(rng=0), speed=5.0)
        stop = threading.Event()
        runner = threading.Thread(target=node.run, kwargs={"duration_s": 120.0, "stop": stop}, daemon=True)
        logger_proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "can.logger", "-i", "remote", "-c", server.url, "-f", str(log_file)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            read_line_matching(logger_proc, re.compile(r"(Connected to RemoteBus)"))
            runner.start()
            deadline = time.monotonic() + 30.0
            while node.steps < 100 and time.monotonic() < deadline:
                stop.wait(0.02)
            logger_proc.send_signal(signal.SIGINT)  # can.logger stops cleanly and closes the file
            logger_proc.communicate(timeout=20)
        finally:
            stop.set()
            runner.join(timeout=10) if runner.is_alive() else None
            if logger_proc.poll() is None:
                logger_proc.kill()
                logger_proc.wait(timeout=10)
    lines = log_file.read_text().splitlines()
    assert sum(" 080#" in line for line in lines) >= 50  # RIG_CLOCK, candump log format
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", str(default_dbc_path())],
                             input="\n".join(lines[:200]) + "\n", capture_output=True, text=True, timeout=60)
    assert decoded.returncode == 0, decoded.stderr
    for name in ("RIG_CLOCK(", "HOIST_STATUS(", "TOPDRIVE_STATUS(", "LOADCELL(", "INTERLOCKS("):
        assert name in decoded.stdout
    assert "hookload:" in decoded.stdout and "Unknown frame" not in decoded.stdout


def test_node_survives_the_death_of_its_remote_server() -> None:
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"rigbus-{uuid.uuid4().hex[:8]}",
         "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        bus = None
        for _ in range(100):  # the server takes a moment to listen
            try:
                bus = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
                break
            except OSError:
                server.wait(timeout=0.1) if server.poll() is not None else time.sleep(0.1)
        assert bus is not None, "python-can-remote server did not come up"
        node = SimRigNode(bus, LabRig(rng=0))
        for _ in range(20):
            node.step()
        assert node.counters.tx_frames > 0 and node.counters.link_errors == 0
        server.kill()
        server.wait(timeout=10)
        for _ in range(200):
            node.step()  # must not raise
        assert node.counters.link_errors > 0
        assert node.rig_time_s == pytest.approx(220 * node.STEP_S)
        with contextlib.suppress(OSError):  # closing a dead websocket fails in python-can-remote ...
            bus.shutdown()
        can.BusABC.shutdown(bus)  # ... before it marks the bus shut down (else __del__ retries)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(timeout=10)


@pytest.mark.parametrize(("text", "expected"), [("127.0.0.1:0", ("127.0.0.1", 0)), (":7000", ("127.0.0.1", 7000)),
                                                ("7001", ("127.0.0.1", 7001)), ("[::1]:7002", ("::1", 7002))])
def test_parse_host_port(text: str, expected: tuple[str, int]) -> None:
    assert parse_host_port(text) == expected


@pytest.mark.parametrize("text", ["127.0.0.1:x", "127.0.0.1:70000", "host:"])
def test_parse_host_port_rejects_bad_ports(text: str) -> None:
    with pytest.raises(ConfigError, match="(?i)port"):
        parse_host_port(text)


def test_can_server_binds_loopback_and_relays_both_ways() -> None:
    with start_can_server() as server:
        assert re.fullmatch(r"ws://127\.0\.0\.1:\d+/", server.url) and server.port > 0
        with can.Bus(interface="virtual", channel=server.channel) as local, \
                can.Bus(interface="remote", channel=server.url) as remote:
            local.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
            got = remote.recv(timeout=5.0)
            assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
            remote.send(can.Message(arbitration_id=0x321, data=b"\x03", is_extended_id=False))
            back = local.recv(timeout=5.0)
            assert back is not None and back.arbitration_id == 0x321
    server.stop()  # idempotent
    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", server.port), timeout=1.0):
        pass


def test_sigusr1_presses_and_sigusr2_releases_the_estop(simrig_process: subprocess.Popen[str]) -> None:
    url = read_line_matching(simrig_process, URL_RE)
    with can.Bus(interface="remote", channel=url) as bus:
        m = RemoteMaster(bus)

        def until(condition: Callable[[], bool], what: str) -> None:
            for _ in range(100_000):
                if m.tick() == "RIG_CLOCK":
                    m.command(0.0, 0.0, recover=False)
                if "INTERLOCKS" in m.latest and "HOIST_STATUS" in m.latest and condition():
                    return
            raise AssertionError(what)

        until(lambda: m.latest["HOIST_STATUS"]["state"] == DriveState.ENABLED, "hoist enabled")
        simrig_process.send_signal(signal.SIGUSR1)
        until(lambda: m.latest["INTERLOCKS"]["estop"] == 1, "e-stop pressed")
        until(lambda: m.latest["HOIST_STATUS"]["state"] == DriveState.ESTOP, "hoist in ESTOP")
        simrig_process.send_signal(signal.SIGUSR2)
        until(lambda: m.latest["INTERLOCKS"]["estop"] == 0, "e-stop released")
        t_released = m.t
        until(lambda: m.t > t_released + 0.5, "half a second later")
        assert m.latest["HOIST_STATUS"]["state"] == DriveState.ESTOP  # until a reset
