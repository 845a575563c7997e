"""Benchmark: recorder cost per sample (decode + exact gap accounting + framed write) vs a bare framed write.

Run: ``.venv/bin/python benchmarks/telemetry_recorder_cost.py [--rig-seconds 3600] [--zenoh]``.
Builds one synthetic run of ``--rig-seconds`` of rig time (50 Hz ``meas``, 10 Hz controller
state, 2 Hz gateway state, contract payloads), then times, in the same run:

* baseline: ``RecordingWriter.write`` of every record (framing, CRC-32, one write + flush each);
* recorder path without Zenoh: ``telemetry()`` decode + ``get_seq`` + ``SequenceTracker.observe``
  + the same write (what ``Recorder.on_sample`` does per sample);
* gap accounting alone (``SequenceTracker.observe``);
* the MCAP writer (the default format: JSON encoding, zstd chunks closed every 50 records, i.e.
  1 s of 50 Hz ``meas`` as the recorder's ``flush_interval_s`` does) with the same accounting,
  and reading the MCAP back;
* reading the file back, ``export_csv`` and ``plot_recording`` of the whole run.

``--zenoh`` adds an end-to-end figure: a peer publishes ``meas`` as fast as it can (BLOCK) to a
``Recorder`` on loopback; reported are samples/s and gaps (which must be 0).
"""

from __future__ import annotations

import argparse
import os
import socket
import tempfile
import time
from pathlib import Path

from gateway.contract.payloads import ENCODING, Measurement, get_seq, pack, telemetry
from gateway.telemetry.export import export_csv
from gateway.telemetry.mcap_writer import McapRecordingWriter
from gateway.telemetry.plot import plot_recording
from gateway.telemetry.reader import read_recording
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind
from gateway.telemetry.sequence import SequenceTracker
from gateway.telemetry.writer import RecordingWriter

MEAS_HZ, CTL_HZ, GW_HZ = 50, 10, 2


