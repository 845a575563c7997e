"""CLI end to end: record (in process, SIGTERM, SIGKILL mid-write), info/recover, export, plot."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgpack
import pytest
import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.cli import main
from gateway.telemetry.reader import read_recording, scan_recording
from gateway.telemetry.recording import RecordingHeader, RecordKind
from gateway.telemetry.writer import RecordingWriter

KEYS = RigKeys("sim0")
WAIT_S = 20.0


def meas_payload(seq: int) -> bytes:
    return Measurement(t=seq * 0.02, seq=seq, wob_kg=25.0 + (seq % 7), hookload_kg=130.0, block_pos_m=seq * 1e-5,
                       hoist_vel_m_s=5e-4, rpm=200.0, torque_nm=3.5, flow_lpm=10.0, on_bottom=True).to_payload()


def wait_for(cond: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


class Publisher:
    """A gateway-like peer: meas every ``period_s`` (bounded count), controller state every 10th."""

    def __init__(self, session: zenoh.Session, period_s: float, count: int) -> None:
        self.meas = session.declare_publisher(KEYS.meas, encoding=ENCODING,
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        self.ctl = session.declare_publisher(KEYS.state_controller, encoding=ENCODING,
                                             congestion_control=zenoh.CongestionControl.BLOCK)
        self.period_s, self.count, self.sent = period_s, count, 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start_when_matched(self) -> Publisher:
        assert wait_for(lambda: self.meas.matching_status.matching), "recorder never subscribed"
        self.thread.start()
        return self

    def _run(self) -> None:
        for seq in range(self.count):
            if self.done.wait(self.period_s):
                return
            self.meas.put(meas_payload(seq))
            if seq % 10 == 0:
                self.ctl.put(pack({"t": seq * 0.02, "seq": seq // 10, "phase": "es", "wob0": 25.0,
                                   "objective": 1.0, "gradients": {"wob": 0.01}}))
            self.sent = seq + 1

    def stop(self) -> None:
        self.done.set()
        self.thread.join(5.0)
        self.meas.undeclare()
        self.ctl.undeclare()


@pytest.fixture
def peer(zenoh_config: Callable[..., zenoh.Config], zenoh_endpoint: str) -> Iterator[tuple[zenoh.Session, str]]:
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as session:
        yield session, zenoh_endpoint


def spawn_recorder(endpoint: str, out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gateway.telemetry", "record", "--out", str(out), "-e", endpoint, "--quiet",
         "--wall-duration", "60", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_record_export_plot_info_in_process(peer, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session, endpoint = peer
    out = tmp_path / "run.rbrec"
    pub = Publisher(session, 0.005, 10_000)
    starter = threading.Thread(target=pub.start_when_matched, daemon=True)
    starter.start()
    try:
        assert main(["record", "--out", str(out), "--wall-duration", "1.5", "-e", endpoint, "--quiet"]) == 0
    finally:
        starter.join(WAIT_S)
        pub.stop()
    stats = json.loads(capsys.readouterr().out)
    assert stats["keys"][KEYS.meas]["samples"] > 20
    assert stats["gaps"] == 0 and stats["bad_payloads"] == 0
    assert scan_recording(out).clean_end

    csv_path = tmp_path / "run.csv"
    assert main(["export", str(out), "--csv", str(csv_path), "--wits"]) == 0
    assert f"{stats['keys'][KEYS.meas]['samples']} rows" in capsys.readouterr().out
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == stats["keys"][KEYS.meas]["samples"]
    assert rows[-1]["WOBA [KDN]"] != "" and rows[-1]["wob0_kg"] == "25.0"

    png = tmp_path / "run.png"
    assert main(["plot", str(out), "--png", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()

    assert main(["info", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["clean_end"] and info["dropped_bytes"] == 0 and info["header"]["rig_id"] == "sim0"


def test_sigterm_closes_the_recording_cleanly(peer, tmp_path: Path) -> None:
    session, endpoint = peer
    out = tmp_path / "term.rbrec"
    proc = spawn_recorder(endpoint, out)
    pub = Publisher(session, 0.002, 20_000)
    try:
        pub.start_when_matched()
        assert wait_for(lambda: pub.sent > 200)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=WAIT_S)
    finally:
        pub.stop()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    stats = json.loads(stdout)
    report = scan_recording(out)
    assert report.clean_end and report.dropped_bytes == 0
    end = list(read_recording(out))[-1]
    assert end.kind is RecordKind.END and msgpack.unpackb(end.payload)["records"] == stats["records"] - 1
    assert stats["gaps"] == 0


def test_sigkill_mid_write_loses_nothing_before_the_torn_record(peer, tmp_path: Path) -> None:
    session, endpoint = peer
    out = tmp_path / "kill.rbrec"
    proc = spawn_recorder(endpoint, out, "--fsync-interval", "0")
    pub = Publisher(session, 0.0005, 50_000)  # as fast as the loop goes: writes are in flight
    try:
        pub.start_when_matched()
        assert wait_for(lambda: out.exists() and out.stat().st_size > 100_000)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=WAIT_S)
    finally:
        pub.stop()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    report = scan_recording(out)
    assert not report.clean_end
    assert report.records > 150
    assert report.dropped_bytes < 1024  # at most one torn frame
    seqs = [msgpack.unpackb(r.payload)["seq"] for r in read_recording(out) if r.key == KEYS.meas]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # nothing lost before the tail

    # Recover from the command line, then append to the same file.
    assert main(["info", str(out), "--recover"]) == 0
    after = scan_recording(out)
    assert after.dropped_bytes == 0 and after.records == report.records
    with RecordingWriter(out, RecordingHeader("sim0", 0.0), append=True) as w:
        w.write(next(iter(read_recording(out))))
    assert scan_recording(out).records == report.records + 1


def test_errors_are_reported_without_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bogus = tmp_path / "bogus.rbrec"
    bogus.write_text("not a recording")
    assert main(["export", str(bogus), "--csv", str(tmp_path / "x.csv")]) == 1
    assert "error:" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.rbrec")]) == 1
    with pytest.raises(SystemExit):
        main(["record", "--rig-id", "bad/id", "--out", str(tmp_path / "r.rbrec")])
    capsys.readouterr()
    assert main(["record", "--out", str(bogus), "--wall-duration", "0.1"]) == 1  # never overwrites by accident
    assert "--append" in capsys.readouterr().err and bogus.read_text() == "not a recording"
