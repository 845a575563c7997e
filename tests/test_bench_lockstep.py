"""The lock-step bench: same options and seed -> same run; a killed controller -> SAFE_STOP in rig time."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest
from conftest import free_port

from gateway.telemetry.reader import read_recording


def _bench(out: Path, port: int, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "simrig", "bench", "--lockstep", "--no-web", "--out", str(out),
           "--endpoint", f"tcp/127.0.0.1:{port}", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)


def _only_run(out: Path) -> Path:
    dirs = sorted(out.iterdir())
    assert len(dirs) == 1, dirs
    return dirs[0]


def _numeric_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header and rows without wall-clock columns (none today; the issue excludes them)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, name in enumerate(rows[0]) if "wall" not in name]
    return [rows[0][i] for i in keep], [[r[i] for i in keep] for r in rows[1:]]


def _comparable(summary: dict[str, Any]) -> dict[str, Any]:
    meta = dict(summary.pop("meta"))
    options = {k: v for k, v in meta["options"].items() if k not in ("endpoint", "out_dir")}
    return {**summary, "options": options, "exit_codes": meta["exit_codes"]}


@pytest.mark.slow
def test_two_lockstep_runs_with_the_same_seed_are_identical(tmp_path: Path) -> None:
    # Both at once: each is a function of its options and seed, whatever the other one costs.
    procs = [(tmp_path / f"runs{n}", _bench(tmp_path / f"runs{n}", free_port(), "--seed", "3", "--duration", "4"))
             for n in range(2)]
    runs = []
    for out, proc in procs:
        text = proc.communicate(timeout=110)[0].decode(errors="replace")
        assert "lock-step, speed max" in text
        runs.append(_only_run(out))
    (head_a, rows_a), (head_b, rows_b) = (_numeric_rows(r / "run.csv") for r in runs)
    assert head_a == head_b and len(rows_a) > 200  # 4 s of rig time at 50 Hz (and the tare, the tag)
    assert rows_a == rows_b
    a, b = (json.loads((r / "summary.json").read_text()) for r in runs)
    assert a["meta"]["trimmed_at_t_s"] == pytest.approx(a["phases_t_s"]["done"])  # run.csv ends at DONE
    assert _comparable(a) == _comparable(b)
    assert a["faults"] == [] and {"tare", "tag_bottom", "done"} <= set(a["phases_t_s"])
    config = (runs[0] / "gateway.toml").read_text()  # the rig's real timeouts, not stretched
    assert "watchdog_s = 0.5\n" in config and "command_ttl_s = 0.25\n" in config


def _controller_pid(port: int) -> int | None:
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"controller" in cmdline and f"tcp/127.0.0.1:{port}".encode() in cmdline:
            return int(entry.name)
    return None


@pytest.mark.slow
def test_killing_the_controller_in_lockstep_safe_stops_within_the_watchdog_in_rig_time(tmp_path: Path) -> None:
    out, port = tmp_path / "runs", free_port()
    proc = _bench(out, port, "--duration", "120")
    try:
        deadline = time.monotonic() + 60
        log: Path | None = None
        for _ in range(600):  # bounded: until the controller commands the rig (tagging bottom)
            if time.monotonic() > deadline:
                break
            logs = list(out.glob("*/controller.log")) if out.exists() else []
            if logs and b"TAG_BOTTOM" in logs[0].read_bytes():
                log = logs[0]
                break
            time.sleep(0.1)
        assert log is not None, "the controller never started tagging"
        pid = _controller_pid(port)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    run = log.parent
    last_cmd_t, stop_t = None, None
    for record in read_recording(run / "recording.mcap"):
        if not record.payload:
            continue
        key = str(record.key)
        if key.endswith("/cmd/hoist"):
            last_cmd_t = msgpack.unpackb(record.payload)["t"]
        elif key.endswith("/meas") and last_cmd_t is not None and stop_t is None:
            meas = msgpack.unpackb(record.payload)
            if meas["state"] == "SAFE_STOP" and meas["t"] > last_cmd_t:
                stop_t = meas["t"]
    assert last_cmd_t is not None and stop_t is not None
    # the rig's 0.5 s watchdog (it trips one cycle early), in rig time, not stretched
    assert 0.4 < stop_t - last_cmd_t <= 0.5 + 0.02
    summary = json.loads((run / "summary.json").read_text())
    assert any(f.startswith("gateway SAFE_STOP") for f in summary["faults"]), summary["faults"]
    assert any("controller exited with -9" in f for f in summary["faults"]), summary["faults"]


@pytest.mark.slow
def test_sweep_runs_the_grid_and_writes_table_and_plot(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "simrig", "sweep", "--seed", "1,2", "--duration", "3", "--jobs", "2",
           "--out", str(tmp_path)]
    result = subprocess.run(cmd, capture_output=True, timeout=115, check=False)
    out = result.stdout.decode(errors="replace")
    assert result.returncode == 0, out[-2000:] + result.stderr.decode(errors="replace")[-2000:]
    assert "2/2 runs done" in out and "left" in out  # the progress line
    (sweep,) = (tmp_path / "sweeps").iterdir()
    with open(sweep / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["seed"] for r in rows] == ["1", "2"]
    assert all(r["final_phase"] == "done" and r["faults"] == "0" and Path(r["run_dir"]).is_dir() for r in rows)
    assert (sweep / "sweep.md").read_text().startswith("| run | seed | final_phase")
    assert (sweep / "sweep.png").stat().st_size > 10_000