def synthetic_run(rig_seconds: float) -> list[Record]:
    records = []
    n = int(rig_seconds * MEAS_HZ)
    for i in range(n):
        t = i / MEAS_HZ
        m = Measurement(t=t, seq=i, wob_kg=25.0 + (i % 13) * 0.1, hookload_kg=125.0, block_pos_m=0.5 + t * 1e-3,
                        hoist_vel_m_s=1e-3, rpm=200.0, torque_nm=3.6, flow_lpm=10.0, on_bottom=True,
                        wob_filt_kg=25.5, state="drilling")
        records.append(Record("rig/sim0/meas", RecordKind.PUT, 1e9 + t, m.to_payload(), ENCODING,
                              f"{7718606099852342880 + i}/ba6b59c8f43b4ffed9fef6b9abad561e",
                              "ba6b59c8f43b4ffed9fef6b9abad561e"))
        if i % (MEAS_HZ // CTL_HZ) == 0:
            state = {"t": t, "seq": i // (MEAS_HZ // CTL_HZ), "phase": "es", "wob0_kg": 25.0, "rpm0": 200.0,
                     "rop_m_h": 3.6, "mse_mpa": 40.0, "objective": 3.4, "gradients": {"wob": 0.01},
                     "torque_limited": False}
            records.append(Record("rig/sim0/state/controller", RecordKind.PUT, 1e9 + t, pack(state), ENCODING,
                                  None, "c0ffee/3", i))
        if i % (MEAS_HZ // GW_HZ) == 0:
            state = {"t": t, "seq": i // (MEAS_HZ // GW_HZ), "state": "drilling", "reasons": [],
                     "counters": {"crc_errors": 0, "frames_rx": i * 6}}
            records.append(Record("rig/sim0/state/gateway", RecordKind.PUT, 1e9 + t, pack(state), ENCODING))
    return records


def time_write(records: list[Record], path: Path, account: bool) -> float:
    tracker = SequenceTracker()
    t0 = time.perf_counter()
    with RecordingWriter(path, RecordingHeader("sim0", 0.0)) as w:
        for r in records:
            if account:
                tracker.observe(r.key, r.source or "?", get_seq(telemetry(r.payload)))
            w.write(r)
    elapsed = time.perf_counter() - t0
    if account:
        assert tracker.total_gaps == 0, "synthetic run must have no gaps"
    return elapsed


def time_write_mcap(records: list[Record], path: Path, flush_every: int = 50) -> float:
    tracker = SequenceTracker()
    t0 = time.perf_counter()
    with McapRecordingWriter(path, RecordingHeader("sim0", 0.0)) as w:
        for i, r in enumerate(records, 1):
            tracker.observe(r.key, r.source or "?", get_seq(telemetry(r.payload)))
            w.write(r)
            if i % flush_every == 0:
                w.flush()
    return time.perf_counter() - t0


def time_tracker(records: list[Record]) -> float:
    seqs = [(r.key, r.source or "?", get_seq(telemetry(r.payload))) for r in records]
    tracker = SequenceTracker()
    t0 = time.perf_counter()
    for key, source, seq in seqs:
        tracker.observe(key, source, seq)
    return time.perf_counter() - t0


def zenoh_end_to_end(count: int, path: Path) -> tuple[float, int, int]:
    import zenoh

    from gateway.contract.cli_options import make_config
    from gateway.telemetry.recorder import Recorder

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with zenoh.open(make_config(listen=[endpoint])) as rec_s, zenoh.open(make_config(connect=[endpoint])) as pub_s:
        with Recorder(rec_s, "sim0", path) as rec:
            pub = pub_s.declare_publisher("rig/sim0/meas", encoding=ENCODING,
                                          congestion_control=zenoh.CongestionControl.BLOCK)
            deadline = time.monotonic() + 10
            while not pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            payloads = [Measurement(t=i * 0.02, seq=i, wob_kg=25.0, hookload_kg=125.0, block_pos_m=0.5,
                                    hoist_vel_m_s=0.0, rpm=200.0, torque_nm=3.6, flow_lpm=10.0,
                                    on_bottom=True).to_payload() for i in range(count)]
            t0 = time.perf_counter()
            for p in payloads:
                pub.put(p)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                stats = rec.stats.keys.get("rig/sim0/meas")
                if stats is not None and stats.samples >= count:
                    break
                time.sleep(0.005)
            elapsed = time.perf_counter() - t0
            pub.undeclare()
        meas = rec.stats.keys.get("rig/sim0/meas")
        return elapsed, (meas.samples if meas else 0), rec.stats.gaps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig-seconds", type=float, default=3600.0, help="rig time of the synthetic run, s")
    parser.add_argument("--zenoh", action="store_true", help="also run the Zenoh end-to-end throughput case")
    parser.add_argument("--zenoh-samples", type=int, default=20000)
    args = parser.parse_args()
    records = synthetic_run(args.rig_seconds)
    n = len(records)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        plain_s = time_write(records, base / "plain.rbrec", account=False)
        full_s = time_write(records, base / "full.rbrec", account=True)
        track_s = time_tracker(records)
        size = os.path.getsize(base / "full.rbrec")
        t0 = time.perf_counter()
        read_n = sum(1 for _ in read_recording(base / "full.rbrec"))
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows = export_csv(base / "full.rbrec", base / "full.csv")
        export_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        plot_recording(base / "full.rbrec", base / "full.png")
        plot_s = time.perf_counter() - t0
        print(f"synthetic run: {args.rig_seconds:.0f} s rig time, {n} records, {size / 1e6:.1f} MB")
        print(f"{'case':<44} {'us/record':>10} {'ratio':>7}")
        print(f"{'baseline: framed write + flush':<44} {plain_s / n * 1e6:>10.2f} {1.0:>7.2f}")
        print(f"{'recorder path: decode + gaps + write':<44} {full_s / n * 1e6:>10.2f} {full_s / plain_s:>7.2f}")
        print(f"{'gap accounting alone (observe)':<44} {track_s / n * 1e6:>10.2f} {track_s / plain_s:>7.2f}")
        print(f"{'read back':<44} {read_s / read_n * 1e6:>10.2f} {read_s / plain_s:>7.2f}")
        mcap_s = time_write_mcap(records, base / "full.mcap")
        mcap_size = os.path.getsize(base / "full.mcap")
        t0 = time.perf_counter()
        mcap_n = sum(1 for _ in read_recording(base / "full.mcap"))
        mcap_read_s = time.perf_counter() - t0
        print(f"{'MCAP recorder path: decode + gaps + write':<44} {mcap_s / n * 1e6:>10.2f} {mcap_s / plain_s:>7.2f}")
        print(f"{'MCAP read back':<44} {mcap_read_s / mcap_n * 1e6:>10.2f} {mcap_read_s / plain_s:>7.2f}")
        print(f"MCAP file: {mcap_size / 1e6:.1f} MB ({mcap_size / size:.2f} of the .rbrec)")
        print(f"recorder CPU per hour of rig time: {full_s * 3600 / args.rig_seconds:.1f} s (.rbrec), "
              f"{mcap_s * 3600 / args.rig_seconds:.1f} s (MCAP)")
        print(f"export_csv: {rows} rows in {export_s:.1f} s; plot_recording: {plot_s:.1f} s")
        if args.zenoh:
            elapsed, got, gaps = zenoh_end_to_end(args.zenoh_samples, base / "zenoh.rbrec")
            print(f"zenoh end to end: {got}/{args.zenoh_samples} meas recorded in {elapsed:.2f} s "
                  f"({got / elapsed:.0f} samples/s, {got / elapsed / MEAS_HZ:.0f}x the 50 Hz rig rate), gaps {gaps}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
