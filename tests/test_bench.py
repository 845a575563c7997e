"""The one-command bench: real processes on loopback, the run folder, the summary, clean shutdown."""

from __future__ import annotations

import asyncio
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import pytest
from cdp_client import check_live_dashboard, chromium_path
from conftest import free_port
from mcap.reader import make_reader

from simrig.bench import BenchOptions, commands, endpoint_port, gateway_config_text
from simrig.bench_summary import format_summary, summarize
from simrig.labconfig import LabRigConfig

REQUIRED = ("rop_initial_m_h", "rop_final_m_h", "wob0_initial_kg", "wob0_final_kg", "faults")


def _bench(tmp_path: Path, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "simrig", "bench", "--out", str(tmp_path / "runs"),
           "--endpoint", f"tcp/127.0.0.1:{free_port()}", "--web", "127.0.0.1:0", *args]
    # Bytes, not text: universal newlines would turn the progress line's \r into \n.
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)


def _processes_mentioning(text: str) -> list[int]:
    """pids whose command line mentions ``text`` (the run folder: every child has it)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            pids.append(int(entry.name))
    return pids


def _run_dir(tmp_path: Path) -> Path:
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 1, dirs
    return dirs[0]


def _dashboard_in_chromium(proc: subprocess.Popen[bytes], tmp_path: Path) -> tuple[bytes, dict | None]:
    """Read the bench's output while it runs; once it prints the dashboard URL, look at the live
    dashboard in headless chromium (if installed). Returns (all output, what the browser saw)."""
    chunks: list[bytes] = []
    reader = threading.Thread(target=lambda: chunks.extend(iter(lambda: proc.stdout.read1(4096), b"")), daemon=True)
    reader.start()
    seen = None
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        text = b"".join(chunks).decode(errors="replace")
        if "bench: live dashboard at " in text:
            url = text.split("bench: live dashboard at ", 1)[1].split()[0]
            if chromium_path() is not None:
                out_dir = Path(os.environ.get("RIGBUS_TEST_ARTIFACTS", tmp_path))
                out_dir.mkdir(parents=True, exist_ok=True)
                seen = asyncio.run(check_live_dashboard(url, tmp_path / "chromium", out_dir / "dashboard-bench.png"))
            break
        time.sleep(0.2)
    proc.wait(timeout=110)
    reader.join(10)
    return b"".join(chunks), seen


@pytest.mark.slow
def test_short_bench_drills_and_writes_the_run_folder(tmp_path: Path) -> None:
    # 100 s of rig time (lock-step: the same run every time): tare, tag (~29 s), ramps, 27 s of
    # EXCITE from 72.5 s, which is what the initial ROP is measured on.
    proc = _bench(tmp_path, "--speed", "10", "--duration", "100")
    raw, seen = _dashboard_in_chromium(proc, tmp_path)
    out = raw.decode()
    if seen is not None:
        # The live dashboard on a real bench: clean console, a WOB reading renewed within 1 s,
        # charts that grow (screenshot dashboard-bench.png next to the test output).
        assert seen["console_errors"] == [], seen["console_errors"]
        assert max(seen["update_gaps_s"]) < 1.0, seen["update_gaps_s"]
        assert seen["points"][1] > seen["points"][0] > 20, seen["points"]
    run = _run_dir(tmp_path)
    for name in ("recording.mcap", "run.csv", "run.png", "summary.json", "summary.txt", "simrig.log",
                 "gateway.log", "controller.log", "recorder.log", "gateway.toml"):
        assert (run / name).stat().st_size > 0, name
    # The recording is MCAP: the mcap library's reader sees JSON channels with JSON Schemas for
    # meas and state/gateway, and every meas seq of the gateway's run.
    with open(run / "recording.mcap", "rb") as f:
        reader = make_reader(f)
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        assert {"rig/sim0/meas", "rig/sim0/state/gateway"} <= set(channels)
        assert channels["rig/sim0/meas"].message_encoding == "json"
        assert reader.get_summary().schemas[channels["rig/sim0/meas"].schema_id].encoding == "jsonschema"
        seqs = [json.loads(m.data)["seq"] for _, _, m in reader.iter_messages(topics=["rig/sim0/meas"])]
    assert len(seqs) > 1000 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    summary = json.loads((run / "summary.json").read_text())
    for key in REQUIRED:
        assert key in summary, key
    assert isinstance(summary["faults"], list)
    assert "\r" in out and "WOB0" in out  # the live progress line
    assert "bench: live dashboard at http://127.0.0.1:" in out
    # The bench must have succeeded: exit 0, the program done, no fault (a failed bench fails this
    # test; on a loaded machine re-run once before concluding anything).
    assert (proc.returncode, summary["final_phase"], summary["faults"]) == (0, "done", []), \
        (proc.returncode, summary["final_phase"], summary["faults"])
    # Tared, tagged, ramped to WOB0 and exciting: the initial ROP is measured.
    assert {"tag_bottom", "ramp_rpm", "ramp_wob", "excite"} <= set(summary["phases_t_s"])
    assert summary["wob0_initial_kg"] == 15.0
    assert summary["rop_initial_m_h"] is not None and 1.0 < summary["rop_initial_m_h"] < 3.0  # ~3 cm/min at 15 kg
    with open(run / "run.csv", newline="") as f:
        header = next(csv.reader(f))
    assert {"t", "wob_kg", "block_pos_m", "phase", "wob0_kg", "rop_m_h"} <= set(header)
    assert _processes_mentioning(str(run)) == []


@pytest.mark.slow
def test_ctrl_c_stops_every_child_and_still_summarises(tmp_path: Path) -> None:
    proc = _bench(tmp_path, "--speed", "10")
    deadline = time.monotonic() + 60
    run: Path | None = None
    for _ in range(300):  # wait (bounded: 60 s, 300 polls) until the controller is up and working
        if time.monotonic() > deadline:
            break
        dirs = list((tmp_path / "runs").glob("*/controller.log")) if (tmp_path / "runs").exists() else []
        if dirs and b"TAG_BOTTOM" in dirs[0].read_bytes():
            run = dirs[0].parent
            break
        time.sleep(0.2)
    assert run is not None, "the controller never started tagging"
    os.killpg(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C reaches the bench's process group
    out = proc.communicate(timeout=90)[0].decode()
    assert "stop requested" in out
    summary = json.loads((run / "summary.json").read_text())
    assert summary["final_phase"] == "done" and summary["final_reason"] == "stop requested"
    assert _processes_mentioning(str(run)) == []


def test_endpoint_in_use_is_refused_before_starting_anything(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        cmd = [sys.executable, "-m", "simrig", "bench", "--out", str(tmp_path / "runs"),
               "--endpoint", f"tcp/127.0.0.1:{port}"]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "already in use" in result.stdout + result.stderr
    run = _run_dir(tmp_path)
    assert not (run / "simrig.log").exists()


def test_bench_endpoint_must_be_loopback_tcp() -> None:
    assert endpoint_port("tcp/127.0.0.1:7447") == 7447
    for bad in ("udp/127.0.0.1:7447", "tcp/0.0.0.0:7447", "tcp/127.0.0.1:x", "tcp/10.0.0.1:7447"):
        with pytest.raises(ValueError):
            endpoint_port(bad)


def test_gateway_config_for_the_bench_scales_rig_time_timeouts() -> None:
    slow = tomllib.loads(gateway_config_text(LabRigConfig(), speed=1.0))
    fast = tomllib.loads(gateway_config_text(LabRigConfig(), speed=10.0))
    assert slow["loadcell"]["tare_kg"] == LabRigConfig().tare_kg
    assert slow["timeouts"]["command_ttl_s"] == 0.25 and slow["timeouts"]["watchdog_s"] == 0.5
    assert fast["timeouts"]["command_ttl_s"] == pytest.approx(1.25)
    assert fast["timeouts"]["command_ttl_s"] <= fast["timeouts"]["watchdog_s"]


def test_commands_use_vcan_or_the_simrigs_remote_server(tmp_path: Path) -> None:
    opts = BenchOptions(torque_limit_nm=4.5, seeker="wob_rpm", formation="AB", founder=False, lockstep=False)
    remote = commands(opts, tmp_path, can_port=12345)
    assert remote["simrig"][3:6] == ["run", "--serve-can", "127.0.0.1:12345"]
    assert remote["gateway"][4:8] == ["-i", "remote", "-c", "ws://127.0.0.1:12345/"]
    assert "--no-founder" in remote["simrig"] and "AB" in remote["simrig"]
    ctl = remote["controller"]
    assert ctl[ctl.index("--torque-limit") + 1] == "4.5" and ctl[ctl.index("--seeker") + 1] == "wob_rpm"
    # The controller waits for an operator; the bench starts it as one would (cmd/program start).
    assert "--start" not in ctl
    program = remote["program"]
    assert program[3:5] == ["program", "start"] and program[program.index("--rig-id") + 1] == opts.rig_id
    assert program[program.index("-e") + 1] == opts.endpoint
    vcan = commands(opts, tmp_path, can_port=None)
    assert ["-i", "socketcan", "-c", "vcan0"] == vcan["simrig"][4:8] == vcan["gateway"][4:8]


def test_lockstep_bench_starts_and_bounds_the_program_in_rig_time(tmp_path: Path) -> None:
    """Lock-step: --start and the rig-time --duration in the controller (an operator's cmd/program
    or the bench's SIGTERM would land at whatever rig time the wall clock says)."""
    cmds = commands(BenchOptions(duration_s=90.0), tmp_path, can_port=12345)
    ctl, sim = cmds["controller"], cmds["simrig"]
    assert "--start" in ctl and ctl[ctl.index("--duration") + 1] == "90.0" and "program" not in cmds
    assert "--lockstep" in sim and sim[sim.index("--speed") + 1] == "max"
    for child in ("gateway", "controller", "recorder"):  # a loaded machine's stall is no lost link
        assert cmds[child][cmds[child].index("--lease-ms") + 1] == "10000"
    real = tomllib.loads(gateway_config_text(LabRigConfig(), speed=float("inf"), lockstep=True))
    assert real["timeouts"] == {"watchdog_s": 0.5, "command_ttl_s": 0.25, "status_timeout_s": 0.1,
                                "future_tolerance_s": 0.1}


def _write_csv(path: Path, rows: list[dict[str, object]]) -> None:
    names = ["t", "state", "torque_nm", "stall", "estop", "phase", "wob0_kg", "rop_m_h", "ctl_reason",
             "ctl_max_depth_m", "ctl_predictive_active", "ctl_reactive_active"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, names)
        w.writeheader()
        for row in rows:
            w.writerow(row)


def test_summary_of_an_exported_run(tmp_path: Path) -> None:
    rows: list[dict[str, object]] = []
    t = 0.0
    plan = ([("wait_gateway", "IDLE", 0.0, 15.0)] * 5 + [("excite", "ACTIVE", 1.8, 15.0)] * 40
            + [("optimize", "ACTIVE", 4.8, 30.0)] * 100 + [("halted", "SAFE_STOP", 0.0, 30.0)] * 5
            + [("done", "SAFE_STOP", 0.0, 30.0)] * 5)
    for i, (phase, state, rop, wob0) in enumerate(plan):
        reactive = phase == "optimize" and (60 <= i < 70 or 100 <= i < 105)
        rows.append({"t": t, "state": state, "torque_nm": 3.0 + (1.0 if reactive else 0.0), "stall": 0, "estop": 0,
                     "phase": phase, "wob0_kg": wob0, "rop_m_h": rop, "ctl_reason": "r" if phase == "halted" else "",
                     "ctl_max_depth_m": 0.1, "ctl_predictive_active": 0, "ctl_reactive_active": int(reactive)})
        t += 1.0
    path = tmp_path / "run.csv"
    _write_csv(path, rows)
    s = summarize(path, meta={"k": 1}, process_faults=["controller exited with 3"])
    assert s["rop_initial_m_h"] == 1.8 and s["rop_final_m_h"] == 4.8
    assert s["rop_change_percent"] == pytest.approx(166.7, abs=0.1)
    assert s["wob0_initial_kg"] == 15.0 and s["wob0_final_kg"] == 30.0
    assert s["constraint_events"]["reactive_active"] == 2
    assert s["max_torque_nm"] == 4.0
    assert s["final_phase"] == "done" and s["meta"] == {"k": 1}
    # One gateway stop while the controller was in charge (the one after DONE is not a fault),
    # one controller halt, and the process fault passed in.
    assert s["faults"] == ["gateway SAFE_STOP at t=145.0 s", "controller halted at t=145.0 s: r",
                           "controller exited with 3"]
    text = format_summary(s)
    assert "15 kg -> 30 kg" in text and "faults           3" in text


def _t95_rows(plan: list[tuple[str, float]]) -> list[dict[str, object]]:
    return [{"t": float(i), "state": "ACTIVE", "torque_nm": 3.0, "stall": 0, "estop": 0, "phase": phase,
             "wob0_kg": wob0, "rop_m_h": 3.0, "ctl_reason": "", "ctl_max_depth_m": 0.1,
             "ctl_predictive_active": 0, "ctl_reactive_active": 0} for i, (phase, wob0) in enumerate(plan)]


def test_summary_t95_counts_from_optimize_until_the_base_stays_near_the_plants_optimum(tmp_path: Path) -> None:
    from controller.reproduce.lab_blocks import lab_j_optimum_kg

    # 40 s excite at 15 kg, then optimize: 20 s at 15 kg, one row at the optimum, back to 15 kg
    # (not "stays"), 29 s more at 15 kg, then at 32.5 kg for good (50 s after optimize started).
    plan = ([("excite", 15.0)] * 40 + [("optimize", 15.0)] * 20 + [("optimize", 32.6)]
            + [("optimize", 15.0)] * 29 + [("optimize", 32.5)] * 60 + [("done", 32.5)] * 3)
    path = tmp_path / "run.csv"
    _write_csv(path, _t95_rows(plan))
    s = summarize(path, meta={"options": {"formation": "A", "founder": True, "seeker": "wob", "rpm": 200.0}})
    assert s["optimum_wob0_kg"] == pytest.approx(lab_j_optimum_kg(), abs=0.05)
    assert s["t95_s"] == 50.0 and s["t95_excite_s"] == 90.0
    assert 0.0 < s["objective_gap_percent"] < 1.0  # ends at 32.5 kg, next to the optimum
    # Never near the optimum: None, not a number.
    _write_csv(path, _t95_rows([("excite", 15.0)] * 5 + [("optimize", 16.0)] * 50))
    s = summarize(path, meta={"options": {"formation": "A", "founder": True, "seeker": "wob", "rpm": 200.0}})
    assert s["t95_s"] is None and s["optimum_wob0_kg"] is not None
    assert s["objective_gap_percent"] > 40.0  # 16 kg: J = 1.6 vs ~4.9 cm/min at the optimum
