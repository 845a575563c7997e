"""Summary of a bench run from its CSV export: initial vs final ROP, where WOB0 settled, events, faults.

Pure over the exported rows (``python -m gateway.telemetry export``: one row per ``meas``,
merged as-of rig time with the latest ``state/controller``), so a summary can be recomputed from
any run folder. Windows are in rig seconds:

* initial: the adaptation-free excitation period (phase ``excite``) at the starting WOB0;
* final: the last ``FINAL_WINDOW_S`` of ``optimize`` (all of it if shorter).

ROP is the controller's Kalman-filter estimate (what the optimiser saw), in m/h and cm/min.
Constraint events count rising edges of the controller's constraint flags; faults list gateway
state changes into a stop state, controller halts, stalls, e-stops and bad exits of processes.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gateway.contract.states import GatewayState
from gateway.contract.units import CM_MIN_PER_M_H
from simrig.bench_t95 import t95_fields

#: Length of the "final" window at the end of the optimisation, rig seconds.
FINAL_WINDOW_S = 60.0
#: Gateway states that are faults when entered.
STOP_STATES = frozenset({GatewayState.SAFE_STOP, GatewayState.ESTOP, GatewayState.LINK_LOST})
#: Controller flags (CSV columns) whose rising edges count as constraint events.
CONSTRAINT_FLAGS = ("predictive_active", "reactive_active", "apriori_active", "rop_limit_active")


def _num(text: str | None) -> float | None:
    if text is None or text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _flag(text: str | None) -> bool:
    return text in ("1", "True", "true")


@dataclass
class _Scan:
    """What one pass over the CSV collects (rows as (t, controller fields))."""

    ctl: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    meas_t: list[float] = field(default_factory=list)
    max_torque_nm: float = 0.0
    gateway_states: list[tuple[float, str]] = field(default_factory=list)
    stall_t: float | None = None
    estop_t: float | None = None


def _scan(csv_path: str | os.PathLike[str]) -> _Scan:
    scan = _Scan()
    last_state = ""
    with open(csv_path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            t = _num(row.get("t"))
            if t is None:
                continue
            scan.meas_t.append(t)
            torque = _num(row.get("torque_nm"))
            if torque is not None:
                scan.max_torque_nm = max(scan.max_torque_nm, torque)
            state = row.get("state") or ""
            if state and state != last_state:
                scan.gateway_states.append((t, state))
                last_state = state
            if _flag(row.get("stall")) and scan.stall_t is None:
                scan.stall_t = t
            if _flag(row.get("estop")) and scan.estop_t is None:
                scan.estop_t = t
            if row.get("phase"):
                ctl: dict[str, Any] = {
                    "phase": row["phase"],
                    "reason": row.get("ctl_reason", ""),
                    "rop_m_h": _num(row.get("rop_m_h")),
                    "wob0_kg": _num(row.get("wob0_kg")),
                    "rpm0": _num(row.get("rpm0")),
                    "max_depth_m": _num(row.get("ctl_max_depth_m")),
                }
                for flag in CONSTRAINT_FLAGS:
                    ctl[flag] = _flag(row.get(f"ctl_{flag}"))
                scan.ctl.append((t, ctl))
    return scan


def _mean(values: Iterable[float]) -> float | None:
    vals = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return sum(vals) / len(vals) if vals else None


def _in_phase(ctl: list[tuple[float, dict[str, Any]]], phase: str) -> list[tuple[float, dict[str, Any]]]:
    return [(t, o) for t, o in ctl if o.get("phase") == phase]


def _rounded(x: float | None, digits: int = 3) -> float | None:
    return None if x is None else round(x, digits)


def summarize(csv_path: str | os.PathLike[str], meta: dict[str, Any] | None = None,
              process_faults: Iterable[str] = ()) -> dict[str, Any]:
    """The summary map of an exported run (``meta`` is copied in: options, exit codes, ...)."""
    scan = _scan(csv_path)
    ctl = scan.ctl
    excite = _in_phase(ctl, "excite")
    optimize = _in_phase(ctl, "optimize")
    final: list[tuple[float, dict[str, Any]]] = []
    if optimize:
        end = optimize[-1][0]
        final = [(t, o) for t, o in optimize if t >= end - FINAL_WINDOW_S]
    rop_initial = _mean(o.get("rop_m_h") for _, o in excite)
    rop_final = _mean(o.get("rop_m_h") for _, o in final)
    wob0_initial = excite[0][1].get("wob0_kg") if excite else (ctl[0][1].get("wob0_kg") if ctl else None)
    wob0_final = optimize[-1][1].get("wob0_kg") if optimize else None

    phases: dict[str, float] = {}
    for t, o in ctl:
        phase = o.get("phase")
        if isinstance(phase, str) and phase not in phases:
            phases[phase] = round(t, 2)

    events: dict[str, int] = {}
    for flag in CONSTRAINT_FLAGS:
        edges, prev = 0, False
        for _, o in ctl:
            now = o.get(flag) is True
            edges += int(now and not prev)
            prev = now
        events[flag] = edges

    faults: list[str] = []
    # Gateway stops count while the controller was in charge: from its first commanding phase
    # until DONE (before, the drives may time out while the gateway starts; after, the
    # controller stops commanding on purpose and the gateway's watchdog holds the rig).
    active = [t for t, o in ctl if o.get("phase") not in ("wait_gateway", "done")]
    done = [t for t, o in ctl if o.get("phase") == "done"]
    t_from = active[0] if active else math.inf
    t_to = done[0] if done else math.inf
    for t, state in scan.gateway_states:
        if state in STOP_STATES and t_from <= t < t_to:
            faults.append(f"gateway {state} at t={t:.1f} s")
    prev_phase = ""
    for t, o in ctl:
        phase = o.get("phase")
        if phase == "halted" and prev_phase != "halted":
            faults.append(f"controller halted at t={t:.1f} s: {o.get('reason', '')}")
        prev_phase = phase if isinstance(phase, str) else prev_phase
    if scan.stall_t is not None:
        faults.append(f"top drive stall at t={scan.stall_t:.1f} s")
    if scan.estop_t is not None:
        faults.append(f"e-stop at t={scan.estop_t:.1f} s")
    faults.extend(process_faults)
    if not scan.meas_t:
        faults.append("no measurements recorded")

    last = ctl[-1][1] if ctl else {}
    gain = None
    if rop_initial and rop_final is not None and rop_initial > 0:
        gain = 100.0 * (rop_final / rop_initial - 1.0)
    return {
        "rop_initial_m_h": _rounded(rop_initial, 4),
        "rop_final_m_h": _rounded(rop_final, 4),
        "rop_initial_cm_min": _rounded(rop_initial * CM_MIN_PER_M_H if rop_initial is not None else None),
        "rop_final_cm_min": _rounded(rop_final * CM_MIN_PER_M_H if rop_final is not None else None),
        "rop_change_percent": _rounded(gain, 1),
        "wob0_initial_kg": _rounded(wob0_initial),
        "wob0_final_kg": _rounded(wob0_final),
        "max_depth_m": _rounded(last.get("max_depth_m")),
        "final_phase": last.get("phase"),
        "final_reason": last.get("reason"),
        "rig_time_s": _rounded(scan.meas_t[-1] - scan.meas_t[0] if scan.meas_t else 0.0, 2),
        "phases_t_s": phases,
        "constraint_events": events,
        "max_torque_nm": _rounded(scan.max_torque_nm),
        "meas_samples": len(scan.meas_t),
        "controller_rows": len(ctl),  # meas rows with a controller state (as-of join)
        "faults": faults,
        **t95_fields(ctl, (meta or {}).get("options", {})),
        **({"meta": meta} if meta else {}),
    }


def trim_at_done(csv_path: str | os.PathLike[str]) -> float | None:
    """Cut ``run.csv`` after its first row in phase ``done``; return that row's ``t`` (None: no cut).

    A lock-step run's rows are the same every run up to the controller's DONE; after it the
    controller leaves and the rig runs on until the bench stops the recorder, a wall-time
    matter. So a lock-step run ends at DONE (the recording keeps everything).
    """
    with open(csv_path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or "phase" not in header or "t" not in header:
            return None
        phase_col, t_col = header.index("phase"), header.index("t")
        rows: list[list[str]] = []
        t_done: float | None = None
        for row in reader:
            rows.append(row)
            if len(row) > phase_col and row[phase_col] == "done":
                t_done = _rounded(_num(row[t_col]), 3)
                break
    if t_done is None:
        return None
    tmp = Path(csv_path).with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    tmp.replace(csv_path)
    return t_done


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable summary (summary.txt and the bench's last words)."""

    def num(key: str, unit: str) -> str:
        value = summary.get(key)
        return "n/a" if value is None else f"{value:g} {unit}"

    lines = [
        f"final phase      {summary.get('final_phase')} ({summary.get('final_reason') or ''})",
        f"rig time         {num('rig_time_s', 's')}, depth drilled {num('max_depth_m', 'm')}",
        f"ROP initial      {num('rop_initial_cm_min', 'cm/min')} ({num('rop_initial_m_h', 'm/h')})",
        f"ROP final        {num('rop_final_cm_min', 'cm/min')} ({num('rop_final_m_h', 'm/h')}), "
        f"change {num('rop_change_percent', '%')}",
        f"WOB0             {num('wob0_initial_kg', 'kg')} -> {num('wob0_final_kg', 'kg')}",
        f"max torque       {num('max_torque_nm', 'N.m')}",
        f"optimum (model)  WOB0 {num('optimum_wob0_kg', 'kg')}"
        + (f", RPM0 {num('optimum_rpm0', 'rpm')}" if "optimum_rpm0" in summary else "")
        + f", objective {num('optimum_objective', '')}; final {num('final_objective', '')}"
        + f" ({num('objective_gap_percent', '%')} off); t95 {num('t95_s', 's')} from optimize"
        + f" ({num('t95_excite_s', 's')} from excite)",
        "phases (t, s)    " + ", ".join(f"{k} {v:g}" for k, v in summary.get("phases_t_s", {}).items()),
        "constraint edges " + ", ".join(f"{k} {v}" for k, v in summary.get("constraint_events", {}).items()),
    ]
    faults = summary.get("faults") or []
    lines.append("faults           " + ("none" if not faults else f"{len(faults)}"))
    lines.extend(f"  - {f}" for f in faults)
    return "\n".join(lines) + "\n"


def write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    """``summary.json`` and ``summary.txt`` in ``run_dir``."""
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    (run_dir / "summary.txt").write_text(format_summary(summary))
