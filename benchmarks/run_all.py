"""Run every benchmark in ``benchmarks/`` plus ``python -m gateway bench --json`` and print the README table.

Run: ``.venv/bin/python benchmarks/run_all.py [--quick] [--only NAME ...] [--timeout S]``
(``make benchmarks``). Each benchmark runs as its own subprocess, one after the other (so they
do not load the machine for each other), with a wall-time bound; its full output is echoed
under a heading, then the numbers the README quotes are pulled out of it into one markdown
table, each against the baseline that benchmark measured in the same run. A benchmark that
fails, times out or prints something unexpected gets a "not measured" row instead of a number.

``--quick`` passes small sizes to the benchmarks that take them (a smoke run, not for the README).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
#: Worst-case classic CAN frames per second at 1 Mbit/s (8-byte data, stuffing, inter-frame space).
CAN_LIMIT_FPS = 7400
#: Benchmark scripts that only wrap ``python -m gateway bench`` (run once, through the CLI).
ALIASES = {"gateway_latency.py"}
#: Wall-time bounds above ``--timeout`` for the long benchmarks (es_convergence: 5 seeds x 3 seekers
#: x 4 plants, ~10 min on a quiet 2-core machine).
LONG_TIMEOUTS_S: dict[str, float] = {"es_convergence.py": 3600.0}
#: Extra arguments per benchmark for ``--quick``.
QUICK_ARGS: dict[str, list[str]] = {
    "controller_step_cost.py": ["--steps", "2000"],
    "es_convergence.py": ["--seeds", "1", "--max-s", "6000", "--art3-max-s", "6000"],
    "simrig_rtf.py": ["--rig-seconds", "60"],
    "telemetry_recorder_cost.py": ["--rig-seconds", "300"],
    "lab_optimum.py": ["--seeds", "1"],
    "lockstep_bench.py": ["--duration", "60"],
    "gateway": ["--samples", "100", "--rate-seconds", "0.5"],
}


@dataclass
class Row:
    """One line of the performance table."""

    what: str
    value: str
    baseline: str
    ratio: str


@dataclass
class Run:
    name: str
    argv: list[str]
    returncode: int | None
    stdout: str
    wall_s: float


def run(name: str, argv: list[str], timeout_s: float) -> Run:
    t0 = time.monotonic()
    try:
        proc = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=timeout_s, check=False)
        code, out = proc.returncode, proc.stdout + (f"\n[stderr]\n{proc.stderr[-2000:]}" if proc.returncode else "")
    except subprocess.TimeoutExpired as e:
        code, out = None, f"{e.stdout or ''}\n[timed out after {timeout_s:.0f} s]"
    return Run(name, argv, code, out if isinstance(out, str) else out.decode(), time.monotonic() - t0)


def _num(pattern: str, text: str, group: int = 1) -> float | None:
    m = re.search(pattern, text, re.MULTILINE)
    return float(m.group(group).replace(",", "")) if m else None


def _fmt(x: float | None, unit: str = "", digits: int = 2) -> str:
    return "not measured" if x is None or not math.isfinite(x) else f"{x:,.{digits}f}{unit}"


def _ratio(a: float | None, b: float | None, digits: int = 1) -> str:
    if a is None or b is None or not b or not math.isfinite(a) or not math.isfinite(b):
        return "-"
    return f"{a / b:.{digits}f}x"


# --- extractors: one per benchmark -----------------------------------------------------------
def gateway_rows(r: Run) -> list[Row]:
    try:
        j = json.loads(r.stdout[r.stdout.index("{"): r.stdout.rindex("}") + 1])
    except ValueError:
        return [Row("gateway latency and lossless rate (`gateway bench`)", "not measured", "-", "-")]
    rows = []
    base50, base99 = j.get("baseline_sum_p50_ms"), j.get("baseline_sum_p99_ms")
    for key, label in (("cmd_to_can", "gateway cmd/hoist -> HOIST_CMD on CAN"), ("can_to_meas", "gateway CAN -> meas")):
        p50, p99 = j.get(f"{key}_p50_ms"), j.get(f"{key}_p99_ms")
        rows.append(Row(f"{label}, p50 / p99", f"{_fmt(p50)} / {_fmt(p99)} ms",
                        f"raw Zenoh + raw CAN hop {_fmt(base50)} / {_fmt(base99)} ms",
                        f"{_ratio(p50, base50)} / {_ratio(p99, base99)} the baseline"))
    fps = j.get("max_lossless_fps")
    rows.append(Row("highest loss-free bridged frame rate", _fmt(fps, " frames/s", 0),
                    f"CAN 1 Mbit/s worst case {CAN_LIMIT_FPS:,} frames/s",
                    f"{_ratio(fps, CAN_LIMIT_FPS, 2)} the CAN limit"))
    return rows


def controller_rows(r: Run) -> list[Row]:
    rows = []
    for m in re.finditer(r"^(Wob\S+)\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s*$", r.stdout, re.MULTILINE):
        name, window, step, naive = m.group(1), m.group(2), float(m.group(3)), float(m.group(4))
        rows.append(Row(f"controller step cost, {name} (window {window})", f"{step:.1f} us",
                        f"naive numpy window solve {naive:.1f} us", f"{_ratio(naive, step)} faster"))
    return rows or [Row("controller step cost", "not measured", "-", "-")]


def simrig_rows(r: Run) -> list[Row]:
    base = _num(r"^baseline \(no-op plant\)\s+([\d,]+)", r.stdout)
    target = _num(r"the (\d+)x target", r.stdout)
    rows = []
    for label, pattern in (("simrig real-time factor, physics (LabRig.step)", r"^LabRig\.step \(drilling\)\s+([\d,]+)"),
                           ("simrig real-time factor, CAN node step", r"^SimRigNode\.step[^\d]*([\d,]+)")):
        rtf = _num(pattern, r.stdout)
        rows.append(Row(label, _fmt(rtf, "x real time", 0), f"no-op loop {_fmt(base, 'x', 0)}",
                        f"{_ratio(rtf, target, 2)} the {_fmt(target, 'x', 0)} target" if "physics" in label else "-"))
    return rows


def _mean_finite(values: list[float]) -> tuple[float | None, int]:
    finite = [v for v in values if math.isfinite(v)]
    return (sum(finite) / len(finite) if finite else None), len(values) - len(finite)


def es_rows(r: Run) -> list[Row]:
    rows = []
    num = r"([\d.]+|nan|inf) s \(base\s+([\d.]+) kg\)"
    tail = rf":\s+proposed\s+{num}\s+classical\s+{num}\s+warm\s+{num}"
    plants = (("Article 1 full scale", r"noisy seed \d+" + tail), ("Article 2 lab", r"lab seed \d+" + tail),
              ("Article 3 formation A", r"art3 A seed \d+" + tail), ("Article 3 A -> B", r"art3 AB seed \d+" + tail))
    for plant, pattern in plants:
        runs = [tuple(float(x) for x in m) for m in re.findall(pattern, r.stdout)]
        if not runs:
            rows.append(Row(f"ES convergence, {plant}", "not measured", "-", "-"))
            continue
        n = len(runs)
        proposed, p_miss = _mean_finite([x[0] for x in runs])
        classical, c_miss = _mean_finite([x[2] for x in runs])
        warm, w_miss = _mean_finite([x[4] for x in runs])
        base = "classical ES never" if classical is None else f"classical ES {classical:.0f} s"
        if c_miss:
            base += f" ({c_miss} of {n} runs never reached it)"
        for label, value, miss, how in (("proposed ES", proposed, p_miss, "faster"),
                                        ("proposed ES + warm start", warm, w_miss, "faster")):
            text = "never" if value is None else f"{value:.0f} s rig"
            if miss:
                text += f" ({miss} of {n} never)"
            ratio = "-" if value is None or classical is None else (
                f"{classical / value:.2f}x {how} ({value / classical:.2f}x the time)")
            rows.append(Row(f"ES time to 95 % of the optimum, {plant}, {label} (mean of {n} noisy runs)",
                            text, base, ratio))
    return rows


def recorder_rows(r: Run) -> list[Row]:
    base = _num(r"^baseline: framed write \+ flush\s+([\d.]+)", r.stdout)
    full = _num(r"^recorder path: decode \+ gaps \+ write\s+([\d.]+)", r.stdout)
    return [Row("telemetry recorder cost per sample", _fmt(full, " us"), f"bare framed write {_fmt(base, ' us')}",
                f"{_ratio(full, base)} the baseline")]


def lockstep_rows(r: Run) -> list[Row]:
    pat = r"^{} +rig +([\d.]+) s in +([\d.]+) s wall = +([\d.]+)x real time \(total ([\d.]+) s"
    lock = re.search(pat.format(re.escape("lock-step (max)")), r.stdout, re.MULTILINE)
    free = re.search(pat.format(re.escape("free-running 10x")), r.stdout, re.MULTILINE)
    if not lock or not free:
        return [Row("bench real-time factor, lock-step", "not measured", "-", "-")]
    lrtf, frtf = float(lock.group(3)), float(free.group(3))
    return [Row(f"bench real-time factor, lock-step `--speed max` ({float(lock.group(1)):.0f} s rig in "
                f"{float(lock.group(2)):.0f} s wall, {float(lock.group(4)):.0f} s with start-up)",
                f"{lrtf:.1f}x real time",
                f"free-running 10x bench {frtf:.1f}x ({float(free.group(2)):.0f} s wall)",
                f"{_ratio(lrtf, frtf, 2)} the free-running speed")]


EXTRACTORS: dict[str, Callable[[Run], list[Row]]] = {
    "gateway": gateway_rows,
    "controller_step_cost.py": controller_rows,
    "simrig_rtf.py": simrig_rows,
    "es_convergence.py": es_rows,
    "telemetry_recorder_cost.py": recorder_rows,
    "lockstep_bench.py": lockstep_rows,
}
#: Table order.
ORDER = ("gateway", "controller_step_cost.py", "simrig_rtf.py", "es_convergence.py", "telemetry_recorder_cost.py",
         "lockstep_bench.py")


def format_table(rows: list[Row]) -> str:
    lines = ["| measurement | this run | baseline (same run) | ratio |", "|---|---:|---|---:|"]
    lines += [f"| {r.what} | {r.value} | {r.baseline} | {r.ratio} |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    parser.add_argument("--only", nargs="*", default=None, help="benchmark file names (or 'gateway') to run")
    parser.add_argument("--timeout", type=float, default=600.0, help="wall-time bound per benchmark, s")
    args = parser.parse_args(argv)
    scripts = sorted(p.name for p in HERE.glob("*.py") if p.name != Path(__file__).name and p.name not in ALIASES)
    names = ["gateway", *scripts]
    if args.only:
        names = [n for n in names if n in args.only]
    runs: dict[str, Run] = {}
    for name in names:
        base = [sys.executable, "-m", "gateway", "bench", "--json"] if name == "gateway" else [sys.executable,
                                                                                                str(HERE / name)]
        argv_ = base + (QUICK_ARGS.get(name, []) if args.quick else [])
        print(f"\n## {name}: {' '.join(argv_[1:])}", flush=True)
        runs[name] = r = run(name, argv_, max(args.timeout, LONG_TIMEOUTS_S.get(name, 0.0)))
        print(r.stdout.rstrip())
        print(f"[{name}: exit {r.returncode}, {r.wall_s:.1f} s wall]", flush=True)
    rows: list[Row] = []
    for name in ORDER:
        if name in runs:
            r = runs[name]
            rows += EXTRACTORS[name](r) if r.returncode == 0 else [Row(f"{name}", "not measured (failed)", "-", "-")]
    print("\n## Performance table (this machine, this run)\n")
    print(format_table(rows))
    failed = [n for n, r in runs.items() if r.returncode != 0]
    if failed:
        print(f"\nfailed or timed out: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
