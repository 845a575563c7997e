"""CAN garbage on the rig's bus: random ids and payloads, wrong lengths, bad CRCs, replayed and
forged-stale counters, then a flood at the bus's capacity (~7,400 frames/s). A python-can-remote
client injects onto the simrig's server, so the gateway *and* the simrig's drives receive it all.

Every injected frame must be counted -- exactly, by kind, on both nodes (the simrig prints its
counters when it exits) -- none may be acted on (the idle rig does not move, no drive fault),
and ``meas`` must keep flowing.
"""

from __future__ import annotations

import ast
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest

from gateway.contract.codec import RigCodec
from tests.fault.harness import RigProcesses, TapFrame, report, shutdown_bus, wait_until

pytestmark = [pytest.mark.fault, pytest.mark.timeout(150)]

SEED = 20261213
N_UNKNOWN = 300
N_LENGTH = 200
N_CRC = 200
N_REPLAY_STATUS = 120
N_REPLAY_CMD = 80
N_FORGED = 60
#: Worst-case 8-byte classic frames per second at 1 Mbit/s (stuffed, with inter-frame space).
BUS_CAPACITY_FPS = 7400
FLOOD_S = 2.0
STATUS_FRAMES = ("RIG_CLOCK", "HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL")


def gateway_counters(rig: RigProcesses) -> dict[str, Any]:
    return dict(rig.telemetry.gateway_state().get("counters", {}))


def settled_counters(rig: RigProcesses, timeout_s: float = 20.0) -> dict[str, Any]:
    """Gateway counters once the bad-frame total stopped changing for 1 s (the backlog is drained)."""
    last: list[int] = [-1]
    stable_since = [time.monotonic()]

    def settled() -> bool:
        total = int(gateway_counters(rig).get("bad_frames_total", 0))
        if total != last[0]:
            last[0], stable_since[0] = total, time.monotonic()
        return time.monotonic() - stable_since[0] >= 1.0

    wait_until(settled, timeout_s, "the gateway's bad-frame counters to settle", poll_s=0.05)
    return gateway_counters(rig)


def flip_bit(data: bytes, rng: np.random.Generator) -> bytes:
    """Flip one random bit (CRC-8 detects every single-bit error)."""
    out = bytearray(data)
    bit = int(rng.integers(0, len(out) * 8))
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


def recent(frames: list[TapFrame], n: int) -> list[TapFrame]:
    return frames[-n:]


