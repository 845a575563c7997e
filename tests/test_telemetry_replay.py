"""Replay: a held-out subscriber receives the recorded meas sequence byte for byte, with scaled timing."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.mcap_writer import McapRecordingWriter
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind
from gateway.telemetry.replay import ReplayClock

KEYS = RigKeys("sim0")
N_MEAS = 100
PERIOD_S = 0.02  # 50 Hz: the recording spans 2 s


def meas_payload(seq: int) -> bytes:
    return Measurement(t=seq * PERIOD_S, seq=seq, wob_kg=20.0 + seq * 0.1 - 0.797, hookload_kg=120.0,
                       block_pos_m=0.5 + seq * 1e-4, hoist_vel_m_s=1e-4, rpm=200.0, torque_nm=3.0, flow_lpm=10.0,
                       on_bottom=True, extra={"torque_filt_nm": 2.9}).to_payload()


def write_recording(path: Path) -> None:
    t0 = 1_700_000_000.0
    with McapRecordingWriter(path, RecordingHeader("sim0", t0)) as w:
        w.write(Record(KEYS.alive_gateway, RecordKind.ALIVE, t0))
        w.write(Record(KEYS.config_gateway, RecordKind.REPLY, t0 + 0.001, pack({"rig_id": "sim0", "t": 0.0})))
        for seq in range(N_MEAS):
            w.write(Record(KEYS.meas, RecordKind.PUT, t0 + 0.01 + seq * PERIOD_S, meas_payload(seq), ENCODING))
            if seq % 10 == 0:
                w.write(Record(KEYS.cmd_hoist, RecordKind.PUT, t0 + 0.011 + seq * PERIOD_S,
                               pack({"mode": "velocity", "velocity_m_s": 0.01, "seq": seq, "t": seq * PERIOD_S})))
                w.write(Record(KEYS.state_gateway, RecordKind.PUT, t0 + 0.012 + seq * PERIOD_S,
                               pack({"t": seq * PERIOD_S, "seq": seq // 10, "state": "ACTIVE", "reasons": []})))


def test_replay_clock_scales_and_never_goes_back() -> None:
    clock = ReplayClock(speed=4.0)
    assert clock.due_s(100.0, now_s=5.0) == 5.0
    assert clock.due_s(102.0, now_s=5.1) == 5.5
    assert clock.due_s(99.0, now_s=6.0) == 5.0  # an older receive time is due at once
    assert ReplayClock(speed=0).due_s(1e9, now_s=1.0) == 1.0


def test_replay_feeds_a_subscriber_the_same_meas_sequence(zenoh_config, zenoh_endpoint: str, tmp_path: Path) -> None:
    rec = tmp_path / "run.mcap"
    write_recording(rec)
    got: list[tuple[float, bytes]] = []
    states: list[bytes] = []
    cmds: list[bytes] = []
    alive = threading.Event()
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as session:
        subs = [session.declare_subscriber(RigKeys("replay1").meas,
                                           lambda s: got.append((time.monotonic(), s.payload.to_bytes()))),
                session.declare_subscriber(RigKeys("replay1").state_gateway,
                                           lambda s: states.append(s.payload.to_bytes())),
                session.declare_subscriber("rig/*/cmd/**", lambda s: cmds.append(s.payload.to_bytes())),
                session.liveliness().declare_subscriber(RigKeys("replay1").alive_gateway,
                                                        lambda s: alive.set())]
        done = subprocess.run([sys.executable, "-m", "gateway.telemetry", "replay", str(rec), "--speed", "4",
                               "--rig-id", "replay1", "-e", zenoh_endpoint, "--wait-subscriber", "10"],
                              capture_output=True, text=True, timeout=60)
        time.sleep(0.2)  # the last samples are in flight when the process exits
        for sub in subs:
            sub.undeclare()
    assert done.returncode == 0, done.stderr
    # Byte for byte, in order, nothing lost: MCAP's JSON re-packs into the publisher's msgpack.
    assert [p for _, p in got] == [meas_payload(s) for s in range(N_MEAS)]
    assert [msgpack.unpackb(p)["seq"] for p in states] == list(range(N_MEAS // 10))
    assert cmds == []  # commands are never replayed
    assert alive.is_set()
    # Original timing scaled by 1/4: 99 periods of 20 ms take ~0.5 s, not "as fast as possible".
    span_s = got[-1][0] - got[0][0]
    assert 0.4 < span_s < 3.0, span_s
    summary = json.loads(done.stdout)
    assert summary["per_key"][RigKeys("replay1").meas] == N_MEAS and summary["passes"] == 1
    assert "replay " in done.stderr and "100 %" in done.stderr  # the progress line
