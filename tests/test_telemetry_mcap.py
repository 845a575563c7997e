"""MCAP recordings: channels and JSON Schemas per key, times, exact round trip, torn tails, SIGKILL, heard-nothing."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgpack
import pytest
import zenoh
import zstandard
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.cli import main
from gateway.telemetry.mcap_codec import RAW_TOPIC
from gateway.telemetry.mcap_writer import McapRecordingWriter
from gateway.telemetry.reader import read_recording, recover, scan_recording
from gateway.telemetry.recording import FrameStatus, Record, RecordingHeader, RecordKind
from gateway.telemetry.schemas import schema_for

KEYS = RigKeys("sim0")
HEADER = RecordingHeader(rig_id="sim0", created_wall_s=1000.0, meta={"test": True})
WAIT_S = 20.0


def meas_payload(seq: int) -> bytes:
    return Measurement(t=seq * 0.02, seq=seq, wob_kg=20.0 + seq % 7 - 0.797, hookload_kg=120.0,
                       block_pos_m=0.5 + seq * 1e-4, hoist_vel_m_s=1e-4, rpm=200.0, torque_nm=3.0, flow_lpm=10.0,
                       on_bottom=True, extra={"torque_filt_nm": 2.9}).to_payload()


def sample_records() -> list[Record]:
    records = [Record(KEYS.alive_gateway, RecordKind.ALIVE, 1000.0)]
    for seq in range(40):
        records.append(Record(KEYS.meas, RecordKind.PUT, 1000.1 + seq * 0.02, meas_payload(seq), encoding=ENCODING))
        if seq % 10 == 0:
            records.append(Record(KEYS.state_gateway, RecordKind.PUT, 1000.1 + seq * 0.02 + 0.001,
                                  pack({"t": seq * 0.02, "seq": seq // 10, "state": "ACTIVE", "reasons": [],
                                        "counters": {"frames_rx": 10 * seq}}), encoding=ENCODING))
    records.append(Record(KEYS.meas, RecordKind.PUT, 1001.0, b"\xc1 not msgpack", encoding="zenoh/bytes"))
    records.append(Record(KEYS.meas, RecordKind.DELETE, 1001.1))
    records.append(Record(KEYS.root, RecordKind.MISS, 1001.2, msgpack.packb({"nb": 3, "source": "ab/1"})))
    records.append(Record(KEYS.alive_gateway, RecordKind.DEAD, 1001.3))
    return records


def write(path: Path, records: list[Record], flush_every: int = 0) -> None:
    with McapRecordingWriter(path, HEADER) as w:
        for i, r in enumerate(records, 1):
            w.write(r)
            if flush_every and i % flush_every == 0:
                w.flush()


def test_channels_schemas_and_times_as_the_mcap_library_sees_them(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write(path, sample_records())
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        topics = {c.topic: c for c in summary.channels.values()}
        assert {KEYS.meas, KEYS.state_gateway, KEYS.alive_gateway, RAW_TOPIC} <= set(topics)
        meas_ch = topics[KEYS.meas]
        assert meas_ch.message_encoding == "json"
        schema = summary.schemas[meas_ch.schema_id]
        assert schema.encoding == "jsonschema" and schema.name == "rigbus.Measurement"
        props = json.loads(schema.data)["properties"]
        assert props["wob_kg"] == {"type": "number"} and props["on_bottom"] == {"type": "boolean"}
        assert props["seq"] == {"type": "integer"} and "extra" not in props
        meas = [(m.log_time, m.publish_time, m.sequence, json.loads(m.data))
                for _, ch, m in reader.iter_messages(topics=[KEYS.meas])]
    assert [obj["seq"] for *_, obj in meas] == list(range(40))
    log_ns, pub_ns, sequence, obj = meas[5]
    assert log_ns == round((1000.1 + 5 * 0.02) * 1e9) and pub_ns == round(5 * 0.02 * 1e9) and sequence == 5
    assert obj == msgpack.unpackb(meas_payload(5)) and obj["torque_filt_nm"] == 2.9


def test_records_round_trip_exactly(tmp_path: Path) -> None:
    """Re-packing the JSON gives the publisher's msgpack bytes back (replay depends on it)."""
    path = tmp_path / "rt.mcap"
    records = sample_records()
    write(path, records)
    back = list(read_recording(path))
    assert [(r.key, r.kind, r.payload) for r in back] == [(r.key, r.kind, r.payload) for r in records]
    assert all(abs(a.recv_wall_s - b.recv_wall_s) < 1e-6 for a, b in zip(back, records, strict=True))
    report = scan_recording(path)
    assert report.header == HEADER and report.status is FrameStatus.END and report.dropped_bytes == 0


