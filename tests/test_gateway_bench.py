"""``python -m gateway bench --json`` runs end to end and reports every figure of the contract."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

KEYS = ("cmd_to_can_p50_ms", "cmd_to_can_p99_ms", "can_to_meas_p50_ms", "can_to_meas_p99_ms",
        "baseline_zenoh_p99_ms", "baseline_can_p99_ms", "max_lossless_fps")


def test_bench_json_reports_every_figure() -> None:
    out = subprocess.run([sys.executable, "-m", "gateway", "bench", "--samples", "40", "--rate-seconds", "0.2",
                          "--json"], capture_output=True, text=True, timeout=110, check=True)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    for key in KEYS:  # no speed claims here (those are the benchmark's): the figures exist and make sense
        assert key in figures and math.isfinite(figures[key]) and figures[key] >= 0, key
    assert figures["samples"]["cmd_to_can"] >= 20 and figures["samples"]["can_to_meas"] >= 20  # of 40
    assert 0 < figures["cmd_to_can_p50_ms"] <= figures["cmd_to_can_p99_ms"]
    assert 0 < figures["can_to_meas_p50_ms"] <= figures["can_to_meas_p99_ms"]
    search = figures["rate_search"]
    assert search and all(0 <= row["received"] <= row["sent"] for row in search)
    lossless = [row["frames_s"] for row in search if row["lossless"]]
    assert figures["max_lossless_fps"] == (max(lossless) if lossless else 0)
