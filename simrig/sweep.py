"""``python -m simrig sweep``: lock-step benches over a grid of options, side by side.

Every option that takes a comma-separated list is an axis of the grid (``--wob0 15,25,35
--formation A,AB --seed 1,2,3`` is 18 runs); ``--set NAME=V1,V2`` is an axis over a seeker
config field (``gain``, ``mu``, ``amplitude_kg``, ``period_s``, ... of ``[seeker.overrides]``,
see ``deploy/rig/controller.toml``). The runs are ordinary lock-step benches
(:func:`simrig.bench.run_bench`), as many at once as ``--jobs`` (default: the number of cores),
each with its own CAN server and Zenoh endpoint on loopback. Lock-step makes each run a
function of its options and seed, so runs compare without repeats.

The sweep folder (``--out``/``sweeps/<UTC timestamp>``) holds ``runs/<one bench folder per run>``,
``sweep.csv`` (one row per run: its options, then the summary figures), ``sweep.md`` (the same
as a markdown table) and ``sweep.png`` (ROP and WOB0 over rig time, one line per run). A progress
line shows runs done / total and the time left (from the mean wall time of the finished runs).
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import math
import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

from gateway.contract.errors import ConfigError
from simrig.bench import BenchOptions, free_port, make_run_dir, run_bench
from simrig.lockstep import parse_speed

#: Summary figures copied into sweep.csv, in order.
FIGURES = ("final_phase", "rop_initial_m_h", "rop_final_m_h", "rop_change_percent", "wob0_initial_kg",
           "wob0_final_kg", "max_depth_m", "max_torque_nm", "rig_time_s")
#: Grid axes: option name -> (BenchOptions field, parser of one value).
AXES: dict[str, tuple[str, Any]] = {
    "formation": ("formation", str.upper),
    "founder": ("founder", None),  # on/off
    "seeker": ("seeker", str),
    "wob0": ("wob0_kg", float),
    "rpm": ("rpm", float),
    "torque_limit": ("torque_limit_nm", float),
    "seed": ("seed", int),
}
CM_MIN_PER_M_H = 100.0 / 60.0


def _onoff(text: str) -> bool:
    value = text.strip().lower()
    if value in ("on", "true", "yes", "1"):
        return True
    if value in ("off", "false", "no", "0"):
        return False
    raise ConfigError(f"--founder takes on/off values, got {text!r}")


def _values(name: str, text: str, parse: Any) -> list[Any]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise ConfigError(f"--{name.replace('_', '-')}: no values in {text!r}")
    try:
        return [parse(item) for item in items]
    except ValueError as e:
        raise ConfigError(f"--{name.replace('_', '-')}: {e}") from None


@dataclass(frozen=True)
class SweepRun:
    """One point of the grid."""

    index: int
    axes: dict[str, Any]  # the grid values of this run, by option name
    overrides: dict[str, float]  # seeker config fields (--set)


def expand_grid(ns: argparse.Namespace) -> list[SweepRun]:
    """Every combination of the list-valued options, in option order (last option varies fastest)."""
    axes: list[tuple[str, list[Any]]] = []
    for name, (_, parse) in AXES.items():
        text = getattr(ns, name)
        if text is None:
            continue
        axes.append((name, _values(name, text, _onoff if name == "founder" else parse)))
    for spec in ns.set or []:
        key, sep, text = spec.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set takes NAME=V1,V2,..., got {spec!r}")
        axes.append((f"set:{key.strip()}", _values("set", text, float)))
    names = [name for name, _ in axes]
    runs = []
    for i, combo in enumerate(itertools.product(*(values for _, values in axes))):
        point = dict(zip(names, combo, strict=True))
        overrides = {k[4:]: v for k, v in point.items() if k.startswith("set:")}
        runs.append(SweepRun(i, {k: v for k, v in point.items() if not k.startswith("set:")}, overrides))
    return runs


def bench_options(run: SweepRun, base: BenchOptions, runs_dir: Path) -> BenchOptions:
    """The lock-step bench of one grid point (own endpoint; seeker overrides as a controller TOML)."""
    # No live dashboard: runs side by side would fight over its port.
    opts = replace(base, out_dir=runs_dir, endpoint=f"tcp/127.0.0.1:{free_port()}", lockstep=True,
                   extra_controller_args=list(base.extra_controller_args), web=None)
    for name, value in run.axes.items():
        opts = replace(opts, **{AXES[name][0]: value})
    if run.overrides:
        toml = runs_dir / f"controller-{run.index:03d}.toml"
        toml.write_text("# written by simrig sweep\n[seeker.overrides]\n"
                        + "".join(f"{k} = {v!r}\n" for k, v in run.overrides.items()))
        opts.extra_controller_args += ["--config", str(toml)]
    return opts


def _row(run: SweepRun, summary: dict[str, Any], run_dir: Path | None, wall_s: float) -> dict[str, Any]:
    row: dict[str, Any] = {"run": run.index}
    row.update(run.axes)
    row.update({f"set:{k}": v for k, v in run.overrides.items()})
    for key in FIGURES:
        row[key] = summary.get(key)
    row["faults"] = len(summary.get("faults") or [])
    row["wall_s"] = round(wall_s, 1)
    row["run_dir"] = str(run_dir) if run_dir is not None else ""
    return row


def write_table(rows: list[dict[str, Any]], csv_path: Path, md_path: Path) -> None:
    """``sweep.csv`` and ``sweep.md`` (same columns, rows in grid order)."""
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)
    shown = [c for c in columns if c != "run_dir"]

    def cell(v: Any) -> str:
        if v is None:
            return "-"
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(cell(row.get(c)) for c in shown) + " |" for row in rows]
    md_path.write_text("\n".join(lines) + "\n")


def write_plot(rows: list[dict[str, Any]], png: Path) -> bool:
    """``sweep.png``: ROP (cm/min) and WOB0 (kg) vs rig time, one line per run. False if no data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_rop, ax_wob) = plt.subplots(2, 1, sharex=True, figsize=(10, 7))
    drawn = 0
    for row in rows:
        csv_path = Path(row["run_dir"]) / "run.csv" if row["run_dir"] else None
        if csv_path is None or not csv_path.exists():
            continue
        t, rop, wob0 = _series(csv_path)
        if not t:
            continue
        label = ", ".join(f"{k}={v}" for k, v in row.items()
                          if k not in ("run", "run_dir", "wall_s", "faults", *FIGURES)) or f"run {row['run']}"
        ax_rop.plot(t, [r * CM_MIN_PER_M_H if r is not None else math.nan for r in rop], label=label, lw=1)
        ax_wob.plot(t, [w if w is not None else math.nan for w in wob0], label=label, lw=1)
        drawn += 1
    ax_rop.set_ylabel("ROP (cm/min, Kalman)")
    ax_wob.set_ylabel("WOB0 (kg)")
    ax_wob.set_xlabel("rig time (s)")
    for ax in (ax_rop, ax_wob):
        ax.grid(True, alpha=0.3)
    if drawn:
        ax_rop.legend(fontsize=7, loc="best")
    fig.suptitle(f"simrig sweep: {drawn} lock-step runs")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return drawn > 0


