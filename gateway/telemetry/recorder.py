"""Zenoh recorder: subscribe to ``rig/<id>/**`` and liveliness, append every sample to a recording.

The file is MCAP (:mod:`~gateway.telemetry.mcap_writer`) unless its name ends in ``.rbrec``
(the legacy framed format, :mod:`~gateway.telemetry.writer`).

The subscriber is a zenoh-ext ``AdvancedSubscriber`` (history from publishers that cache, and
sample-miss detection for advanced publishers that enable it); it receives plain publishers'
samples as well, so it works with either kind. Every sample is written raw (the recording keeps
bytes, not interpretations); its ``seq`` is read only for the gap accounting of
:class:`~gateway.telemetry.sequence.SequenceTracker`. A payload that is not contract msgpack is
still recorded and counted, never fatal. An I/O error stops recording and is kept in
:attr:`Recorder.exception` (python-can Notifier style) for the caller to raise.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh
import zenoh.ext

from gateway.contract.errors import PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import get_seq, telemetry
from gateway.telemetry.mcap_writer import McapRecordingWriter
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind, summary_payload
from gateway.telemetry.sequence import KeyStats, SeqEvent, SequenceTracker
from gateway.telemetry.writer import RecordingWriter

logger = logging.getLogger(__name__)
#: Per-sample log level, below DEBUG (python-can's RECV_LOGGING_LEVEL idea).
SAMPLE_LOG_LEVEL = 9


@dataclass(slots=True)
class RecorderStats:
    """Live counters of a :class:`Recorder` (read them while it runs or after ``stop``)."""

    records: int = 0
    bytes: int = 0
    bad_payloads: int = 0  # samples whose payload is not contract msgpack with a valid seq
    missed_samples: int = 0  # reported by zenoh-ext sample-miss detection (advanced publishers)
    miss_events: int = 0
    liveliness_events: int = 0
    config_replies: int = 0
    keys: dict[str, KeyStats] = field(default_factory=dict)  # gap accounting per key

    @property
    def heard(self) -> int:
        """Samples, liveliness events and replies received (0: the session heard nothing)."""
        return sum(s.samples for s in list(self.keys.values())) + self.liveliness_events + self.config_replies

    @property
    def gaps(self) -> int:
        """Sequence-gap events over all keys."""
        # list(): a snapshot taken under the GIL, so zenoh threads adding a key cannot break it.
        return sum(s.gaps for s in list(self.keys.values()))

    @property
    def missed_seq(self) -> int:
        """Samples missing inside sequence gaps over all keys."""
        return sum(s.missed for s in list(self.keys.values()))

    def as_dict(self) -> dict[str, Any]:
        return {"records": self.records, "bytes": self.bytes, "bad_payloads": self.bad_payloads,
                "missed_samples": self.missed_samples, "miss_events": self.miss_events,
                "liveliness_events": self.liveliness_events, "config_replies": self.config_replies,
                "gaps": self.gaps, "missed_seq": self.missed_seq,
                "keys": {k: v.as_dict() for k, v in sorted(list(self.keys.items()))}}


@dataclass
class RecorderConfig:
    """Recorder tunables."""

    #: fsync the file at most this often, s (0: only flush to the OS, which survives a crash
    #: of this process but not a power loss).
    fsync_interval_s: float = 0.5
    #: Close and write the open MCAP chunk at least this often, s: what a SIGKILL can lose.
    #: (0: only when a chunk is full. ``.rbrec`` writes every record at once anyway.)
    flush_interval_s: float = 1.0
    #: Append to an existing recording of the same rig (recovering a torn tail) instead of
    #: truncating it.
    append: bool = False
    #: Samples per key asked from advanced publishers' caches when the recorder starts, when a
    #: late publisher appears and after a link outage (zenoh-ext recovery depth). 1000 is 20 s
    #: of 50 Hz ``meas``; a publisher keeps only what its ``CacheConfig`` allows.
    history_samples: int = 1000
    #: Use zenoh-ext's AdvancedSubscriber (history, miss detection); False: a plain subscriber.
    advanced: bool = True
    #: Record ``cmd/*`` too (the controller's and operators' commands); off by default: a
    #: recording is the rig's telemetry, and commands are recorded when asked (``--cmd``).
    record_commands: bool = False
    #: Query ``config/gateway`` (limits, DBC hash, versions) whenever ``alive/gateway`` appears
    #: and record the reply, so a recording says which gateway configuration produced it.
    query_config: bool = True
    #: Timeout of that query, s.
    query_timeout_s: float = 2.0
    meta: dict[str, Any] = field(default_factory=dict)


def open_writer(path: str | os.PathLike[str], header: RecordingHeader,
                append: bool = False) -> RecordingWriter | McapRecordingWriter:
    """MCAP unless ``path`` ends in ``.rbrec`` (the legacy format, which also supports ``append``)."""
    if os.fspath(path).endswith(".rbrec"):
        return RecordingWriter(path, header, append=append)
    return McapRecordingWriter(path, header, append=append)


def sample_source(sample: zenoh.Sample) -> tuple[str, int | None]:
    """Publisher identity of a sample (see :mod:`gateway.telemetry.sequence`) and its source sn."""
    info = sample.source_info
    if info is not None:
        return f"{info.source_id.zid}/{info.source_id.eid}", int(info.source_sn)
    ts = sample.timestamp
    if ts is not None:
        return str(ts).rpartition("/")[2], None
    return "?", None


class Recorder:
    """Record one rig's key space into a crash-safe file.

    ``with Recorder(session, "sim0", "run.mcap") as rec: ...`` or ``start()`` / ``stop()``.
    ``stats`` is a :class:`RecorderStats`; ``exception`` is set if writing failed.
    """

    def __init__(self, session: zenoh.Session, rig_id: str, path: str | os.PathLike[str],
                 config: RecorderConfig | None = None) -> None:
        self.session = session
        self.keys = RigKeys(rig_id)
        self.path = path
        self.config = config or RecorderConfig()
        self.stats = RecorderStats()
        self.exception: BaseException | None = None
        self._tracker = SequenceTracker(keys=self.stats.keys)
        self._cmd_prefix = self.keys.root + "/cmd/"
        self._lock = threading.Lock()
        self._writer: RecordingWriter | McapRecordingWriter | None = None
        self._entities: list[Any] = []
        self._stop = threading.Event()
        self._sync_thread: threading.Thread | None = None

    # --- lifecycle ------------------------------------------------------------------------
    def start(self) -> Recorder:
        if self._writer is not None:
            return self
        header = RecordingHeader(rig_id=self.keys.rig_id, created_wall_s=time.time(),
                                 meta={"zid": str(self.session.zid()), **self.config.meta})
        self._writer = open_writer(self.path, header, append=self.config.append)
        self.stats.bytes = self._writer.bytes_written
        self._stop.clear()
        if self.config.fsync_interval_s > 0 or self.config.flush_interval_s > 0:
            self._sync_thread = threading.Thread(target=self._sync_loop, name="recorder-fsync", daemon=True)
            self._sync_thread.start()
        try:
            self._declare()
        except zenoh.ZError:
            self.stop()  # close the file, keep nothing half-declared
            raise
        logger.info("recording %s to %s", self.keys.everything, self.path)
        return self

    def _declare(self) -> None:
        everything = self.keys.everything
        if self.config.advanced:
            sub = zenoh.ext.declare_advanced_subscriber(
                self.session, everything, self.on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True,
                                                max_samples=self.config.history_samples),
                recovery=zenoh.ext.RecoveryConfig(heartbeat=True, periodic_queries=None),
                subscriber_detection=True,
            )
            self._entities.append(sub)
            self._entities.append(sub.sample_miss_listener(self.on_miss))
        else:
            self._entities.append(self.session.declare_subscriber(everything, self.on_sample))
        self._entities.append(self.session.liveliness().declare_subscriber(
            self.keys.alive_all, self.on_liveliness, history=True))

    def stop(self) -> RecorderStats:
        """Undeclare the subscribers, write an END record, close the file; return the stats."""
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except zenoh.ZError as e:
                # E.g. the caller closed the session first: the file must still be closed.
                logger.warning("undeclaring %s failed: %s", entity, e)
        self._entities.clear()
        self._stop.set()
        if self._sync_thread is not None:
            self._sync_thread.join(timeout=5.0)
            self._sync_thread = None
        with self._lock:
            writer = self._writer
            if writer is not None:
                self._write_locked(Record(self.keys.root, RecordKind.END, time.time(),
                                          summary_payload(self.stats.as_dict())))
                self._writer = None
                try:
                    writer.close()
                except OSError as e:
                    logger.error("closing %s failed: %s", self.path, e)
                    self.exception = self.exception or e
        logger.info("recorded %d records, %d bytes, %d gaps (%d samples), %d zenoh misses to %s",
                    self.stats.records, self.stats.bytes, self.stats.gaps, self.stats.missed_seq,
                    self.stats.missed_samples, self.path)
        return self.stats

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def check(self) -> None:
        """Re-raise the error that stopped recording, if any."""
        if self.exception is not None:
            raise self.exception

    # --- callbacks (zenoh threads) --------------------------------------------------------
    def on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not self.config.record_commands and key.startswith(self._cmd_prefix):
            return
        source, source_sn = sample_source(sample)
        payload = sample.payload.to_bytes()
        is_put = sample.kind == zenoh.SampleKind.PUT
        record = Record(key, RecordKind.PUT if is_put else RecordKind.DELETE, time.time(), payload,
                        encoding=str(sample.encoding), timestamp=str(sample.timestamp) if sample.timestamp else None,
                        source=source, source_sn=source_sn)
        seq: int | None = None
        if is_put:
            try:
                seq = get_seq(telemetry(payload))
            except PayloadError as e:
                logger.debug("%s from %s: not counted for gaps: %s", key, source, e)
        with self._lock:
            if seq is None:
                self._tracker.observe_without_seq(key)
                if is_put:
                    self.stats.bad_payloads += 1
            else:
                event, missed = self._tracker.observe(key, source, seq)
                if event is SeqEvent.GAP:
                    logger.warning("%s from %s: sequence gap, %d samples missing before seq %d",
                                   key, source, missed, seq)
                elif event is SeqEvent.RESTART:
                    logger.info("%s: publisher %s (re)started at seq %d", key, source, seq)
            self._write_locked(record)
        logger.log(SAMPLE_LOG_LEVEL, "%s seq=%s %d bytes", key, seq, len(payload))

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        key = str(sample.key_expr)
        logger.info("liveliness %s: %s", key, "alive" if alive else "gone")
        with self._lock:
            self.stats.liveliness_events += 1
            self._write_locked(Record(key, RecordKind.ALIVE if alive else RecordKind.DEAD, time.time()))
        if alive and key == self.keys.alive_gateway and self.config.query_config:
            self._query_config()

    def _query_config(self) -> None:
        try:
            # Only this key: the rig's other queryables (``tare``) act on the rig.
            self.session.get(self.keys.config_gateway, self.on_reply, timeout=self.config.query_timeout_s)
        except zenoh.ZError as e:
            logger.warning("query of %s failed: %s", self.keys.config_gateway, e)

    def on_reply(self, reply: zenoh.Reply) -> None:
        sample = reply.ok
        if sample is None:
            logger.warning("%s replied with an error: %r", self.keys.config_gateway,
                           reply.err.payload.to_bytes() if reply.err is not None else None)
            return
        source, source_sn = sample_source(sample)
        record = Record(str(sample.key_expr), RecordKind.REPLY, time.time(), sample.payload.to_bytes(),
                        encoding=str(sample.encoding), timestamp=str(sample.timestamp) if sample.timestamp else None,
                        source=source, source_sn=source_sn)
        with self._lock:
            self.stats.config_replies += 1
            self._write_locked(record)

    def on_miss(self, miss: zenoh.ext.Miss) -> None:
        source = f"{miss.source.zid}/{miss.source.eid}"
        logger.warning("zenoh-ext reports %d missed samples from %s", miss.nb, source)
        with self._lock:
            self.stats.missed_samples += int(miss.nb)
            self.stats.miss_events += 1
            self._write_locked(Record(self.keys.root, RecordKind.MISS, time.time(),
                                      summary_payload({"nb": int(miss.nb), "source": source}), source=source))

    # --- writing --------------------------------------------------------------------------
    def _write_locked(self, record: Record) -> None:
        writer = self._writer
        if writer is None or self.exception is not None:
            return
        try:
            self._append(writer, record)
        except OSError as e:
            # Disk full, file removed, ...: keep the error for the caller, stop writing.
            logger.error("recording to %s failed: %s", self.path, e)
            self.exception = e

    def _append(self, writer: RecordingWriter | McapRecordingWriter, record: Record) -> None:
        writer.write(record)
        self.stats.bytes = writer.bytes_written
        self.stats.records += 1

    def _sync_loop(self) -> None:
        """Close the open MCAP chunk every ``flush_interval_s`` and fsync every ``fsync_interval_s``."""
        flush_s, fsync_s = self.config.flush_interval_s, self.config.fsync_interval_s
        tick_s = min(x for x in (flush_s, fsync_s) if x > 0)
        last_flush = last_fsync = time.monotonic()
        while not self._stop.wait(tick_s):
            now = time.monotonic()
            with self._lock:
                writer = self._writer
                if writer is None or self.exception is not None:
                    return
                try:
                    if flush_s > 0 and now - last_flush >= flush_s - 1e-3 and isinstance(writer, McapRecordingWriter):
                        last_flush = now
                        writer.flush()
                        self.stats.bytes = writer.bytes_written
                except OSError as e:
                    logger.error("recording to %s failed: %s", self.path, e)
                    self.exception = e
                    return
            if fsync_s > 0 and now - last_fsync >= fsync_s - 1e-3:
                last_fsync = now
                try:
                    writer.sync()
                except (OSError, ValueError) as e:
                    # Not fatal by itself: a failing disk also fails the next write, which stops us.
                    # (ValueError: the file was closed by stop() meanwhile.)
                    logger.warning("fsync of %s failed: %s", self.path, e)
