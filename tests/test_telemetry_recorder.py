"""Recorder against real Zenoh peers on loopback: raw records, exact gap accounting, liveliness."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgpack
import pytest
import zenoh
import zenoh.ext

from gateway.contract.cli_options import make_config
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.reader import read_recording, scan_recording
from gateway.telemetry.recorder import Recorder, RecorderConfig
from gateway.telemetry.recording import RecordKind

KEYS = RigKeys("sim0")
WAIT_S = 10.0


def meas_payload(seq: int) -> bytes:
    return Measurement(t=seq * 0.02, seq=seq, wob_kg=25.0, hookload_kg=130.0, block_pos_m=1.0, hoist_vel_m_s=0.0,
                       rpm=200.0, torque_nm=3.5, flow_lpm=10.0, on_bottom=True).to_payload()


def wait_for(cond: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    """Poll ``cond`` (bounded): the recorder runs in zenoh's threads."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def wait_matched(pub: zenoh.Publisher) -> None:
    assert wait_for(lambda: pub.matching_status.matching), "the recorder's subscriber was never matched"


@pytest.fixture
def peers(zenoh_config: Callable[..., zenoh.Config],
          zenoh_endpoint: str) -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """(recorder session, publisher session), two real peers on loopback."""
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as rec, \
            zenoh.open(zenoh_config(connect=[zenoh_endpoint])) as pub:
        yield rec, pub


