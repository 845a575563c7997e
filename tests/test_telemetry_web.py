"""Web dashboard: pure frame building, read-only Zenoh side, and Debian's headless chromium on a live
publisher and on a replay (console clean, WOB reading within 1 s, charts hold data, e-stop badge,
"no data" when silent; screenshots saved next to the test output)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cdp_client import Browser, chromium_path
from conftest import free_port

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.dashboard import MAX_ROWS_PER_FRAME, ROW_COLUMNS, DashboardState
from gateway.telemetry.mcap_writer import McapRecordingWriter
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind

KEYS = RigKeys("sim0")
WAIT_S = 30.0


def meas_payload(seq: int, wob_kg: float, estop: bool = False, state: str = "ACTIVE") -> bytes:
    return Measurement(t=seq * 0.02, seq=seq, wob_kg=wob_kg, hookload_kg=100.0 + wob_kg,
                       block_pos_m=0.5 + seq * 2e-5, hoist_vel_m_s=1e-3, rpm=200.0 + 5 * math.sin(seq / 20),
                       torque_nm=3.0 + 0.2 * math.sin(seq / 15), flow_lpm=10.0, on_bottom=True,
                       wob_filt_kg=wob_kg - 0.3, state=state, estop=estop,
                       extra={"torque_filt_nm": 3.0}).to_payload()


def gateway_payload(seq: int, state: str, reasons: list[str]) -> bytes:
    return pack({"t": seq * 0.5, "seq": seq, "state": state, "reasons": reasons, "wob_setpoint_kg": 25.0,
                 "can": {"link_up": True, "channel": "virtual"},
                 "counters": {"frames_rx": 100 * seq, "crc_errors": 0, "commands_rejected": {"stale": 1}}})


def controller_payload(seq: int) -> bytes:
    return pack({"t": seq * 0.1, "seq": seq, "phase": "es", "reason": "seeking", "wob0_kg": 24.0 + 0.01 * seq,
                 "wob_sp_kg": 25.0, "rop_m_h": 1.8, "rpm0": 200.0, "torque_limit_nm": 4.5, "depth_m": 0.05,
                 "predictive_active": False, "reactive_active": seq % 50 > 40, "adapting": True})


# --- pure -----------------------------------------------------------------------------------
def test_frames_thin_rows_but_keep_the_newest_and_join_the_controller() -> None:
    state = DashboardState("sim0")
    state.on_sample("state/controller", {"t": 0.0, "seq": 0, "wob0_kg": 24.0, "torque_limit_nm": 4.5}, 1000.0, 1.0)
    for seq in range(500):  # 10 s of a 10x bench between two frames
        state.on_sample("meas", {"t": seq * 0.02, "seq": seq, "wob_kg": float(seq), "block_pos_m": 0.5 + seq * 1e-4},
                        1000.0 + seq * 0.002, 1.0 + seq * 0.002)
    frame = state.frame(mono_s=2.0, wall_s=1001.0)
    rows = frame["rows"]
    assert len(rows) == MAX_ROWS_PER_FRAME and frame["columns"] == list(ROW_COLUMNS)
    col = {c: i for i, c in enumerate(ROW_COLUMNS)}
    assert rows[-1][col["wob_kg"]] == 499.0  # the reading is current
    assert all(r[col["wob0_kg"]] == 24.0 and r[col["torque_limit_nm"]] == 4.5 for r in rows)
    assert rows[-1][col["rop_block_m_h"]] == pytest.approx(1e-4 / 0.02 * 3600.0)
    assert frame["keys"]["meas"]["latest"]["seq"] == 499 and not frame["keys"]["meas"]["stale"]
    assert state.frame(mono_s=2.0, wall_s=1001.0)["rows"] == []  # rows are sent once
    stale = state.frame(mono_s=10.0, wall_s=1009.0)["keys"]["meas"]
    assert stale["stale"] and stale["age_s"] == pytest.approx(10.0 - (1.0 + 499 * 0.002))


def test_rig_time_going_back_is_counted_as_a_restart_and_bad_payloads_as_bad() -> None:
    state = DashboardState("sim0")
    for t in (100.0, 100.02, 0.0, 0.02):
        state.on_sample("meas", {"t": t, "seq": 1, "wob_kg": 1.0}, 1.0, 1.0)
    state.on_sample("meas", None, 1.0, 1.0)
    frame = state.frame(1.0, 1.0)
    assert frame["restarts"] == 1 and frame["keys"]["meas"]["bad"] == 1 and frame["keys"]["meas"]["count"] == 4


# --- processes --------------------------------------------------------------------------------
def start_web(*zenoh_args: str) -> tuple[subprocess.Popen[str], str]:
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "gateway.telemetry", "web", "--http", f"127.0.0.1:{port}",
                             "--wall-duration", "110", *zenoh_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + WAIT_S
    line = ""
    while time.monotonic() < deadline and "dashboard of" not in line:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            raise AssertionError(f"telemetry web exited with {proc.returncode}: {proc.stderr.read()}")
    assert "dashboard of rig/sim0 at http://127.0.0.1:" in line, line
    return proc, f"http://127.0.0.1:{port}/"


def stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def artifacts_dir(tmp_path: Path) -> Path:
    """Screenshots go to $RIGBUS_TEST_ARTIFACTS (CI uploads it) or the test's tmp dir."""
    out = Path(os.environ.get("RIGBUS_TEST_ARTIFACTS", tmp_path))
    out.mkdir(parents=True, exist_ok=True)
    return out


