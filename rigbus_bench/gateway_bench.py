"""Gateway benchmark: command->CAN and CAN->meas latency vs raw Zenoh and CAN baselines, lossless rate.

All in one run, on loopback: a python-can-remote server process (virtual bus), a
``python -m gateway run`` process, this process playing the rig (RIG_CLOCK and status frames)
and the controller (Zenoh commands), and for each latency a receiving process
(:mod:`rigbus_bench.gateway_sink`) that stamps arrivals on the shared monotonic clock, so no path is
measured inside a busy process. Measured:

* ``baseline_zenoh``: put -> subscriber callback, this process -> a helper process (no gateway)
* ``baseline_can``: send -> recv between python-can-remote clients in two processes (no gateway)
* ``cmd_to_can``: ``cmd/hoist`` put -> HOIST_CMD frame with that velocity on the bus
* ``can_to_meas``: last frame of a rig step sent -> ``meas`` sample of that step received
* ``max_lossless_fps``: highest rate of rig frames (4 per step) for which every step came back
  as a ``meas`` sample (rates tried: :data:`RATES_STEPS_S`; the search stops at the first loss).

The gateway's path crosses one Zenoh hop and one CAN hop, so its overhead is reported against
the sum of the two baselines. Every loop is bounded in count and wall time.
"""

from __future__ import annotations

import argparse
import struct
import time
import uuid
from typing import Any

import can
import zenoh

from gateway.contract.cli_options import make_config
from gateway.contract.codec import RigCodec
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import Measurement
from rigbus_bench.gateway_actors import (
    STEP_FRAMES,
    BenchRig,
    Commander,
    Sink,
    can_ready,
    can_stop,
    free_port,
    process,
    stats_ms,
    wait_port,
    zenoh_ready,
)
from rigbus_bench.gateway_sink import STAMP_ID

