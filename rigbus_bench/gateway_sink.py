"""Receiving side of the gateway benchmark, run as its own process: stamps arrivals, reports JSON.

``python -c "from rigbus_bench.gateway_sink import main; main(KIND, WHERE, EXPECTED)"``. Kinds:

* ``zenoh-stamp`` / ``can-stamp`` (baselines): the sender puts its ``time.perf_counter()`` in the
  payload; the sink reports the one-way latencies. ``perf_counter`` is CLOCK_MONOTONIC on Linux,
  shared by every process, so sender and receiver stamps compare directly.
* ``hoist``: first arrival time of each distinct HOIST_CMD ``velocity_setpoint`` on the bus.
* ``meas``: first arrival time of each distinct ``meas.hookload_kg`` on Zenoh.

The sink announces itself (CAN frame 0x7F1, Zenoh key ``bench/ready``), stops after ``EXPECTED``
items, a stop marker (CAN 0x7F2, key ``bench/stop``) or 60 s, and prints one JSON object
(``{"latencies": [...]}`` or ``{"arrivals": [[key, t], ...]}``) on stdout: a process-to-process
report, not a user-facing print.
"""

from __future__ import annotations

import json
import struct
import sys
import threading
import time
from typing import Any

import can
import zenoh

from gateway.contract.cli_options import make_config
from gateway.contract.codec import RigCodec
from gateway.contract.errors import FrameError, PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import Measurement

READY_ID, STAMP_ID, STOP_ID = 0x7F1, 0x7F0, 0x7F2
#: Values of the background traffic (hold commands, idle rig steps): not measured samples.
IDLE_VELOCITY_M_S = 0.0
IDLE_HOOKLOAD_KG = 30.0
#: Longest a sink runs, s.
MAX_RUN_S = 60.0


def main(kind: str, where: str, expected: int) -> None:
    result: dict[str, Any] = (_zenoh_sink if kind in ("zenoh-stamp", "meas") else _can_sink)(kind, where, expected)
    sys.stdout.write(json.dumps(result))
    sys.stdout.flush()


def _zenoh_sink(kind: str, where: str, expected: int) -> dict[str, Any]:
    latencies: list[float] = []
    arrivals: dict[float, float] = {}
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        data = sample.payload.to_bytes()
        if kind == "zenoh-stamp":
            latencies.append(now - struct.unpack("<d", data[:8])[0])
            n = len(latencies)
        else:
            try:
                hookload = round(Measurement.from_payload(data).hookload_kg, 3)
            except PayloadError:
                return
            if hookload == IDLE_HOOKLOAD_KG:
                return
            arrivals.setdefault(hookload, now)
            n = len(arrivals)
        if n >= expected:
            done.set()

    with zenoh.open(make_config(connect=[where])) as session:
        key = "bench/baseline" if kind == "zenoh-stamp" else RigKeys().meas
        subs = [session.declare_subscriber(key, on_sample),
                session.declare_subscriber("bench/stop", lambda sample: done.set())]
        ready = session.declare_publisher("bench/ready")
        deadline = time.monotonic() + MAX_RUN_S
        while not done.wait(0.1) and time.monotonic() < deadline:
            ready.put(b"1")
        for sub in subs:
            sub.undeclare()
        ready.undeclare()
    if kind == "zenoh-stamp":
        return {"latencies": latencies}
    return {"arrivals": list(arrivals.items())}


def _can_sink(kind: str, where: str, expected: int) -> dict[str, Any]:
    latencies: list[float] = []
    arrivals: dict[float, float] = {}
    codec = RigCodec()
    hoist_id = codec.frame_id("HOIST_CMD")
    bus = can.Bus(interface="remote", channel=where)
    try:
        bus.send(can.Message(arbitration_id=READY_ID, data=b"ready", is_extended_id=False))
        deadline = time.monotonic() + MAX_RUN_S
        while max(len(latencies), len(arrivals)) < expected and time.monotonic() < deadline:
            msg = bus.recv(0.5)
            if msg is None:
                continue
            now = time.perf_counter()
            if msg.arbitration_id == STOP_ID:
                break
            if kind == "can-stamp" and msg.arbitration_id == STAMP_ID:
                latencies.append(now - struct.unpack("<d", bytes(msg.data))[0])
            elif kind == "hoist" and msg.arbitration_id == hoist_id:
                try:
                    frame = codec.decode_message(msg)
                except FrameError:
                    continue
                velocity = round(frame.signals["velocity_setpoint"], 7)
                if velocity != IDLE_VELOCITY_M_S:
                    arrivals.setdefault(velocity, now)
    finally:
        bus.shutdown()
    if kind == "can-stamp":
        return {"latencies": latencies}
    return {"arrivals": list(arrivals.items())}
