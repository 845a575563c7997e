"""Lock-step bench vs free-running 10x bench: wall time and real-time factor of the default experiment.

Run: ``.venv/bin/python benchmarks/lockstep_bench.py [--duration RIG_S] [--seed N]``
(part of ``make benchmarks``). Runs ``python -m simrig bench`` twice, one after the other, with
the same experiment (the bench defaults, ``--seed``): lock-step as fast as the three processes
answer (``--lockstep --speed max``, the default) and free-running at 10x (``--no-lockstep
--speed 10``, the baseline: what ``make bench`` was). For each it prints the rig time the run
covered, the wall time of the experiment (controller start to its end, ``summary.json``
``meta.wall_s``), their ratio (the real-time factor), the total wall time including start-up,
export and plot, the final phase and the number of faults. ``--duration`` shortens the rig-time
bound (the default experiment ends at the target depth, ~700 s of rig time).
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: The issue's aim for the lock-step bench on the 2-core development machine.
TARGET_RTF = 20.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_one(label: str, extra: list[str], duration_s: float | None, seed: int, timeout_s: float) -> dict[str, Any]:
    """One bench; returns its figures (None values when the run left no summary)."""
    with tempfile.TemporaryDirectory(prefix="rigbus-lockstep-bench-") as tmp:
        cmd = [sys.executable, "-m", "simrig", "bench", "--out", tmp, "--endpoint",
               f"tcp/127.0.0.1:{_free_port()}", "--seed", str(seed), *extra]
        if duration_s is not None:
            cmd += ["--duration", f"{duration_s:g}"]
        t0 = time.monotonic()
        proc = subprocess.run(cmd, capture_output=True, timeout=timeout_s, check=False)
        total_s = time.monotonic() - t0
        summaries = list(Path(tmp).glob("*/summary.json"))
        summary = json.loads(summaries[0].read_text()) if summaries else {}
    meta = summary.get("meta", {})
    rig_s, wall_s = summary.get("rig_time_s"), meta.get("wall_s")
    rtf = rig_s / wall_s if isinstance(rig_s, (int, float)) and isinstance(wall_s, (int, float)) and wall_s else None
    return {"label": label, "exit": proc.returncode, "rig_s": rig_s, "wall_s": wall_s, "rtf": rtf,
            "total_s": total_s, "final_phase": summary.get("final_phase"), "faults": summary.get("faults"),
            "wob0_final_kg": summary.get("wob0_final_kg")}


def _line(r: dict[str, Any]) -> str:
    def f(x: Any, fmt: str) -> str:
        return format(x, fmt) if isinstance(x, (int, float)) else "n/a"

    faults = r["faults"]
    return (f"{r['label']:<22} rig {f(r['rig_s'], '7.1f')} s in {f(r['wall_s'], '6.1f')} s wall "
            f"= {f(r['rtf'], '5.1f')}x real time (total {r['total_s']:.1f} s with start-up, export, plot); "
            f"final phase {r['final_phase']}, WOB0 -> {f(r['wob0_final_kg'], '.2f')} kg, "
            f"{'n/a' if faults is None else len(faults)} faults")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, metavar="RIG_S",
                        help="rig-time bound of both runs (default: the bench's, the target depth ends it)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=900.0, help="wall-time bound per run, s")
    args = parser.parse_args(argv)
    runs = [run_one("lock-step (max)", ["--lockstep", "--speed", "max"], args.duration, args.seed, args.timeout),
            run_one("free-running 10x", ["--no-lockstep", "--speed", "10"], args.duration, args.seed, args.timeout)]
    for r in runs:
        print(_line(r))
    lock, free = runs
    if lock["rtf"] and free["rtf"]:
        print(f"lock-step / free-running real-time factor: {lock['rtf'] / free['rtf']:.2f} "
              f"(lock-step {lock['rtf']:.1f}x vs the {TARGET_RTF:g}x aim: {lock['rtf'] / TARGET_RTF:.2f})")
    return 0 if all(r["exit"] is not None for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
