"""WITS-0 feed: record 01 layout and units (pure), and a real TCP client of a real `telemetry wits` process."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.wits import STALE_S, WitsValues, parse_wits0, wits0_record

KEYS = RigKeys("sim0")


def meas_payload(seq: int) -> bytes:
    return Measurement(t=seq * 0.02, seq=seq, wob_kg=25.0, hookload_kg=140.0, block_pos_m=0.61234,
                       hoist_vel_m_s=1e-4, rpm=200.0, torque_nm=3.5, flow_lpm=10.0, on_bottom=True).to_payload()


def test_record_01_layout_and_wits_units() -> None:
    values = {"bit_depth_m": 0.1234, "hole_depth_m": 0.2, "block_pos_m": 0.61234, "rop_m_h": 1.8,
              "hookload_kg": 140.0, "wob_kg": 25.0, "torque_nm": 3.5, "rpm": 200.0}
    data = wits0_record(values, wall_s=1_781_049_600.0, well_id="sim0")  # 2026-06-10 00:00:00 UTC
    lines = data.decode().split("\r\n")
    assert lines[0] == "&&" and lines[-2] == "!!" and lines[-1] == ""
    assert lines[1:4] == ["0101sim0", "0105260610", "0106000000"]
    (record,) = parse_wits0(data)
    assert record["0108"] == "0.1234" and record["0110"] == "0.2000" and record["0112"] == "0.6123"
    assert record["0113"] == "1.8000" and record["0120"] == "200.0"
    assert record["0114"] == "0.13729"  # 140 kg -> 140 * 9.80665 / 10 000 kdaN
    assert record["0116"] == "0.02452" and record["0118"] == "0.003500"  # 3.5 N.m -> kN.m
    # An unknown value is left out, not sent as 0.
    assert "0113" not in parse_wits0(wits0_record({**values, "rop_m_h": None}, 0.0, "x"))[0]


def test_stale_meas_sends_nothing() -> None:
    v = WitsValues()
    assert v.values(0.0) is None
    v.on_meas({"wob_kg": 1.0}, mono_s=10.0)
    v.on_controller({"depth_m": 0.3, "rop_m_h": 2.0})
    assert v.values(10.5)["bit_depth_m"] == 0.3 and v.values(10.5)["rop_m_h"] == 2.0
    assert v.values(10.0 + STALE_S + 0.1) is None


def test_wits_process_feeds_a_tcp_client(zenoh_config, zenoh_endpoint: str, tmp_path: Path) -> None:
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as session:
        meas = session.declare_publisher(KEYS.meas, encoding=ENCODING)
        ctl = session.declare_publisher(KEYS.state_controller, encoding=ENCODING)
        done = threading.Event()

        def publish() -> None:
            for seq in range(2000):
                if done.wait(0.02):
                    return
                meas.put(meas_payload(seq))
                if seq % 5 == 0:
                    ctl.put(pack({"t": seq * 0.02, "seq": seq, "rop_m_h": 1.8, "depth_m": 0.05, "max_depth_m": 0.06}))

        proc = subprocess.Popen([sys.executable, "-m", "gateway.telemetry", "wits", "--listen", "127.0.0.1:0",
                                 "-e", zenoh_endpoint, "--period", "0.2", "--wall-duration", "60"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        thread = threading.Thread(target=publish, daemon=True)
        try:
            line = proc.stderr.readline()
            assert "WITS-0 feed of rig/sim0 on tcp 127.0.0.1:" in line, line + proc.stderr.read()
            port = int(line.rsplit(":", 1)[1])
            thread.start()
            data = b""
            with socket.create_connection(("127.0.0.1", port), timeout=10) as client:
                deadline = time.monotonic() + 20
                while data.count(b"!!\r\n") < 3 and time.monotonic() < deadline:
                    data += client.recv(4096)
            records = parse_wits0(data[data.index(b"&&"):])
            assert len(records) >= 2
            last = records[-1]
            assert last["0101"] == "sim0" and last["0116"] == "0.02452" and last["0118"] == "0.003500"
            assert last["0112"] == "0.6123" and last["0113"] == "1.8000" and last["0108"] == "0.0500"
            assert last["0110"] == "0.0600" and last["0120"] == "200.0" and last["0114"] == "0.13729"
        finally:
            done.set()
            if thread.is_alive():
                thread.join(5)
            proc.terminate()
            proc.wait(timeout=10)
            meas.undeclare()
            ctl.undeclare()
    assert proc.returncode == 0


def test_bad_listen_address_is_one_error_line() -> None:
    done = subprocess.run([sys.executable, "-m", "gateway.telemetry", "wits", "--listen", "nonsense"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert [line for line in done.stderr.splitlines() if line.strip()] == [
        "error: --listen must be HOST:PORT, e.g. 127.0.0.1:7890, got 'nonsense'"]