needs_chromium = pytest.mark.skipif(
    chromium_path() is None,
    reason="Debian's chromium is not installed (as root: apt-get update && apt-get install -y chromium; "
           "`make browser` does it)")


class LiveRig:
    """A gateway-like publisher: meas at 50 Hz, controller state at 10 Hz, gateway state at 2 Hz."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.wob_kg = 20.0
        self.gw_state, self.reasons, self.estop = "ACTIVE", [], False
        self.running = threading.Event()
        self.done = threading.Event()
        self.pubs = {k: session.declare_publisher(k, encoding=ENCODING) for k in
                     (KEYS.meas, KEYS.state_gateway, KEYS.state_controller)}
        self.token = session.liveliness().declare_token(KEYS.alive_gateway)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        for seq in range(20_000):  # bounded: 400 s at 50 Hz
            if self.done.wait(0.02):
                return
            if not self.running.is_set():
                continue
            wob = self.wob_kg + (0.0 if self.wob_kg > 50 else 0.5 * math.sin(seq / 10))
            self.pubs[KEYS.meas].put(meas_payload(seq, wob, self.estop, self.gw_state))
            if seq % 5 == 0:
                self.pubs[KEYS.state_controller].put(controller_payload(seq // 5))
            if seq % 25 == 0:
                self.pubs[KEYS.state_gateway].put(gateway_payload(seq // 25, self.gw_state, self.reasons))

    def close(self) -> None:
        if self.done.is_set():
            return
        self.done.set()
        self.thread.join(5.0)
        with contextlib.suppress(zenoh.ZError):
            self.token.undeclare()
            for pub in self.pubs.values():
                pub.undeclare()


async def assert_dashboard_basics(page: Any) -> None:
    await page.wait_for("window.rigbus && window.rigbus.state.frames > 0", WAIT_S)
    await page.wait_for("rigbus.charts.wob.data[1].filter(v => v != null).length > 40", WAIT_S)
    for name in ("wob", "rop", "torque", "rpm", "block"):
        assert await page.evaluate(f"rigbus.points('{name}')") > 40, name
    assert await page.evaluate("document.getElementById('chart-wob').classList.contains('nodata')") is False


@needs_chromium
def test_dashboard_in_chromium_on_a_live_publisher(zenoh_config, zenoh_endpoint: str, tmp_path: Path) -> None:
    out = artifacts_dir(tmp_path)
    session = zenoh.open(zenoh_config(listen=[zenoh_endpoint]))
    rig = LiveRig(session)
    web, url = start_web("-e", zenoh_endpoint)
    try:
        async def scenario() -> None:
            nonlocal session, rig
            async with Browser.launch(tmp_path / "chromium") as browser:
                page = await browser.page()
                await page.goto(url)
                await page.wait_for("window.rigbus && window.rigbus.state.frames > 0", WAIT_S)
                # Nothing published yet: the page says so instead of showing zeros.
                assert await page.evaluate("document.getElementById('gw-badge').textContent") == "NO DATA"
                assert await page.evaluate("document.getElementById('wob-value').textContent") == "-"
                assert "no data" in await page.evaluate("document.getElementById('data-status').textContent")
                rig.running.set()
                await assert_dashboard_basics(page)
                assert await page.evaluate("document.getElementById('gw-badge').textContent") == "ACTIVE"
                # A new meas shows in the WOB reading within 1 s.
                rig.wob_kg = 77.7
                took_s = await page.wait_for("document.getElementById('wob-value').textContent === '77.7'", 5.0)
                assert took_s < 1.0, f"WOB reading took {took_s:.2f} s"
                rig.wob_kg = 25.0
                await asyncio.sleep(1.5)
                await page.screenshot(out / "dashboard-live.png")
                # E-stop: the gateway badge turns to ESTOP (red) with its reason.
                rig.gw_state, rig.reasons, rig.estop = "ESTOP", ["estop:cmd"], True
                await page.wait_for("document.getElementById('gw-badge').textContent === 'ESTOP'", 5.0)
                assert await page.evaluate("document.getElementById('gw-badge').className") == "badge bad"
                assert await page.evaluate("document.getElementById('gw-reasons').textContent") == "estop:cmd"
                await page.screenshot(out / "dashboard-estop.png")
                # The gateway process dies (its Zenoh session closes): "no data", not the last values.
                rig.close()
                session.close()
                await page.wait_for("document.getElementById('data-status').textContent.startsWith('no meas')",
                                    10.0)
                assert await page.evaluate("document.getElementById('wob-value').textContent") == "-"
                # A restarted gateway (new session on the same endpoint, seq and rig time from 0):
                # the dashboard's session reconnects and the readings resume.
                session = zenoh.open(zenoh_config(listen=[zenoh_endpoint]))
                rig = LiveRig(session)
                rig.gw_state, rig.wob_kg = "IDLE", 66.6
                rig.running.set()
                await page.wait_for("document.getElementById('wob-value').textContent === '66.6'", WAIT_S)
                await page.wait_for("document.getElementById('gw-badge').textContent === 'IDLE'", 5.0)
                assert "restarted" in await page.evaluate("document.getElementById('restarts').textContent")
                assert page.console_errors == [], page.console_errors

        asyncio.run(scenario())
    finally:
        stop(web)
        rig.close()
        session.close()
    assert (out / "dashboard-live.png").read_bytes()[:4] == b"\x89PNG"


def write_recording(path: Path, seconds: float = 8.0) -> None:
    t0 = 1_700_000_000.0
    n = int(seconds / 0.02)
    with McapRecordingWriter(path, RecordingHeader("sim0", t0)) as w:
        w.write(Record(KEYS.alive_gateway, RecordKind.ALIVE, t0))
        for seq in range(n):
            ts = t0 + 0.01 + seq * 0.02
            estop = seq > n * 3 // 4
            w.write(Record(KEYS.meas, RecordKind.PUT, ts, meas_payload(seq, 22.0 + 3 * math.sin(seq / 25), estop,
                                                                       "ESTOP" if estop else "ACTIVE")))
            if seq % 5 == 0:
                w.write(Record(KEYS.state_controller, RecordKind.PUT, ts + 0.001, controller_payload(seq // 5)))
            if seq % 25 == 0:
                w.write(Record(KEYS.state_gateway, RecordKind.PUT, ts + 0.002,
                               gateway_payload(seq // 25, "ESTOP" if estop else "ACTIVE",
                                               ["estop:cmd"] if estop else [])))


@needs_chromium
def test_dashboard_in_chromium_on_a_replay(tmp_path: Path) -> None:
    out = artifacts_dir(tmp_path)
    rec = tmp_path / "run.mcap"
    write_recording(rec)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    web, url = start_web("-l", endpoint)
    replay = None
    try:
        async def scenario() -> None:
            nonlocal replay
            async with Browser.launch(tmp_path / "chromium") as browser:
                page = await browser.page()
                await page.goto(url)
                await page.wait_for("window.rigbus && window.rigbus.state.frames > 0", WAIT_S)
                replay = subprocess.Popen([sys.executable, "-m", "gateway.telemetry", "replay", str(rec), "-e",
                                           endpoint, "--quiet", "--wait-subscriber", "10"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                await assert_dashboard_basics(page)
                await page.wait_for("document.getElementById('wob-value').textContent !== '-'", 5.0)
                await asyncio.sleep(2.0)  # a few seconds of the run in the charts
                await page.screenshot(out / "dashboard-replay.png")
                await page.wait_for("document.getElementById('gw-badge').textContent === 'ESTOP'", WAIT_S)
                assert page.console_errors == [], page.console_errors

        asyncio.run(scenario())
    finally:
        if replay is not None:
            stop(replay)
        stop(web)
    assert (out / "dashboard-replay.png").read_bytes()[:4] == b"\x89PNG"


def test_dashboard_is_read_only_and_needs_its_extra_named(zenoh_config, zenoh_endpoint: str) -> None:
    """Its Zenoh session publishes nothing and queries nothing, whatever the page does."""
    heard: list[str] = []
    queries: list[str] = []
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as session:
        subs = [session.declare_subscriber("**", lambda s: heard.append(str(s.key_expr))),
                session.declare_queryable("**", lambda q: queries.append(str(q.selector)))]
        web, url = start_web("-e", zenoh_endpoint)
        try:
            import urllib.request

            for path in ("", "api/frame", "healthz", "static/dashboard.js", "static/vendor/uplot/uPlot.iife.min.js"):
                with urllib.request.urlopen(url + path, timeout=10) as resp:
                    assert resp.status == 200, path
            time.sleep(1.0)
        finally:
            stop(web)
            for sub in subs:
                sub.undeclare()
    assert heard == [] and queries == []


def test_a_missing_web_extra_is_one_error_line(monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from gateway.telemetry import web
    from gateway.telemetry.cli import main

    monkeypatch.setattr(web, "web", None)  # what an install without rigbus[web] has
    assert main(["web", "--http", "127.0.0.1:0"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "rigbus[web]" in err[0]