#: Samples dropped at the start of every latency measurement (discovery, first-use costs).
WARMUP = 20
#: Pause between two latency samples, s.
PACE_S = 0.002
#: Pause between two rig steps of the CAN->meas measurement, s (rig time at ~2x wall time).
MEAS_PACE_S = 0.01
#: Step rates tried for the lossless-rate search, steps/s.
#: The last two offer 9,600 and 12,800 frames/s, past 1 Mbit/s CAN's ~7,400: a loss-free result
#: there is the gateway's headroom, not the search's cap.
RATES_STEPS_S = (50, 100, 200, 400, 800, 1600, 2400, 3200)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=400, help="latency samples per measurement (default 400)")
    parser.add_argument("--rounds", type=int, default=4,
                        help="interleaved rounds of the four latency measurements (default 4)")
    parser.add_argument("--rate-seconds", type=float, default=1.0, help="wall seconds per rate in the search")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def _baseline_zenoh(endpoint_port: int, samples: int) -> list[float]:
    ep = f"tcp/127.0.0.1:{endpoint_port}"
    with zenoh.open(make_config(listen=[ep])) as session:
        ready, ready_sub = zenoh_ready(session)
        pub = session.declare_publisher("bench/baseline", express=True,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        try:
            sink = Sink("zenoh-stamp", ep, samples + WARMUP, ready)
            for _ in range(samples + WARMUP + 100):  # extra puts cover any lost right after discovery
                pub.put(struct.pack("<d", time.perf_counter()))
                time.sleep(PACE_S)
                if sink.proc.poll() is not None:
                    break
            return list(sink.result(lambda: session.put("bench/stop", b"1"))["latencies"])[WARMUP:]
        finally:
            ready_sub.undeclare()
            pub.undeclare()


def _baseline_can(url: str, samples: int) -> list[float]:
    bus = can.Bus(interface="remote", channel=url)
    try:
        sink = Sink("can-stamp", url, samples + WARMUP, can_ready(bus))
        for _ in range(samples + WARMUP):
            bus.send(can.Message(arbitration_id=STAMP_ID, data=struct.pack("<d", time.perf_counter()),
                                 is_extended_id=False))
            time.sleep(PACE_S)
        return list(sink.result(can_stop(bus))["latencies"])[WARMUP:]
    finally:
        bus.shutdown()


def _paired(sent: dict[float, float], arrivals: list[list[float]]) -> list[float]:
    """Latencies of the sends that arrived, in send order, without the warm-up."""
    got = {round(k, 7): t for k, t in arrivals}
    keys = sorted(sent, key=sent.__getitem__)[WARMUP:]
    return [got[k] - sent[k] for k in keys if k in got]


def _cmd_to_can(commander: Commander, url: str, samples: int) -> list[float]:
    watch = can.Bus(interface="remote", channel=url)
    sent: dict[float, float] = {}
    try:
        sink = Sink("hoist", url, samples + WARMUP, can_ready(watch))
        for i in range(samples + WARMUP):
            velocity = round((i + 1) * 1e-6, 7)  # distinct per sample, never 0 (the hold value)
            sent[velocity] = time.perf_counter()
            commander.velocity(velocity)
            time.sleep(PACE_S)
        return _paired(sent, sink.result(can_stop(watch))["arrivals"])
    finally:
        watch.shutdown()


def _can_to_meas(client: zenoh.Session, commander: Commander, endpoint: str, rig: BenchRig, samples: int
                 ) -> list[float]:
    ready, ready_sub = zenoh_ready(client)
    sent: dict[float, float] = {}
    try:
        sink = Sink("meas", endpoint, samples + WARMUP, ready)
        for i in range(samples + WARMUP):
            hookload = round(30.0 + (i + 1) * 0.01, 3)
            sent[hookload] = rig.step(hookload)
            if i % 5 == 0:  # rig time runs ~2x here: keep the command stream alive in rig time
                commander.velocity(0.0)
            time.sleep(MEAS_PACE_S)
        return _paired(sent, sink.result(lambda: client.put("bench/stop", b"1"))["arrivals"])
    finally:
        ready_sub.undeclare()


def _lossless_rate(client: zenoh.Session, keys: RigKeys, commander: Commander, rig: BenchRig, rate_seconds: float
                   ) -> tuple[float, list[dict[str, Any]]]:
    seen: set[float] = set()
    sub = client.declare_subscriber(
        keys.meas, lambda sample: seen.add(round(Measurement.from_payload(sample.payload.to_bytes()).hookload_kg, 3)))
    try:
        return _rate_search(seen, commander, rig, rate_seconds)
    finally:
        sub.undeclare()


def _rate_search(seen: set[float], commander: Commander, rig: BenchRig, rate_seconds: float
                 ) -> tuple[float, list[dict[str, Any]]]:
    best = 0.0
    table = []
    for rate in RATES_STEPS_S:
        n = max(10, int(rate * rate_seconds))
        seen.clear()
        values = []
        start = time.perf_counter()
        for i in range(n):
            hookload = round(100.0 + i * 0.001, 3)
            values.append(hookload)
            rig.step(hookload)
            if i % 5 == 0:
                commander.velocity(0.0)
            delay = start + (i + 1) / rate - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        achieved = n / (time.perf_counter() - start)
        deadline = time.monotonic() + 1.5
        while values[-1] not in seen and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)
        received = sum(1 for v in values if v in seen)
        lossless = received == n
        table.append({"steps_s": rate, "frames_s": round(achieved * len(STEP_FRAMES)), "sent": n,
                      "received": received, "lossless": lossless})
        if lossless:
            best = max(best, achieved * len(STEP_FRAMES))
        else:
            break
    return best, table