def test_can_garbage_is_counted_and_never_acted_on(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig(controller=False)
    tel, tap = rig.telemetry, rig.tap
    assert tap is not None and rig.simrig is not None
    codec = RigCodec()
    dbc_ids = {m.frame_id for m in codec.database.messages}
    rng = np.random.default_rng(SEED)
    wait_until(lambda: len(tap.named("HOIST_CMD")) > 50 and gateway_counters(rig), 20.0, "gateway commanding")
    base = settled_counters(rig)
    injected: set[tuple[int, bytes]] = set()
    bus = can.Bus(interface="remote", channel=rig.sim_url)

    def send(frame_id: int, data: bytes) -> None:
        injected.add((frame_id, data))
        bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    try:
        wall0 = time.monotonic()
        meas0 = tel.meas_count
        # 1. random ids that are not in rig.dbc, random lengths and payloads
        foreign = np.array([i for i in range(0x800) if i not in dbc_ids])
        for _ in range(N_UNKNOWN):
            send(int(rng.choice(foreign)), rng.bytes(int(rng.integers(0, 9))))
        # 2. rig ids with a wrong length
        ids = sorted(dbc_ids)
        for _ in range(N_LENGTH):
            send(int(rng.choice(ids)), rng.bytes(int(rng.integers(0, 8))))
        # 3. real frames with one bit flipped (bad CRC)
        real = [f for f in tap.frames[-2000:] if f.name is not None]
        for _ in range(N_CRC):
            f = real[int(rng.integers(0, len(real)))]
            send(f.frame_id, flip_bit(f.data, rng))
        # 4. replays: status frames towards the gateway, command frames towards the drives
        for i in range(N_REPLAY_STATUS):
            f = recent(tap.named(STATUS_FRAMES[i % len(STATUS_FRAMES)]), 10)[int(rng.integers(0, 10))]
            send(f.frame_id, f.data)
        for i in range(N_REPLAY_CMD):
            f = recent(tap.named(("HOIST_CMD", "TOPDRIVE_CMD")[i % 2]), 10)[int(rng.integers(0, 10))]
            send(f.frame_id, f.data)
        # 5. forged motion commands, valid CRC, with a counter the drives have already seen
        for i in range(N_FORGED):
            name = ("HOIST_CMD", "TOPDRIVE_CMD")[i % 2]
            counter = tap.named(name)[-1].counter - int(rng.integers(0, 20))  # type: ignore[operator]
            signals = ({"velocity_setpoint": 0.01, "enable": 1, "reset": 0} if name == "HOIST_CMD"
                       else {"rpm_setpoint": 200.0, "enable": 1, "reset": 0})
            send(codec.frame_id(name), codec.encode(name, signals, counter))
        n_phase1 = N_UNKNOWN + N_LENGTH + N_CRC + N_REPLAY_STATUS + N_REPLAY_CMD + N_FORGED
        after1 = settled_counters(rig)
        meas1 = tel.meas_count

        # 6. flood at the bus capacity: unknown ids and bad-CRC copies, paced in 10 ms batches
        flood = {"unknown": 0, "crc": 0}
        wall_flood = time.monotonic()
        meas_flood0 = tel.meas_count
        batch = BUS_CAPACITY_FPS // 100
        for k in range(int(FLOOD_S * 100)):
            for j in range(batch):
                if j % 2:
                    f = real[int(rng.integers(0, len(real)))]
                    send(f.frame_id, flip_bit(f.data, rng))
                    flood["crc"] += 1
                else:
                    send(int(rng.choice(foreign)), rng.bytes(8))
                    flood["unknown"] += 1
            delay = wall_flood + (k + 1) * 0.01 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        flood_wall_s = time.monotonic() - wall_flood
        meas_during_flood = tel.meas_count - meas_flood0
        after2 = settled_counters(rig)
    finally:
        shutdown_bus(bus)

    # --- the gateway counted phase 1 exactly by kind (nothing dropped) ---------------------------
    def delta(after: dict[str, Any], before: dict[str, Any], kind: str) -> int:
        return int(after.get("bad_frames", {}).get(kind, 0)) - int(before.get("bad_frames", {}).get(kind, 0))

    assert after1.get("dropped_events", 0) == base.get("dropped_events", 0)
    assert delta(after1, base, "unknown_id") == N_UNKNOWN
    assert delta(after1, base, "bad_length") == N_LENGTH
    assert delta(after1, base, "crc") == N_CRC
    # Status replays are behind the counter; the gateway never saw command frames before, so
    # their replays/forgeries may start a fresh counter stream there (and are ignored anyway).
    assert delta(after1, base, "counter") >= N_REPLAY_STATUS
    assert meas1 > meas0, "meas stopped during the garbage"
    # the flood: every frame counted or (queue full) dropped and counted
    n_flood = flood["unknown"] + flood["crc"]
    flood_seen = (delta(after2, after1, "unknown_id") + delta(after2, after1, "crc")
                  + int(after2.get("dropped_events", 0)) - int(after1.get("dropped_events", 0)))
    assert flood_seen >= n_flood, (flood_seen, n_flood)
    rate_fps = n_flood / flood_wall_s
    nominal_meas = flood_wall_s * rig.opts.speed / 0.02
    assert meas_during_flood >= 0.5 * nominal_meas, f"meas during the flood: {meas_during_flood} of ~{nominal_meas:.0f}"

    # --- nothing moved, no drive faulted --------------------------------------------------------
    own = [f for f in tap.frames if f.wall_s >= wall0 and (f.frame_id, f.data) not in injected]
    hoist = [f.signals for f in own if f.name == "HOIST_STATUS" and f.signals]
    topdrive = [f.signals for f in own if f.name == "TOPDRIVE_STATUS" and f.signals]
    assert hoist and topdrive
    assert max(abs(s["velocity"]) for s in hoist) < 1e-4
    assert max(s["position"] for s in hoist) - min(s["position"] for s in hoist) < 1e-4
    assert max(abs(s["rpm"]) for s in topdrive) < 3.0
    assert all(int(s["fault"]) == 0 for s in hoist + topdrive), "a drive faulted"
    gw_cmds = [f.signals for f in own if f.name in ("HOIST_CMD", "TOPDRIVE_CMD") and f.signals]
    assert all(s.get("velocity_setpoint", 0.0) == 0.0 and s.get("rpm_setpoint", 0.0) == 0.0 for s in gw_cmds)
    assert rig.gateway is not None and rig.gateway.alive
    assert tel.gateway_state().get("state") == "IDLE"

    # --- the simrig counted everything exactly (its exit line) ----------------------------------
    rig.simrig.stop()
    line = rig.simrig.wait_log(r"bad frames (\{[^}]*\})", 5.0)
    sim_bad = ast.literal_eval(line.group(1))
    assert sim_bad.get("UnknownFrameError", 0) == N_UNKNOWN + flood["unknown"]
    assert sim_bad.get("FrameLengthError", 0) == N_LENGTH
    assert sim_bad.get("CrcError", 0) == N_CRC + flood["crc"]
    assert sim_bad.get("CounterError", 0) == N_REPLAY_CMD + N_FORGED

    report("CAN garbage: random ids, wrong DLC, bad CRC, replayed/forged counters", None,
           f"{n_phase1} frames, all counted by kind on gateway and simrig, none acted on, meas kept flowing")
    report(f"CAN flood at {rate_fps:.0f} frames/s for {flood_wall_s:.1f} s", None,
           f"{n_flood} frames counted; meas {meas_during_flood} of ~{nominal_meas:.0f}; "
           f"{int(after2.get('dropped_events', 0))} events dropped; rig still, IDLE")
