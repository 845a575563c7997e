"""Read a CAN bus log written by ``python -m can.logger -f FILE.log`` (candump format) with the
real DBC, and sum up what it shows about motion: command setpoints and hoist travel."""

from __future__ import annotations

import re
from pathlib import Path

import cantools

from gateway.contract.codec import default_dbc_path

_CANDUMP = re.compile(r"^\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)")


def bus_frames(log_file: Path) -> list[tuple[float, str, dict]]:
    """(wall time, frame name, signals) of every command and hoist-status frame on the logged bus."""
    db = cantools.database.load_file(str(default_dbc_path()))
    wanted = {m.frame_id: m for m in db.messages if m.name in ("HOIST_CMD", "TOPDRIVE_CMD", "HOIST_STATUS")}
    frames = []
    for line in log_file.read_text().splitlines():
        m = _CANDUMP.match(line)
        if m and int(m.group(2), 16) in wanted:
            msg = wanted[int(m.group(2), 16)]
            frames.append((float(m.group(1)), msg.name, msg.decode(bytes.fromhex(m.group(3)), decode_choices=False)))
    return frames


def motion(frames: list[tuple[float, str, dict]], t0: float, t1: float) -> dict:
    """What the bus showed between wall times t0 and t1 (s, the log's clock)."""
    win = [f for f in frames if t0 <= f[0] < t1]
    hoist = [s for _, n, s in win if n == "HOIST_CMD"]
    top = [s for _, n, s in win if n == "TOPDRIVE_CMD"]
    pos = [s["position"] for _, n, s in win if n == "HOIST_STATUS"]
    return {
        "hoist_cmd_frames": len(hoist),
        "hoist_cmd_moving": sum(1 for s in hoist if s["enable"] and abs(s["velocity_setpoint"]) > 1e-6),
        "max_hoist_setpoint_m_s": max((abs(s["velocity_setpoint"]) for s in hoist), default=0.0),
        "topdrive_cmd_frames": len(top),
        "topdrive_cmd_moving": sum(1 for s in top if s["enable"] and abs(s["rpm_setpoint"]) > 0.05),
        "max_rpm_setpoint": max((abs(s["rpm_setpoint"]) for s in top), default=0.0),
        "status_frames": len(pos),
        "hoist_travel_m": (max(pos) - min(pos)) if pos else float("nan"),
    }