def run_bench(samples: int = 400, rate_seconds: float = 1.0, rounds: int = 4,
              gateway_cmd: tuple[str, ...] = ("-m", "gateway")) -> dict[str, Any]:
    """Run every measurement; returns the figures (ms, frames/s).

    The four latencies are measured in ``rounds`` interleaved rounds of ``samples / rounds``
    each, so the baselines and the gateway paths see the same machine load. ``gateway_cmd``:
    how to start the gateway (``python <gateway_cmd> run ...``).
    """
    codec = RigCodec()
    can_port, z_port, base_port = free_port(), free_port(), free_port()
    url = f"ws://127.0.0.1:{can_port}/"
    channel = f"rigbus-bench-{uuid.uuid4().hex[:8]}"
    per_round = max(10, samples // max(1, rounds))
    lat: dict[str, list[float]] = {"baseline_zenoh": [], "baseline_can": [], "cmd_to_can": [], "can_to_meas": []}
    results: dict[str, Any] = {}
    with process(["-m", "can_remote", "-i", "virtual", "-c", channel, "-H", "127.0.0.1", "-p", str(can_port)]):
        wait_port(can_port)
        endpoint = f"tcp/127.0.0.1:{z_port}"
        with process([*gateway_cmd, "run", "-i", "remote", "-c", url, "-l", endpoint]):
            wait_port(z_port)
            keys = RigKeys()
            rig_bus = can.Bus(interface="remote", channel=url)
            rig = BenchRig(rig_bus, codec)
            try:
                with zenoh.open(make_config(connect=[endpoint])) as client:
                    commander = Commander(client, keys)
                    rig.start()  # 50 Hz rig steps in the background all along
                    time.sleep(1.0)  # discovery, first cycles
                    for _ in range(max(1, rounds)):
                        lat["baseline_zenoh"] += _baseline_zenoh(base_port, per_round)
                        lat["baseline_can"] += _baseline_can(url, per_round)
                        lat["cmd_to_can"] += _cmd_to_can(commander, url, per_round)
                        lat["can_to_meas"] += _can_to_meas(client, commander, endpoint, rig, per_round)
                    rig.stop()
                    best, table = _lossless_rate(client, keys, commander, rig, rate_seconds)
                    results["rate_search"] = table
                    results["max_lossless_fps"] = round(best)
                    commander.close()
            finally:
                rig.stop()
                rig_bus.shutdown()
    results.update({name: stats_ms(values) for name, values in lat.items()})
    base_p99 = results["baseline_zenoh"]["p99"] + results["baseline_can"]["p99"]
    base_p50 = results["baseline_zenoh"]["p50"] + results["baseline_can"]["p50"]
    flat = {
        "cmd_to_can_p50_ms": results["cmd_to_can"]["p50"],
        "cmd_to_can_p99_ms": results["cmd_to_can"]["p99"],
        "can_to_meas_p50_ms": results["can_to_meas"]["p50"],
        "can_to_meas_p99_ms": results["can_to_meas"]["p99"],
        "baseline_zenoh_p50_ms": results["baseline_zenoh"]["p50"],
        "baseline_zenoh_p99_ms": results["baseline_zenoh"]["p99"],
        "baseline_can_p50_ms": results["baseline_can"]["p50"],
        "baseline_can_p99_ms": results["baseline_can"]["p99"],
        "baseline_sum_p50_ms": base_p50,
        "baseline_sum_p99_ms": base_p99,
        "cmd_to_can_overhead_p99_ms": results["cmd_to_can"]["p99"] - base_p99,
        "can_to_meas_overhead_p99_ms": results["can_to_meas"]["p99"] - base_p99,
        "cmd_to_can_ratio_p50": results["cmd_to_can"]["p50"] / base_p50 if base_p50 else float("nan"),
        "can_to_meas_ratio_p50": results["can_to_meas"]["p50"] / base_p50 if base_p50 else float("nan"),
        "max_lossless_fps": results["max_lossless_fps"],
        "samples": {k: results[k]["n"] for k in ("baseline_zenoh", "baseline_can", "cmd_to_can", "can_to_meas")},
        "rate_search": results["rate_search"],
    }
    return flat


def format_table(r: dict[str, Any]) -> str:
    """The figures as a plain-text table."""
    rows = [
        ("baseline zenoh pub->sub", r["baseline_zenoh_p50_ms"], r["baseline_zenoh_p99_ms"], ""),
        ("baseline CAN (remote) send->recv", r["baseline_can_p50_ms"], r["baseline_can_p99_ms"], ""),
        ("baseline sum (one zenoh + one CAN hop)", r["baseline_sum_p50_ms"], r["baseline_sum_p99_ms"], ""),
        ("cmd/hoist -> HOIST_CMD frame", r["cmd_to_can_p50_ms"], r["cmd_to_can_p99_ms"],
         f"{r['cmd_to_can_overhead_p99_ms']:+.3f} ms p99 vs sum, x{r['cmd_to_can_ratio_p50']:.2f} p50"),
        ("rig frame -> meas sample", r["can_to_meas_p50_ms"], r["can_to_meas_p99_ms"],
         f"{r['can_to_meas_overhead_p99_ms']:+.3f} ms p99 vs sum, x{r['can_to_meas_ratio_p50']:.2f} p50"),
    ]
    lines = [f"{'path':<40} {'p50 ms':>8} {'p99 ms':>8}  overhead", "-" * 96]
    lines += [f"{name:<40} {p50:8.3f} {p99:8.3f}  {note}" for name, p50, p99, note in rows]
    lines.append("")
    lines.append(f"max lossless rate: {r['max_lossless_fps']} rig frames/s "
                 f"({len(STEP_FRAMES)} frames per rig step, each answered by 2 command frames and 1 meas)")
    for row in r["rate_search"]:
        lines.append(f"  {row['steps_s']:>5} steps/s  {row['frames_s']:>6} frames/s  "
                     f"{row['received']}/{row['sent']} meas  {'lossless' if row['lossless'] else 'LOSS'}")
    return "\n".join(lines)
