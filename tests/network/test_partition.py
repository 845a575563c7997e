"""Across a real network: the rig on its own host, a control room and a remote reader, a partition.

Hosts are network namespaces (``tests/support/topology.py``): ``rig1`` runs the bench (simrig,
gateway, controller) and the rig's Zenoh router (``python -m gateway.router``); ``control`` runs
the control-room router, connected to the rig's, and the recorder; ``remote`` runs a plain client
subscriber. The rig1–control link is cut for 5 s and for 30 s while drilling. Judged from the
outside (the MCAP file read with the ``mcap`` library, the remote subscriber's log, the bench's
own recording on the rig):

- drilling goes on unaffected: the gateway never leaves ACTIVE in the rig-side recording;
- the control-room recording holds every ``meas`` ``seq`` of the run (0 lost) — what the cut kept
  from it live is recovered from the gateway's publisher cache after the heal;
- live data reaches the remote host again within 2 s of the heal.

A partition table is printed (``pytest -s``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.support.topology import Topology, can_make_namespaces, remove_stale

pytestmark = [pytest.mark.network, pytest.mark.timeout(420)]

OK, WHY = can_make_namespaces()
RIG_ID = "sim0"
PORT = 7447
#: Remote reader: prints one JSON line per meas (wall receive time, seq), flushed.
REMOTE_READER = (
    "import json, sys, time, zenoh, msgpack\n"
    "from gateway.contract.cli_options import make_config\n"
    "s = zenoh.open(make_config(mode='client', connect=[sys.argv[1]]))\n"
    "def on(sample):\n"
    "    m = msgpack.unpackb(sample.payload.to_bytes())\n"
    "    print(json.dumps([time.time(), m['seq'], m['state']]), flush=True)\n"
    "sub = s.declare_subscriber(sys.argv[2], on)\n"
    "print('READY', flush=True)\n"
    "time.sleep(float(sys.argv[3]))\n"
    "s.close()\n"
)


def _meas_seqs(path: Path) -> list[tuple[int, int, str]]:
    """(seq, log_time_ns, state) of every meas message in an MCAP file, read with the mcap library."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, _channel, message in reader.iter_messages(topics=[f"rig/{RIG_ID}/meas"], log_time_order=False):
            m = json.loads(message.data)
            out.append((int(m["seq"]), message.log_time, str(m["state"])))
    return out


def _remote_lines(log: str) -> list[tuple[float, int, str]]:
    rows = []
    for line in log.splitlines():
        if line.startswith("["):
            wall, seq, state = json.loads(line)
            rows.append((float(wall), int(seq), str(state)))
    return rows