@pytest.mark.parametrize("advanced", [True, False], ids=["advanced-subscriber", "plain-subscriber"])
def test_records_every_sample_raw_and_counts_gaps_exactly(peers, tmp_path: Path, advanced: bool) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "run.rbrec"
    sent = [s for s in range(200) if s not in (50, 51, 52, 120)]  # two gaps, 4 samples missing
    with Recorder(rec_session, "sim0", path, RecorderConfig(advanced=advanced, fsync_interval_s=0.05)) as rec:
        pub = pub_session.declare_publisher(KEYS.meas, encoding=ENCODING,
                                            congestion_control=zenoh.CongestionControl.BLOCK)
        state = pub_session.declare_publisher(KEYS.state_gateway, encoding=ENCODING,
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matched(pub)
        state_seq = 0
        for seq in sent:
            pub.put(meas_payload(seq))
            if seq % 25 == 0:
                state.put(pack({"t": seq * 0.02, "seq": state_seq, "state": "drilling", "reasons": []}))
                state_seq += 1
        assert wait_for(lambda: rec.stats.keys.get(KEYS.meas) is not None
                        and rec.stats.keys[KEYS.meas].samples == len(sent))
        # The file is readable while it is being written: every record so far is already there.
        live = scan_recording(path)
        assert live.records == rec.stats.records and live.dropped_bytes == 0 and not live.clean_end
        pub.undeclare()
        state.undeclare()
    stats = rec.stats
    meas = stats.keys[KEYS.meas]
    assert (meas.gaps, meas.missed, meas.restarts, meas.duplicates) == (2, 4, 0, 0)
    assert stats.keys[KEYS.state_gateway].gaps == 0 and stats.keys[KEYS.state_gateway].samples == state_seq == 7
    assert stats.gaps == 2 and stats.missed_seq == 4 and stats.bad_payloads == 0

    records = list(read_recording(path))
    meas_records = [r for r in records if r.key == KEYS.meas]
    assert [r.payload for r in meas_records] == [meas_payload(s) for s in sent]
    assert all(r.kind is RecordKind.PUT and r.encoding == ENCODING for r in meas_records)
    # Timestamping is on (make_config): the publisher's zid identifies the stream.
    assert {r.source for r in meas_records} == {str(pub_session.zid())}
    assert records[-1].kind is RecordKind.END
    summary = msgpack.unpackb(records[-1].payload)
    assert summary["gaps"] == 2 and summary["keys"][KEYS.meas]["missed"] == 4
    report = scan_recording(path)
    assert report.clean_end and report.dropped_bytes == 0
    assert stats.bytes == path.stat().st_size and stats.records == report.records


def test_liveliness_appearing_and_going_is_recorded(peers, tmp_path: Path) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "alive.rbrec"
    early = pub_session.liveliness().declare_token(KEYS.alive_gateway)  # before the recorder: history
    with Recorder(rec_session, "sim0", path) as rec:
        assert wait_for(lambda: rec.stats.liveliness_events >= 1)
        late = pub_session.liveliness().declare_token(KEYS.alive_controller)
        assert wait_for(lambda: rec.stats.liveliness_events >= 2)
        early.undeclare()
        assert wait_for(lambda: rec.stats.liveliness_events >= 3)
        late.undeclare()
        assert wait_for(lambda: rec.stats.liveliness_events >= 4)
    events = [(r.key, r.kind) for r in read_recording(path) if r.kind in (RecordKind.ALIVE, RecordKind.DEAD)]
    assert events == [(KEYS.alive_gateway, RecordKind.ALIVE), (KEYS.alive_controller, RecordKind.ALIVE),
                      (KEYS.alive_gateway, RecordKind.DEAD), (KEYS.alive_controller, RecordKind.DEAD)]


def test_gateway_config_is_queried_when_the_gateway_appears(peers, tmp_path: Path) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "config.rbrec"
    config = pack({"rig_id": "sim0", "contract_version": "v0", "dbc_sha256": "ab" * 32})
    tare_queries: list[str] = []
    with pub_session.declare_queryable(KEYS.config_gateway, lambda q: q.reply(KEYS.config_gateway, config)), \
            pub_session.declare_queryable(KEYS.tare, lambda q: tare_queries.append(str(q.selector))), \
            Recorder(rec_session, "sim0", path) as rec:
        token = pub_session.liveliness().declare_token(KEYS.alive_gateway)
        assert wait_for(lambda: rec.stats.config_replies == 1)
        token.undeclare()
        assert wait_for(lambda: rec.stats.liveliness_events == 2)
        token = pub_session.liveliness().declare_token(KEYS.alive_gateway)  # a gateway restart
        assert wait_for(lambda: rec.stats.config_replies == 2)
        token.undeclare()
    replies = [r for r in read_recording(path) if r.kind is RecordKind.REPLY]
    assert [(r.key, r.payload) for r in replies] == [(KEYS.config_gateway, config)] * 2
    assert tare_queries == [] and rec.stats.bad_payloads == 0


def test_bad_payload_is_recorded_and_counted_not_fatal(peers, tmp_path: Path) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "bad.rbrec"
    with Recorder(rec_session, "sim0", path) as rec:
        pub = pub_session.declare_publisher(KEYS.meas, congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matched(pub)
        pub.put(b"\xc1 not msgpack")
        pub.put(pack({"t": 1.0, "seq": -3}))
        for seq in range(5):
            pub.put(meas_payload(seq))
        assert wait_for(lambda: rec.stats.records >= 7)
        pub.undeclare()
    assert rec.stats.bad_payloads == 2
    meas = rec.stats.keys[KEYS.meas]
    assert meas.no_seq == 2 and meas.gaps == 0 and meas.samples == 7
    assert [r.payload for r in read_recording(path)][:2] == [b"\xc1 not msgpack", pack({"t": 1.0, "seq": -3})]


def test_advanced_publisher_restart_is_a_restart_not_a_gap(peers, tmp_path: Path) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "adv.rbrec"
    with Recorder(rec_session, "sim0", path) as rec:
        for run in range(2):
            pub = zenoh.ext.declare_advanced_publisher(
                pub_session, KEYS.state_controller, encoding=ENCODING,
                congestion_control=zenoh.CongestionControl.BLOCK,
                cache=zenoh.ext.CacheConfig(max_samples=10),
                sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=0.1, sporadic_heartbeat=None),
                publisher_detection=True)
            probe = pub_session.declare_publisher(KEYS.state_controller)  # for matching status only
            wait_matched(probe)
            probe.undeclare()
            for seq in range(30):
                pub.put(pack({"t": seq * 1.0, "seq": seq, "phase": "es", "wob0_kg": 20.0 + seq}))
            assert wait_for(lambda run=run: rec.stats.keys.get(KEYS.state_controller) is not None
                            and rec.stats.keys[KEYS.state_controller].samples >= 30 * (run + 1))
            pub.undeclare()
    ctl = rec.stats.keys[KEYS.state_controller]
    assert ctl.samples == 60 and ctl.gaps == 0 and ctl.missed == 0
    assert ctl.publishers == 2 and ctl.restarts == 1
    assert rec.stats.missed_samples == 0
    sources = [r.source for r in read_recording(path) if r.key == KEYS.state_controller]
    assert len(set(sources)) == 2 and all(s.startswith(str(pub_session.zid()) + "/") for s in sources)
    sns = [r.source_sn for r in read_recording(path) if r.key == KEYS.state_controller]
    assert sns == list(range(30)) * 2


def test_other_rigs_are_not_recorded(peers, tmp_path: Path) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "one.rbrec"
    with Recorder(rec_session, "sim0", path) as rec:
        other = pub_session.declare_publisher(RigKeys("rig2").meas, congestion_control=zenoh.CongestionControl.BLOCK)
        mine = pub_session.declare_publisher(KEYS.meas, congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matched(mine)
        other.put(meas_payload(0))
        mine.put(meas_payload(0))
        assert wait_for(lambda: rec.stats.records >= 1)
        other.undeclare()
        mine.undeclare()
    assert {r.key for r in read_recording(path) if r.kind is RecordKind.PUT} == {KEYS.meas}


def test_write_error_stops_recording_and_surfaces(peers, tmp_path: Path) -> None:
    rec_session, pub_session = peers
    rec = Recorder(rec_session, "sim0", tmp_path / "e.rbrec", RecorderConfig(fsync_interval_s=0))
    rec.start()
    pub = pub_session.declare_publisher(KEYS.meas, congestion_control=zenoh.CongestionControl.BLOCK)
    wait_matched(pub)
    pub.put(meas_payload(0))
    assert wait_for(lambda: rec.stats.records == 1)
    # The disk fills up under the recorder: /dev/full fails every write with ENOSPC.
    rec._writer._file.close()
    rec._writer._file = open("/dev/full", "wb", buffering=0)  # noqa: SIM115
    pub.put(meas_payload(1))
    assert wait_for(lambda: rec.exception is not None)
    pub.put(meas_payload(2))  # later samples are dropped, not crashing zenoh's thread
    pub.undeclare()
    rec.stop()
    assert rec.stats.records == 1
    with pytest.raises(OSError):
        rec.check()
    assert [r.payload for r in read_recording(tmp_path / "e.rbrec")] == [meas_payload(0)]


class CuttableLink:
    """A loopback TCP forwarder between two Zenoh peers whose connections the test can cut.

    Cutting closes every forwarded connection and refuses new ones until ``heal``: the peers see
    a real link loss (not a mock), and what is published meanwhile never reaches the recorder.
    """

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.accepting = threading.Event()
        self.accepting.set()
        self._lock = threading.Lock()
        self._conns: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except OSError:
                return  # closed
            if not self.accepting.is_set():
                conn.close()
                continue
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            with self._lock:
                self._conns += [conn, upstream]
            for src, dst in ((conn, upstream), (upstream, conn)):
                threading.Thread(target=self._pipe, args=(src, dst), daemon=True).start()

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass  # the other direction was cut
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        self.accepting.clear()
        with self._lock:
            for s in self._conns:
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
                s.close()
            self._conns.clear()

    def heal(self) -> None:
        self.accepting.set()

    def close(self) -> None:
        self.cut()
        self.listener.close()


@pytest.mark.parametrize("cache", [False, True], ids=["no-cache", "publisher-cache"])
def test_link_loss_is_reported_or_recovered(tmp_path: Path, port: int, cache: bool) -> None:
    """Without a publisher cache the outage is a seq gap and a zenoh-ext Miss, both exact; with one,
    the AdvancedSubscriber recovers the lost samples and the recording (MCAP, the default format)
    has no gap at all."""
    pub_port = port
    with zenoh.open(make_config(listen=[f"tcp/127.0.0.1:{pub_port}"])) as pub_session:
        link = CuttableLink(pub_port)
        try:
            with zenoh.open(make_config(connect=[f"tcp/127.0.0.1:{link.port}"])) as rec_session, \
                    Recorder(rec_session, "sim0", tmp_path / "cut.mcap") as rec:
                pub = zenoh.ext.declare_advanced_publisher(
                    pub_session, KEYS.meas, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK,
                    cache=zenoh.ext.CacheConfig(max_samples=100) if cache else None,
                    sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=0.1, sporadic_heartbeat=None),
                    publisher_detection=True)
                probe = pub_session.declare_publisher(KEYS.meas)
                wait_matched(probe)
                for seq in range(5):
                    pub.put(meas_payload(seq))
                assert wait_for(lambda: rec.stats.records >= 5)
                link.cut()
                assert wait_for(lambda: not probe.matching_status.matching), "the link was not cut"
                for seq in range(5, 12):  # lost: no route to the recorder
                    pub.put(meas_payload(seq))
                link.heal()
                wait_matched(probe)  # the recorder's session reconnected
                probe.undeclare()
                for seq in range(12, 15):
                    pub.put(meas_payload(seq))
                expected = 15 if cache else 8
                assert wait_for(lambda: rec.stats.keys[KEYS.meas].samples >= expected
                                and (cache or rec.stats.missed_samples >= 7))
                pub.undeclare()
        finally:
            link.close()
    meas = rec.stats.keys[KEYS.meas]
    seqs = [msgpack.unpackb(r.payload)["seq"] for r in read_recording(tmp_path / "cut.mcap") if r.key == KEYS.meas]
    if cache:
        assert seqs == list(range(15))
        assert (meas.gaps, meas.missed, rec.stats.missed_samples) == (0, 0, 0)
        return
    assert seqs == [0, 1, 2, 3, 4, 12, 13, 14]
    assert (meas.samples, meas.gaps, meas.missed) == (8, 1, 7)
    assert rec.stats.missed_samples == 7 and rec.stats.miss_events == 1
    misses = [r for r in read_recording(tmp_path / "cut.mcap") if r.kind is RecordKind.MISS]
    assert len(misses) == 1 and msgpack.unpackb(misses[0].payload)["nb"] == 7


def test_stop_after_the_session_was_closed_still_closes_the_file(zenoh_config, tmp_path: Path) -> None:
    path = tmp_path / "closed.rbrec"
    with zenoh.open(zenoh_config()) as session:
        rec = Recorder(session, "sim0", path).start()
    rec.stop()  # session already closed by the with block
    assert scan_recording(path).clean_end


def test_recorder_in_the_publishers_own_session(zenoh_config, tmp_path: Path) -> None:
    """A bench may record from the gateway's session itself: local samples are recorded too."""
    path = tmp_path / "local.rbrec"
    with zenoh.open(zenoh_config()) as session, Recorder(session, "sim0", path) as rec:
        zid = str(session.zid())
        pub = session.declare_publisher(KEYS.meas, encoding=ENCODING)
        for seq in range(20):
            pub.put(meas_payload(seq))
        assert wait_for(lambda: rec.stats.records >= 20)
        pub.undeclare()
    assert rec.stats.keys[KEYS.meas].samples == 20 and rec.stats.gaps == 0
    assert {r.source for r in read_recording(path) if r.key == KEYS.meas} == {zid}


@pytest.mark.parametrize("record_commands", [False, True], ids=["default", "cmd"])
def test_commands_are_recorded_only_when_asked(peers, tmp_path: Path, record_commands: bool) -> None:
    rec_session, pub_session = peers
    path = tmp_path / "cmd.mcap"
    with Recorder(rec_session, "sim0", path, RecorderConfig(record_commands=record_commands)) as rec:
        meas = pub_session.declare_publisher(KEYS.meas, congestion_control=zenoh.CongestionControl.BLOCK)
        hoist = pub_session.declare_publisher(KEYS.cmd_hoist, congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matched(meas)
        wait_matched(hoist)
        hoist.put(pack({"mode": "hold", "seq": 0, "t": 0.0}))
        meas.put(meas_payload(0))
        assert wait_for(lambda: KEYS.meas in rec.stats.keys)
        meas.undeclare()
        hoist.undeclare()
    keys = {r.key for r in read_recording(path) if r.kind is RecordKind.PUT}
    assert keys == ({KEYS.meas, KEYS.cmd_hoist} if record_commands else {KEYS.meas})