def test_schemas_follow_the_typed_payload_classes() -> None:
    name, schema = schema_for("cmd/hoist")
    assert name == "rigbus.HoistCommand"
    assert schema["properties"]["mode"] == {"type": "string", "enum": ["wob", "velocity", "hold"]}
    assert {"type": "number"} in schema["properties"]["wob_kg"]["anyOf"]
    assert set(schema["required"]) == {"mode", "seq", "t"}
    name, schema = schema_for("state/gateway")
    assert name == "rigbus.GatewayStatus" and schema["properties"]["reasons"]["type"] == "array"
    name, schema = schema_for("state/controller")
    assert schema["properties"]["reactive_active"] == {"type": "boolean"}
    name, schema = schema_for("state/whatever")
    assert schema["type"] == "object" and schema["properties"]["t"]["type"] == "number"


def torn_reads(path: Path) -> list[int]:
    """meas seqs a third party gets with the mcap library alone, stopping at the tear."""
    seqs: list[int] = []
    with open(path, "rb") as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if channel.topic == KEYS.meas:
                    seqs.append(json.loads(message.data)["seq"])
        except (EndOfFile, struct.error, zstandard.ZstdError, ValueError):
            pass  # the tear: a short read, a cut chunk that does not decompress or fails its CRC
    return seqs


def test_torn_tail_at_every_cut_keeps_every_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "whole.mcap"
    records = [Record(KEYS.meas, RecordKind.PUT, 1000.0 + s * 0.02, meas_payload(s)) for s in range(30)]
    with McapRecordingWriter(path, HEADER) as w:
        chunk_ends = []
        for i, r in enumerate(records, 1):
            w.write(r)
            if i % 5 == 0:
                w.flush()
                chunk_ends.append((w.bytes_written, i))
        # Not closed cleanly: what a SIGKILL leaves (no summary, no footer).
        w._stream.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for n in [*range(0, len(data) + 1, 29), len(data)]:
        cut.write_bytes(data[:n])
        got = [msgpack.unpackb(r.payload)["seq"] for r in read_recording(cut)]
        # Chunks whose record and message indexes are all on disk are read; the next one may be
        # too (its chunk record is complete, only its message index is cut) - never part of one.
        complete = max([i for end, i in chunk_ends if end <= n], default=0)
        assert got == list(range(len(got))) and len(got) % 5 == 0 and complete <= len(got) <= complete + 5, n
        assert torn_reads(cut) == got
        assert scan_recording(cut).status in (FrameStatus.TORN, FrameStatus.END)


def test_recover_rewrites_a_torn_file_with_a_summary(tmp_path: Path) -> None:
    path = tmp_path / "torn.mcap"
    write(path, sample_records(), flush_every=10)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    before = [r.payload for r in read_recording(path)]
    assert 0 < len(before) < len(sample_records())
    report = recover(path)
    assert report.status is FrameStatus.TORN
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages()) == len(before)
    assert [r.payload for r in read_recording(path)] == before


def test_bad_file_is_an_error_not_a_crash(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"\x89MCAP0\r\nnot really")
    assert main(["info", str(bogus)]) == 0  # a torn file: reported, not fatal
    info = json.loads(capsys.readouterr().out)
    assert info["records"] == 0 and info["tail"] in ("torn", "corrupt")