@pytest.mark.skipif(not OK, reason=f"cannot make network namespaces here: {WHY}")
def test_a_partition_loses_no_meas_and_drilling_goes_on(tmp_path: Path) -> None:
    remove_stale()
    py = sys.executable
    cuts_s = (5.0, 30.0)
    with Topology(tmp_path / "logs") as topo:
        rig_addr = topo.addr("rig1", "control")
        control_addr = topo.addr("control", "remote")
        rig_router = topo.start("rig1", "rig-router", [
            py, "-m", "gateway.router", "-l", f"tcp/{rig_addr}:{PORT}", "-e", f"tcp/127.0.0.1:{PORT + 1}"])
        bench = topo.start("rig1", "bench", [
            py, "-m", "simrig", "bench", "--speed", "1", "--duration", "400", "--out", str(tmp_path / "runs"),
            "-l", f"tcp/127.0.0.1:{PORT + 1}", "--rig-id", RIG_ID])
        control_router = topo.start("control", "control-router", [
            py, "-m", "gateway.router", "-l", f"tcp/127.0.0.1:{PORT}", "-l", f"tcp/{control_addr}:{PORT}",
            "-e", f"tcp/{rig_addr}:{PORT}"])
        for router in (rig_router, control_router):
            assert topo.wait_log(router, "ready", 60), router.log()
        recording = tmp_path / "control.mcap"
        recorder = topo.start("control", "recorder", [
            py, "-m", "gateway.telemetry", "record", "--out", str(recording), "-m", "client",
            "-e", f"tcp/127.0.0.1:{PORT}", "--rig-id", RIG_ID, "--quiet", "--history", "5000"])
        remote = topo.start("remote", "remote-reader", [
            py, "-c", REMOTE_READER, f"tcp/{control_addr}:{PORT}", f"rig/{RIG_ID}/meas", "300"])
        assert topo.wait_log(remote, "READY", 60), remote.log()
        # Drilling: wait until the controller has the bit on bottom (gateway ACTIVE at the remote end).
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            rows = _remote_lines(remote.log())
            if len([r for r in rows if r[2] == "ACTIVE"]) > 250:
                break
            assert bench.alive(), bench.log()[-3000:]
            time.sleep(1.0)
        else:
            pytest.fail(f"no drilling seen from the remote host:\n{bench.log()[-3000:]}\n{remote.log()[-2000:]}")
        table = []
        for cut_s in cuts_s:
            before_row = _remote_lines(remote.log())[-1]
            assert before_row[2] == "ACTIVE", f"not drilling before the {cut_s} s cut: {before_row}"
            before = before_row[1]
            t_cut = time.time()
            topo.cut("rig1", "control")
            time.sleep(cut_s)
            topo.heal("rig1", "control")
            t_heal = time.time()
            deadline = time.monotonic() + 20
            resumed = None
            while time.monotonic() < deadline and resumed is None:
                after = [r for r in _remote_lines(remote.log()) if r[0] > t_heal]
                if after:
                    resumed = after[0][0] - t_heal
                time.sleep(0.05)
            time.sleep(5.0)  # let the recorder ask the gateway's cache for what it missed
            table.append({"cut_s": cut_s, "t_cut": t_cut, "t_heal": t_heal, "seq_before": before,
                          "resume_s": resumed})
        for proc in (recorder, remote):
            proc.stop(timeout_s=10)
        assert bench.alive(), "the bench ended during the partitions:\n" + bench.log()[-3000:]
        bench.stop(timeout_s=30)
        for proc in (control_router, rig_router):
            proc.stop()
        remote_rows = _remote_lines(remote.log())
        rec = _meas_seqs(recording)
    assert rec, "the control-room recording holds no meas"
    seqs = sorted({s for s, _, _ in rec})
    first, last = seqs[0], seqs[-1]
    missing = sorted(set(range(first, last + 1)) - set(seqs))
    recorded = set(seqs)
    state_by_seq = {s: state for s, _, state in rec}
    lines = ["", "| cut (wall s) | samples missed live (remote) | recovered (control recording) | lost | "
             "live data back after heal (s) |", "|---:|---:|---:|---:|---:|"]
    for row in table:
        # The samples published while the link was down: from the last one the remote host saw
        # before the cut to the first one it saw after the heal.
        after_heal = [s for w, s, _ in remote_rows if w > row["t_heal"]]
        cut_range = range(row["seq_before"] + 1, after_heal[0] if after_heal else last + 1)
        live = {s for w, s, _ in remote_rows}
        heal_ns = int(row["t_heal"] * 1e9)
        late = {s for s, log_ns, _ in rec if log_ns >= heal_ns and s in cut_range}
        lost = [s for s in cut_range if s not in recorded]
        row["lost"] = len(lost)
        row["states"] = {state_by_seq[s] for s in cut_range if s in state_by_seq}
        resume = "never" if row["resume_s"] is None else f"{row['resume_s']:.2f}"
        lines.append(f"| {row['cut_s']:.0f} | {sum(1 for s in cut_range if s not in live)} | {len(late)} | "
                     f"{len(lost)} | {resume} |")
    print("\n".join(lines))
    assert not missing, f"{len(missing)} meas seq missing from the control-room recording, e.g. {missing[:10]}"
    for row in table:
        assert row["resume_s"] is not None and row["resume_s"] <= 2.0, f"live data back after {row['resume_s']} s"
        # The controller is local to the rig: a cut of the control-room link changes nothing there.
        assert row["states"] == {"ACTIVE"}, f"the gateway left ACTIVE during the {row['cut_s']} s cut: {row['states']}"
