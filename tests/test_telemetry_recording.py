"""Recording file format: round trip, torn and corrupt tails at every offset, recover, append."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gateway.contract.payloads import Measurement
from gateway.telemetry import reader as reader_module
from gateway.telemetry.reader import RecordingReader, read_recording, recover, scan_recording
from gateway.telemetry.recording import (
    FILE_MAGIC,
    FrameStatus,
    Record,
    RecordingError,
    RecordingHeader,
    RecordKind,
    encode_frame,
    parse_frame,
)
from gateway.telemetry.writer import RecordingWriter

HEADER = RecordingHeader(rig_id="sim0", created_wall_s=1000.0, meta={"test": True})


def meas_record(seq: int, t: float | None = None) -> Record:
    t = seq * 0.02 if t is None else t
    meas = Measurement(t=t, seq=seq, wob_kg=20.0 + seq, hookload_kg=120.0, block_pos_m=0.5 + seq * 1e-4,
                       hoist_vel_m_s=1e-4, rpm=200.0, torque_nm=3.0, flow_lpm=10.0, on_bottom=True)
    return Record("rig/sim0/meas", RecordKind.PUT, 1000.0 + t, meas.to_payload(), encoding="application/msgpack",
                  timestamp=f"{7718606099852342880 + seq}/ba6b59c8", source="ba6b59c8")


def write_file(path: Path, records: list[Record]) -> list[int]:
    """Write ``records``; return the file size after the header and after each record."""
    sizes = []
    with RecordingWriter(path, HEADER) as w:
        sizes.append(w.bytes_written)
        for r in records:
            w.write(r)
            sizes.append(w.bytes_written)
    assert path.stat().st_size == sizes[-1]
    return sizes


def test_round_trip_keeps_every_field(tmp_path: Path) -> None:
    records = [meas_record(i) for i in range(5)]
    records.append(Record("rig/sim0/alive/gateway", RecordKind.ALIVE, 1001.5))
    records.append(Record("rig/sim0/meas", RecordKind.DELETE, 1001.6, source_sn=7))
    path = tmp_path / "a.rbrec"
    write_file(path, records)
    assert list(read_recording(path)) == records
    report = scan_recording(path)
    assert report.header == HEADER
    assert report.records == len(records)
    assert report.status is FrameStatus.END and report.dropped_bytes == 0 and not report.clean_end


def test_end_record_marks_clean_end(tmp_path: Path) -> None:
    path = tmp_path / "a.rbrec"
    write_file(path, [meas_record(0), Record("rig/sim0", RecordKind.END, 1002.0)])
    assert scan_recording(path).clean_end


def test_torn_last_record_at_every_offset(tmp_path: Path) -> None:
    records = [meas_record(i) for i in range(4)]
    full = tmp_path / "full.rbrec"
    sizes = write_file(full, records)
    data = full.read_bytes()
    before_last = sizes[-2]
    for cut in range(before_last, len(data)):
        path = tmp_path / "torn.rbrec"
        path.write_bytes(data[:cut])
        got = list(read_recording(path))
        assert got == records[:-1], cut
        report = scan_recording(path)
        assert report.valid_bytes == before_last
        assert report.dropped_bytes == cut - before_last
        assert report.status is (FrameStatus.END if cut == before_last else FrameStatus.TORN)


def test_corrupt_byte_anywhere_in_last_record_stops_before_it(tmp_path: Path) -> None:
    records = [meas_record(i) for i in range(3)]
    full = tmp_path / "full.rbrec"
    sizes = write_file(full, records)
    data = full.read_bytes()
    for offset in range(sizes[-2], len(data)):
        bad = bytearray(data)
        bad[offset] ^= 0x41
        path = tmp_path / "bad.rbrec"
        path.write_bytes(bytes(bad))
        assert list(read_recording(path)) == records[:-1], offset
        report = scan_recording(path)
        assert report.valid_bytes == sizes[-2]
        # A flipped length byte may make the frame look longer than the file: torn, not corrupt.
        assert report.status in (FrameStatus.CORRUPT, FrameStatus.TORN)


def test_corrupt_middle_record_keeps_everything_before(tmp_path: Path) -> None:
    records = [meas_record(i) for i in range(6)]
    path = tmp_path / "mid.rbrec"
    sizes = write_file(path, records)
    data = bytearray(path.read_bytes())
    data[sizes[3] + 20] ^= 0xFF  # inside record 3's body
    path.write_bytes(bytes(data))
    assert list(read_recording(path)) == records[:3]
    assert scan_recording(path).dropped_bytes == len(data) - sizes[3]


def test_recover_truncates_the_torn_tail_and_append_continues(tmp_path: Path) -> None:
    records = [meas_record(i) for i in range(4)]
    path = tmp_path / "r.rbrec"
    sizes = write_file(path, records)
    data = path.read_bytes()
    path.write_bytes(data[: sizes[-2] + 7])
    report = recover(path)
    assert report.dropped_bytes == 7 and report.records == 3
    assert path.stat().st_size == sizes[-2]
    assert scan_recording(path).dropped_bytes == 0
    with RecordingWriter(path, HEADER, append=True) as w:
        w.write(meas_record(3))
        w.write(meas_record(4))
    assert [r.payload for r in read_recording(path)] == [r.payload for r in records] + [meas_record(4).payload]


def test_append_refuses_another_rigs_file(tmp_path: Path) -> None:
    path = tmp_path / "r.rbrec"
    write_file(path, [meas_record(0)])
    with pytest.raises(RecordingError, match="sim0"):
        RecordingWriter(path, RecordingHeader(rig_id="rig7", created_wall_s=0.0), append=True)


@pytest.mark.parametrize("cut", range(0, 40, 3))
def test_torn_header_is_recovered_to_an_empty_file(tmp_path: Path, cut: int) -> None:
    path = tmp_path / "h.rbrec"
    write_file(path, [])
    data = path.read_bytes()
    assert cut < len(data)
    path.write_bytes(data[:cut])
    assert list(read_recording(path)) == []
    report = recover(path)
    assert report.header is None and report.records == 0
    assert path.stat().st_size == 0
    with RecordingWriter(path, HEADER, append=True) as w:
        w.write(meas_record(0))
    assert list(read_recording(path)) == [meas_record(0)]


def test_not_a_recording_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    path.write_text("t,wob_kg\n0,1\n")
    with pytest.raises(RecordingError, match="not a rigbus recording"):
        list(read_recording(path))


def test_unsupported_version_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "v.rbrec"
    path.write_bytes(FILE_MAGIC + encode_frame(RecordingHeader("sim0", 0.0, version=99).to_body()))
    with pytest.raises(RecordingError, match="version 99"):
        list(read_recording(path))


def test_fsync_every_counts_records(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path / "f.rbrec", HEADER, fsync_every=2) as w:
        w.write(meas_record(0))
        assert w._since_sync == 1
        w.write(meas_record(1))
        assert w._since_sync == 0


def test_large_file_crosses_read_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reader_module, "READ_CHUNK_BYTES", 64)  # frames straddle every chunk boundary
    records = [meas_record(i) for i in range(50)]
    path = tmp_path / "big.rbrec"
    write_file(path, records)
    assert list(read_recording(path)) == records


@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(garbage=st.binary(max_size=64))
def test_garbage_tail_never_raises_and_never_invents_records(tmp_path: Path, garbage: bytes) -> None:
    path = tmp_path / "g.rbrec"
    records = [meas_record(i) for i in range(2)]
    sizes = write_file(path, records)
    with open(path, "ab") as f:
        f.write(garbage)
    got = list(read_recording(path))
    assert got == records
    assert scan_recording(path).valid_bytes == sizes[-1]


@given(body=st.binary(max_size=200))
def test_parse_frame_round_trips(body: bytes) -> None:
    frame = encode_frame(body)
    assert parse_frame(b"xx" + frame, 2) == (FrameStatus.OK, body, 2 + len(frame))
    for cut in range(len(frame)):
        assert parse_frame(frame[:cut], 0)[0] in (FrameStatus.TORN, FrameStatus.END)


def test_a_file_growing_while_read_never_reports_negative_drops(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reader_module, "READ_CHUNK_BYTES", 256)
    path = tmp_path / "live.rbrec"
    writer = RecordingWriter(path, HEADER)
    writer.write(meas_record(0))
    reader = RecordingReader(path)
    got = []
    for i, record in enumerate(reader):
        got.append(record)
        if i < 5:
            writer.write(meas_record(i + 1))  # the recorder keeps appending while we read
    writer.close()
    assert got == [meas_record(i) for i in range(6)]
    assert reader.report.dropped_bytes == 0 and reader.report.valid_bytes == path.stat().st_size