def _series(csv_path: Path) -> tuple[list[float], list[float | None], list[float | None]]:
    def num(text: str | None) -> float | None:
        try:
            return float(text) if text not in (None, "") else None
        except ValueError:
            return None

    t: list[float] = []
    rop: list[float | None] = []
    wob0: list[float | None] = []
    with open(csv_path, newline="", encoding="utf-8") as f:
        for i, row in enumerate(csv.DictReader(f)):
            if i % 10:  # 5 Hz of rig time is plenty for a comparison plot
                continue
            tv = num(row.get("t"))
            if tv is None:
                continue
            t.append(tv)
            rop.append(num(row.get("rop_m_h")))
            wob0.append(num(row.get("wob0_kg")))
    return t, rop, wob0


def _progress(out: TextIO, done: int, total: int, running: int, walls: list[float], jobs: int, t0: float) -> None:
    if walls:
        left_s = math.ceil((total - done) / max(1, jobs)) * (sum(walls) / len(walls))
        left = f"~{int(left_s // 60)}m{int(left_s % 60):02d}s left"
    else:
        left = "time left: after the first run"
    out.write(f"\rsweep: {done}/{total} runs done, {running} running, {time.monotonic() - t0:.0f} s so far, {left}   ")
    out.flush()


def run_sweep(runs: Sequence[SweepRun], base: BenchOptions, out_dir: Path, jobs: int, out: TextIO,
              stop: threading.Event | None = None) -> Path:
    """Run the grid; return the sweep folder."""
    stop = stop or threading.Event()
    sweep_dir = make_run_dir(out_dir / "sweeps")
    runs_dir = sweep_dir / "runs"
    runs_dir.mkdir()
    out.write(f"sweep: {len(runs)} lock-step runs, {jobs} at once, in {sweep_dir}\n")
    rows: dict[int, dict[str, Any]] = {}
    walls: list[float] = []
    t0 = time.monotonic()
    lock = threading.Lock()

    def one(run: SweepRun) -> None:
        started = time.monotonic()
        if stop.is_set():
            rows[run.index] = _row(run, {"faults": ["not run: sweep stopped"]}, None, 0.0)
            return
        try:
            opts = bench_options(run, base, runs_dir)
            result = run_bench(opts, io.StringIO(), stop)
            summary, run_dir = result.summary, result.run_dir
        except Exception as e:  # one bad run must not end the sweep: its row says why
            summary, run_dir = {"faults": [f"bench failed: {type(e).__name__}: {e}"]}, None
        wall = time.monotonic() - started
        with lock:
            rows[run.index] = _row(run, summary, run_dir, wall)
            walls.append(wall)

    with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="sweep") as pool:
        futures: list[Future[None]] = [pool.submit(one, run) for run in runs]
        while True:
            finished = sum(f.done() for f in futures)
            with lock:
                _progress(out, finished, len(runs), min(jobs, len(runs) - finished), list(walls), jobs, t0)
            if finished == len(futures):
                break
            time.sleep(1.0)
        for f in futures:
            f.result()
    ordered = [rows[i] for i in sorted(rows)]
    write_table(ordered, sweep_dir / "sweep.csv", sweep_dir / "sweep.md")
    plotted = write_plot(ordered, sweep_dir / "sweep.png")
    out.write(f"\nsweep: done in {time.monotonic() - t0:.0f} s; sweep.csv, sweep.md"
              f"{', sweep.png' if plotted else ' (no run had data to plot)'} in {sweep_dir}\n")
    out.write((sweep_dir / "sweep.md").read_text())
    out.flush()
    return sweep_dir


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sweep`` on the simrig command line."""
    d = BenchOptions()
    p = subparsers.add_parser("sweep", help="lock-step benches over a grid of options: sweep.csv, table, plot",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--formation", default=None, metavar="A,B,AB", help="rock(s) (default A)")
    p.add_argument("--founder", default=None, metavar="on,off", help="founder layer on and/or off (default on)")
    p.add_argument("--seeker", default=None, metavar="wob,wob_rpm", help="seeker(s) (default wob)")
    p.add_argument("--wob0", default=None, metavar="KG,...", help=f"starting WOB0(s) (default {d.wob0_kg:g})")
    p.add_argument("--rpm", default=None, metavar="RPM,...", help=f"RPM / RPM0 (default {d.rpm:g})")
    p.add_argument("--torque-limit", default=None, metavar="NM,...", help="seeker torque constraint(s)")
    p.add_argument("--seed", default=None, metavar="N,...", help="sensor-noise seed(s) (default 0)")
    p.add_argument("--set", action="append", default=None, metavar="NAME=V1,V2",
                   help="an axis over a seeker config field ([seeker.overrides]: gain, mu, amplitude_kg, "
                        "period_s, ...); repeatable")
    p.add_argument("--duration", type=float, default=d.duration_s, metavar="RIG_S",
                   help=f"rig-time bound of each run (default {d.duration_s:g} s)")
    p.add_argument("--target-depth", type=float, default=d.target_depth_m, metavar="M",
                   help=f"depth below the tag point at which each run stops (default {d.target_depth_m:g} m)")
    p.add_argument("--speed", type=parse_speed, default=None, help="lock-step pace: max (default) or N")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs at once (default: cores)")
    p.add_argument("--out", type=Path, default=d.out_dir, help="folder for the sweep folder (default runs)")
    p.set_defaults(func=sweep_command)
    return p


def sweep_command(ns: argparse.Namespace) -> int:
    """``simrig sweep``: 0 when every run finished DONE without faults, else 1."""
    import signal
    import sys

    if ns.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {ns.jobs}")
    if not ns.duration > 0:
        raise ConfigError(f"--duration must be > 0 rig seconds, got {ns.duration}")
    runs = expand_grid(ns)
    base = BenchOptions(duration_s=ns.duration, target_depth_m=ns.target_depth, speed=ns.speed, lockstep=True)
    stop = threading.Event()
    old = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        sweep_dir = run_sweep(runs, base, ns.out, min(ns.jobs, len(runs)), sys.stdout, stop)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    with open(sweep_dir / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return 0 if all(r["final_phase"] == "done" and r["faults"] == "0" for r in rows) else 1
