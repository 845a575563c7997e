"""CSV export: one row per meas, controller state merged as of rig time, WITS header, bad input."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from gateway.contract.payloads import Measurement, pack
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


def test_wits_header_uses_mnemonics(tmp_path: Path) -> None:
    src = write(tmp_path / "r.rbrec", [meas(0, 0.0), ctl(0, 0.0, rop_m_h=1.0), meas(1, 0.02)])
    out = tmp_path / "w.csv"
    assert export_csv(src, out, wits=True) == 2
    header = out.read_text().splitlines()[0].split(",")
    for mnemonic in ("BPOS", "HKLA", "WOBA", "TQA", "RPMA", "ROPA", "MFIA"):
        assert mnemonic in header
    assert "wob_kg" not in header and "t" in header
    rows = read_csv(out)
    assert rows[1]["WOBA"] == "21.0" and rows[1]["ROPA"] == "1.0"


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
