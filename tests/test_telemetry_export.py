"""CSV export: one row per meas, controller state merged as of rig time, WITS header, bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from gateway.contract.payloads import Measurement, pack
from gateway.telemetry.cli import main
from gateway.telemetry.export import MEAS_COLUMNS, export_csv
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind
from gateway.telemetry.tables import AsOfTrack, flatten_controller
from gateway.telemetry.writer import RecordingWriter

HEADER = RecordingHeader(rig_id="sim0", created_wall_s=0.0)


def meas(seq: int, t: float, **extra: Any) -> Record:
    m = Measurement(t=t, seq=seq, wob_kg=20.0 + seq, hookload_kg=140.0, block_pos_m=0.1 * seq, hoist_vel_m_s=0.001,
                    rpm=200.0, torque_nm=2.0 + seq / 10, flow_lpm=10.0, on_bottom=seq > 0, state="drilling",
                    extra=extra)
    return Record("rig/sim0/meas", RecordKind.PUT, 100.0 + t, m.to_payload())


def ctl(seq: int, t: float, **fields: Any) -> Record:
    return Record("rig/sim0/state/controller", RecordKind.PUT, 100.0 + t, pack({"t": t, "seq": seq, **fields}))


def write(path: Path, records: list[Record]) -> Path:
    with RecordingWriter(path, HEADER) as w:
        for r in records:
            w.write(r)
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_rows_merge_the_latest_controller_state_by_rig_time(tmp_path: Path) -> None:
    records = [
        meas(0, 0.0),
        # The controller's state for t=1.0 arrives *before* meas t=0.5 (arrival order differs
        # from rig time): the as-of join must not use it for t=0.5.
        ctl(0, 1.0, phase="es", wob0=22.0, rpm0=200.0, rop_m_h=3.6, mse_mpa=40.0, objective=-1.5,
            gradients={"wob": 0.01, "rpm": -0.2}, torque_limit=False),
        meas(1, 0.5),
        meas(2, 1.0),
        ctl(1, 1.5, phase="es", wob0=23.0, objective=-1.6, torque_limit=True),
        meas(3, 2.0, bit_depth_m=1.25),
        Record("rig/sim0/alive/gateway", RecordKind.ALIVE, 103.0),
        Record("rig/sim0/state/gateway", RecordKind.PUT, 103.0, pack({"t": 2.0, "seq": 0, "state": "drilling"})),
    ]
    src = write(tmp_path / "r.rbrec", records)
    out = tmp_path / "r.csv"
    assert export_csv(src, out) == 4
    rows = read_csv(out)
    assert list(rows[0])[: len(MEAS_COLUMNS)] == list(MEAS_COLUMNS)
    assert [r["t"] for r in rows] == ["0.0", "0.5", "1.0", "2.0"]
    assert [r["seq"] for r in rows] == ["0", "1", "2", "3"]
    assert [r["wob0_kg"] for r in rows] == ["", "", "22.0", "23.0"]
    assert [r["ctl_t"] for r in rows] == ["", "", "1.0", "1.5"]
    assert [r["phase"] for r in rows] == ["", "", "es", "es"]
    assert [r["grad_wob"] for r in rows] == ["", "", "0.01", ""]  # the t=1.5 state has no gradients
    assert [r["rop_m_h"] for r in rows] == ["", "", "3.6", ""]
    assert [r["ctl_torque_limit"] for r in rows] == ["", "", "0", "1"]
    assert [r["on_bottom"] for r in rows] == ["0", "1", "1", "1"]
    assert rows[3]["bit_depth_m"] == "1.25" and rows[0]["bit_depth_m"] == ""
    assert rows[1]["wob_kg"] == "21.0" and rows[1]["state"] == "drilling"


def test_wits_export_is_in_wits_units_with_the_unit_in_the_header(tmp_path: Path) -> None:
    src = write(tmp_path / "r.rbrec", [meas(0, 0.0), ctl(0, 0.0, rop_m_h=1.0, depth_m=0.1234, max_depth_m=0.2),
                                       meas(1, 0.02)])
    out = tmp_path / "w.csv"
    assert export_csv(src, out, wits=True) == 2
    header = out.read_text().splitlines()[0].split(",")
    for name in ("BPOS [M]", "HKLA [KDN]", "WOBA [KDN]", "TQA [KNM]", "RPMA [RPM]", "ROPA [M/HR]", "MFIA [L/M]",
                 "DBTM [M]", "DMEA [M]"):
        assert name in header, name
    assert "wob_kg" not in header and "t" in header
    row = read_csv(out)[1]
    # 21 kg on the bit is 21 * 9.80665 N = 0.0205940 kdaN; 2.1 N.m is 0.0021 kN.m.
    assert row["WOBA [KDN]"] == "0.02059" and row["HKLA [KDN]"] == "0.13729"
    assert row["TQA [KNM]"] == "0.0021" and row["RPMA [RPM]"] == "200.0" and row["ROPA [M/HR]"] == "1.0"
    assert row["DBTM [M]"] == "0.1234" and row["DMEA [M]"] == "0.2"


def test_csv_floats_are_rounded_to_their_unit(tmp_path: Path) -> None:
    m = Measurement(t=0.1 + 0.2, seq=0, wob_kg=-0.7970000000000006, hookload_kg=140.00000000000003,
                    block_pos_m=0.123456789, hoist_vel_m_s=1.23456789e-4, rpm=199.99999999, torque_nm=2.123456789,
                    flow_lpm=10.0, on_bottom=True, extra={"torque_filt_nm": -1e-12})
    src = write(tmp_path / "r.rbrec", [Record("rig/sim0/meas", RecordKind.PUT, 1.0, m.to_payload()),
                                       ctl(0, 0.0, objective=-1.23456789123, grad_wob=1.234567891e-5)])
    out = tmp_path / "r.csv"
    export_csv(src, out)
    row = read_csv(out)[0]
    assert (row["t"], row["wob_kg"], row["hookload_kg"], row["block_pos_m"]) == ("0.3", "-0.797", "140.0", "0.12346")
    assert (row["hoist_vel_m_s"], row["rpm"], row["torque_nm"]) == ("0.000123", "200.0", "2.1235")
    assert row["torque_filt_nm"] == "0.0"  # no "-0.0"
    assert row["objective"] == "-1.234568" and row["grad_wob"] == "1.234568e-05"


def test_parquet_has_types_units_and_the_as_of_join(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    records = [meas(0, 0.0), ctl(0, 1.0, phase="es", wob0_kg=22.0, reactive_active=True), meas(1, 0.5),
               meas(2, 1.0), meas(3, 2.0)]
    src = write(tmp_path / "r.rbrec", records)
    out = tmp_path / "r.parquet"
    assert main(["export", str(src), "--out", str(out)]) == 0
    table = pq.read_table(out)
    assert table.num_rows == 4
    schema = table.schema
    assert schema.field("wob_kg").metadata == {b"unit": b"kg"} and str(schema.field("wob_kg").type) == "double"
    assert schema.field("block_pos_m").metadata == {b"unit": b"m"}
    assert schema.field("hoist_vel_m_s").metadata == {b"unit": b"m/s"}
    assert schema.field("torque_nm").metadata == {b"unit": b"N.m"} and schema.field("rpm").metadata == {b"unit": b"rpm"}
    assert str(schema.field("seq").type) == "int64" and str(schema.field("on_bottom").type) == "bool"
    meta = json.loads(schema.metadata[b"rigbus"])
    assert meta["rig_id"] == "sim0" and meta["units"]["wob0_kg"] == "kg" and "as-of" in meta["join"]
    cols = table.to_pydict()
    assert cols["wob0_kg"] == [None, None, 22.0, 22.0]  # as of rig time: not before t = 1.0
    assert cols["phase"] == [None, None, "es", "es"] and cols["ctl_reactive_active"] == [None, None, True, True]
    assert cols["wob_kg"] == [20.0, 21.0, 22.0, 23.0]


def test_export_errors_are_one_line(tmp_path: Path, capsys) -> None:
    src = write(tmp_path / "r.rbrec", [meas(0, 0.0)])
    assert main(["export", str(src), "--out", str(tmp_path / "x.parquet"), "--wits"]) == 1
    assert main(["export", str(src)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error:") for line in err)


def test_bad_payloads_and_foreign_keys_are_skipped(tmp_path: Path) -> None:
    records = [
        Record("rig/sim0/meas", RecordKind.PUT, 1.0, b"\xc1garbage"),
        Record("rig/sim0/meas", RecordKind.PUT, 1.0, pack({"seq": 1})),  # no t
        Record("rig/sim0/meas", RecordKind.PUT, 1.0, pack({"t": float("nan"), "seq": 1})),
        Record("not/a/rig/key", RecordKind.PUT, 1.0, meas(9, 9.0).payload),
        Record("rig/other/meas", RecordKind.PUT, 1.0, meas(9, 9.0).payload),
        meas(0, 0.0),
    ]
    out = tmp_path / "b.csv"
    assert export_csv(write(tmp_path / "b.rbrec", records), out) == 1
    assert read_csv(out)[0]["seq"] == "0"


def test_torn_recording_exports_what_is_intact(tmp_path: Path) -> None:
    src = write(tmp_path / "t.rbrec", [meas(i, i * 0.02) for i in range(10)])
    data = src.read_bytes()
    src.write_bytes(data[:-5])
    assert export_csv(src, tmp_path / "t.csv") == 9


def test_flatten_controller_aliases_and_nested_maps() -> None:
    flat = flatten_controller({"t": 1.0, "seq": 4, "state": "settle", "wob0_kg": 1.0, "wob0": 2.0,
                               "gradient": {"wob": 0.5}, "constraints": {"torque": True, "stall": False},
                               "history": [1, 2]})
    assert flat == {"t": 1.0, "phase": "settle", "wob0_kg": 1.0, "grad_wob": 0.5, "constraints_torque": True,
                    "constraints_stall": False}


def test_as_of_track_keeps_out_of_order_rows_sorted() -> None:
    track = AsOfTrack()
    track.add(1.0, {"a": 1})
    track.add(3.0, {"a": 3})
    track.add(2.0, {"a": 2})
    assert track.at(0.5) is None
    assert [track.at(t)["a"] for t in (1.0, 2.5, 3.0, 99.0)] == [1, 2, 3, 3]


def test_controller_flat_state_columns(tmp_path: Path) -> None:
    """The flat map controller.loop publishes: grad_* kept, the rest prefixed ctl_, None empty."""
    state = {"phase": "es", "reason": "", "wob0_kg": 24.0, "rpm0": 200.0, "wob_sp_kg": 25.0, "rpm_sp": 200.0,
             "rop_m_h": None, "mse_mpa": None, "objective": 1.5, "grad_wob": 0.01, "grad_rpm": None,
             "grad_torque_wob": 0.14, "torque_avg_nm": 3.3, "reactive_active": True, "halts": 0}
    src = write(tmp_path / "c.rbrec", [ctl(0, 0.0, **state), meas(0, 0.0)])
    out = tmp_path / "c.csv"
    assert export_csv(src, out) == 1
    row = read_csv(out)[0]
    assert row["grad_torque_wob"] == "0.14" and row["grad_wob"] == "0.01" and row["grad_rpm"] == ""
    assert row["ctl_wob_sp_kg"] == "25.0" and row["ctl_reactive_active"] == "1" and row["ctl_halts"] == "0"
    assert row["wob0_kg"] == "24.0" and row["rop_m_h"] == "" and row["phase"] == "es"
    assert "ctl_seq" not in row and "ctl_wob0_kg" not in row


def test_parquet_without_pyarrow_names_the_extra(tmp_path: Path, monkeypatch, capsys) -> None:
    import sys

    src = write(tmp_path / "r.rbrec", [meas(0, 0.0)])
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # what an install without rigbus[parquet] has
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    assert main(["export", str(src), "--out", str(tmp_path / "x.parquet")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "install rigbus[parquet]" in err[0]