# --- a real recorder process -------------------------------------------------------------------
def wait_for(cond: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


@pytest.fixture
def peer(zenoh_config: Callable[..., zenoh.Config], zenoh_endpoint: str) -> Iterator[tuple[zenoh.Session, str]]:
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as session:
        yield session, zenoh_endpoint


def test_sigkilled_recorder_leaves_complete_chunks_a_third_party_reads(peer, tmp_path: Path) -> None:
    session, endpoint = peer
    out = tmp_path / "kill.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "gateway.telemetry", "record", "--out", str(out), "-e", endpoint,
                             "--quiet", "--wall-duration", "60", "--flush-interval", "0.1", "--fsync-interval", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pub = session.declare_publisher(KEYS.meas, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)
    stop = threading.Event()
    sent = [0]

    def publish(first: int) -> None:
        for seq in range(first, 100_000):
            if stop.wait(0.001):
                return
            pub.put(meas_payload(seq))
            sent[0] = seq + 1

    thread = threading.Thread(target=publish, args=(300,), daemon=True)
    try:
        assert wait_for(lambda: pub.matching_status.matching), "recorder never subscribed"
        for seq in range(300):
            pub.put(meas_payload(seq))
        # --flush-interval bounds what is not yet on disk: 300 samples (far less than a full
        # chunk) become readable by a third party within it, while the recorder keeps running.
        assert wait_for(lambda: torn_reads(out) == list(range(300)), 10.0)
        thread.start()
        # More chunks on disk, samples still arriving: the kill lands mid-recording.
        size = out.stat().st_size
        assert wait_for(lambda: out.stat().st_size > size + 30_000 and sent[0] > 1300)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=WAIT_S)
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(5.0)
        pub.undeclare()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    seqs = torn_reads(out)
    assert len(seqs) > 300 and seqs[0] == 0
    # Every sample of every complete chunk, in order, nothing missing before the tear.
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert [msgpack.unpackb(r.payload)["seq"] for r in read_recording(out) if r.key == KEYS.meas] == seqs
    assert not scan_recording(out).clean_end
    assert main(["info", str(out), "--recover"]) == 0
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert [json.loads(m.data)["seq"] for _, _, m in reader.iter_messages(topics=[KEYS.meas])] == seqs


def test_record_writes_mcap_by_default_and_exits_cleanly(peer, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    session, endpoint = peer
    out = tmp_path / "run.mcap"
    pub = session.declare_publisher(KEYS.meas, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)
    state = session.declare_publisher(KEYS.state_gateway, encoding=ENCODING)

    def publish() -> None:
        assert wait_for(lambda: pub.matching_status.matching)
        for seq in range(200):
            pub.put(meas_payload(seq))
            if seq % 20 == 0:
                state.put(pack({"t": seq * 0.02, "seq": seq // 20, "state": "ACTIVE", "reasons": []}))
            time.sleep(0.002)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        assert main(["record", "--out", str(out), "--wall-duration", "3", "-e", endpoint, "--quiet"]) == 0
    finally:
        thread.join(WAIT_S)
        pub.undeclare()
        state.undeclare()
    stats = json.loads(capsys.readouterr().out)
    assert stats["keys"][KEYS.meas]["samples"] == 200 and stats["gaps"] == 0
    with open(out, "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        seqs = [json.loads(m.data)["seq"] for _, _, m in reader.iter_messages(topics=[KEYS.meas])]
    assert {KEYS.meas, KEYS.state_gateway} <= topics and seqs == list(range(200))
    assert scan_recording(out).clean_end
    # The bench's export and plot read the MCAP file as they read .rbrec.
    assert main(["export", str(out), "--csv", str(tmp_path / "run.csv")]) == 0
    assert "200 rows" in capsys.readouterr().out
    assert main(["plot", str(out), "--png", str(tmp_path / "run.png")]) == 0
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"


def test_recorder_that_hears_nothing_says_so_and_fails(tmp_path: Path) -> None:
    out = tmp_path / "empty.mcap"
    done = subprocess.run([sys.executable, "-m", "gateway.telemetry", "record", "--out", str(out), "--quiet",
                           "--wall-duration", "0.5"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "heard nothing" in errors[0] and "--mode client" in errors[0]
    assert "Traceback" not in done.stderr
