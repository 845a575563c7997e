"""Soak (marker ``soak``, ``make soak``): one hour of rig time at high speed in bounded wall time.

simrig (``--speed 8``), gateway, controller and the telemetry recorder run as processes, as in a
bench run. Checked and printed: zero sequence gaps in the recording (the recorder's own exact
accounting), resident memory of every process not growing more than 10 % after warm-up, and the
CAN->``meas`` latency (RIG_CLOCK frame on the bus -> ``meas`` of that step at a Zenoh subscriber,
both seen by this process) with a p99 that stays stable from the first to the last 10 minutes.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np
import pytest

from gateway.contract.payloads import Measurement
from simrig.bench import gateway_config_text
from simrig.labconfig import LabRigConfig
from tests.fault.harness import CONTROLLER_TOML, RigOptions, RigProcesses, wait_until

SPEED = 8.0
RIG_SECONDS = 3600.0
#: Wall-time bound of the run (the nominal is RIG_SECONDS / SPEED = 450 s).
MAX_WALL_S = 570.0
WARMUP_RIG_S = 600.0
SEGMENT_RIG_S = 600.0
SAMPLE_EVERY_WALL_S = 10.0
#: Allowed RSS growth after warm-up (median of the last 3 samples vs the first 3).
MAX_RSS_GROWTH = 0.10
#: p99 latency of the last segment may be at most this times the median p99 of the segments
#: after warm-up, plus P99_SLACK_MS: a steady rise (a backlog, a leak) fails, while one segment hit
#: by another job on this shared 2-core machine does not decide the verdict alone.
P99_GROWTH = 2.0
P99_SLACK_MS = 5.0

#: The gateway's Zenoh transport for the soak: 16 batches per data queue instead of 2. ``meas``
#: goes out express with congestion control DROP, and zenoh drops a sample after 1 ms without a
#: free batch; with 2 batches a 5 ms scheduling stall of the gateway's TX thread (common on a
#: shared 2-core machine) drops samples at 400 meas/s. 16 batches absorb ~40 ms at --speed 8.
GATEWAY_ZENOH_JSON5 = """{
  scouting: { multicast: { enabled: false } },
  transport: { link: { tx: { lease: 1000, queue: { size: { data: 16, data_high: 16, real_time: 16,
                                                             interactive_high: 16, interactive_low: 16 } } } } },
}
"""

pytestmark = [pytest.mark.soak, pytest.mark.timeout(MAX_WALL_S + 120)]


def percentile_ms(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values) * 1000.0, q)) if values else float("nan")


def test_soak_one_hour_rig_time(tmp_path: Path) -> None:
    opts = RigOptions(speed=SPEED, gateway_toml=gateway_config_text(LabRigConfig(), SPEED),
                      controller_toml=CONTROLLER_TOML, max_wall_s=MAX_WALL_S + 60, keep_meas=False,
                      tap_frames=False, gateway_zenoh_json5=GATEWAY_ZENOH_JSON5)
    rig = RigProcesses(tmp_path, opts)
    latencies: dict[int, list[float]] = {}
    seq_gaps = [0, -1]  # gaps seen by this subscriber, last seq
    recording = tmp_path / "soak.rbrec"

    def on_meas(wall_s: float, m: Measurement) -> None:
        assert rig.tap is not None
        clock_wall = rig.tap.clock_wall_s.pop(round(m.t * 1000), None)
        if clock_wall is not None:
            latencies.setdefault(int(m.t // SEGMENT_RIG_S), []).append(wall_s - clock_wall)
        if seq_gaps[1] >= 0 and m.seq != seq_gaps[1] + 1:
            seq_gaps[0] += 1
        seq_gaps[1] = m.seq

    rss: dict[str, list[tuple[float, int]]] = {}
    try:
        rig.start()
        rig.telemetry.on_meas = on_meas
        recorder = rig.start_recorder(recording, direct=True)
        procs = {"simrig": rig.simrig, "gateway": rig.gateway, "controller": rig.controller, "recorder": recorder}
        wall0 = time.monotonic()
        next_sample = wall0
        while rig.telemetry.rig_t() < RIG_SECONDS and time.monotonic() - wall0 < MAX_WALL_S:
            if time.monotonic() >= next_sample:
                t = rig.telemetry.rig_t()
                for name, proc in procs.items():
                    assert proc is not None and proc.alive, f"{name} died:\n{proc.log()[-2000:] if proc else ''}"
                    rss.setdefault(name, []).append((t, proc.rss_kb()))
                next_sample += SAMPLE_EVERY_WALL_S
            time.sleep(0.2)
        wall_s = time.monotonic() - wall0
        rig_s = rig.telemetry.rig_t()
        recorder.stop(timeout_s=15.0)
        wait_until(lambda: "records" in recorder.stdout(), 10.0, "the recorder's statistics")
        stats = json.loads(recorder.stdout()[recorder.stdout().index("{"):])
        phase = rig.telemetry.controller_phase()
    except BaseException:
        print(rig.logs())
        raise
    finally:
        rig.close()

    print(f"\nsoak: {rig_s:.0f} s rig time in {wall_s:.0f} s wall (speed {SPEED:g}, achieved {rig_s / wall_s:.1f}x); "
          f"controller ended in {phase}")
    print(f"recording: {stats['records']} records, {stats['bytes'] / 1e6:.1f} MB, gaps {stats['gaps']}, "
          f"missed {stats['missed_seq']}; meas gaps at this test's subscriber (via its router) {seq_gaps[0]}")
    for key, ks in sorted(stats.get("keys", {}).items()):
        if ks.get("gaps"):
            print(f"  gaps in {key}: {ks.get('gaps')} ({ks.get('missed')} samples)")
    growth: dict[str, float] = {}
    for name, samples in rss.items():
        post = [kb for t, kb in samples if t >= WARMUP_RIG_S]
        assert len(post) >= 6, f"too few RSS samples of {name} after warm-up"
        first, last = statistics.median(post[:3]), statistics.median(post[-3:])
        growth[name] = last / first - 1.0
        print(f"RSS {name:<10} warm-up end {first / 1024:6.1f} MiB, end {last / 1024:6.1f} MiB, "
              f"growth {growth[name] * 100:+5.1f} %, max {max(post) / 1024:6.1f} MiB")
    print("CAN->meas latency per 10 min of rig time (ms):  segment  n  p50  p99")
    p99s = {}
    for seg in sorted(latencies):
        lat = latencies[seg]
        p99s[seg] = percentile_ms(lat, 99)
        print(f"  {seg * SEGMENT_RIG_S:5.0f}-{(seg + 1) * SEGMENT_RIG_S:5.0f} s  {len(lat):6d}  "
              f"{percentile_ms(lat, 50):5.2f}  {p99s[seg]:6.2f}")

    assert rig_s >= RIG_SECONDS, f"only {rig_s:.0f} s of rig time in {wall_s:.0f} s wall"
    assert stats["gaps"] == 0 and stats["missed_seq"] == 0, stats
    for name, g in growth.items():
        assert g <= MAX_RSS_GROWTH, f"{name} RSS grew {g * 100:.1f} % after warm-up"
    segments = [s for s in sorted(p99s) if s * SEGMENT_RIG_S >= WARMUP_RIG_S and len(latencies[s]) > 100]
    assert len(segments) >= 4, p99s
    median_p99 = statistics.median(p99s[s] for s in segments)
    last_p99 = p99s[segments[-1]]
    assert last_p99 <= P99_GROWTH * median_p99 + P99_SLACK_MS, f"p99 median {median_p99:.2f}, last {last_p99:.2f} ms"
