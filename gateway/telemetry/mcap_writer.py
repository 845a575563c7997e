"""Write a recording as MCAP (the ``mcap`` library): JSON messages, JSON Schemas, zstd chunks.

Crash safety: messages are buffered in the current chunk; :meth:`McapRecordingWriter.flush`
closes it and writes it (compressed, with its message indexes) straight to the OS, and the
recorder calls it every ``flush_interval_s`` (and the library on its own once a chunk exceeds
:data:`CHUNK_BYTES`). The file is opened unbuffered, so after a SIGKILL the file holds every
chunk closed before it, followed by at most one torn record: a reader that stops at the tear
(:mod:`~gateway.telemetry.mcap_reader`, ``mcap recover``) gets all of them. What a SIGKILL loses is
the open chunk: at most ``flush_interval_s`` of samples. A clean :meth:`close` writes the summary
section (schemas, channels, statistics, chunk indexes) and the footer.
"""

from __future__ import annotations

import os
from importlib.metadata import version
from pathlib import Path
from typing import Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from gateway.contract.errors import ConfigError
from gateway.contract.keys import parse_key
from gateway.telemetry.mcap_codec import (
    HEADER_METADATA,
    KIND_KEY,
    SUMMARY_METADATA,
    header_metadata,
    summary_metadata,
    to_message,
)
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind
from gateway.telemetry.schemas import EVENT_SCHEMAS, schema_bytes, schema_for

#: Largest uncompressed chunk, bytes (closed earlier by flush()).
CHUNK_BYTES = 512 * 1024
_EVENT_SCHEMA = {"alive": "rigbus.Liveliness", "raw": "rigbus.RawPayload", "delete": "rigbus.Delete",
                 "miss": "rigbus.Miss"}


class _WriteThrough:
    """Unbuffered file for the mcap Writer: every write reaches the OS at once; counts bytes."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, "wb", buffering=0)  # noqa: SIM115 - closed by McapRecordingWriter.close
        self.position = 0

    def write(self, data: Any) -> int:
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            view = view[n:]
        self.position += len(data)
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass  # nothing is buffered here

    def fileno(self) -> int:
        return self._file.fileno()

    def close(self) -> None:
        self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed


class McapRecordingWriter:
    """Same interface as :class:`~gateway.telemetry.writer.RecordingWriter`, MCAP on disk."""

    def __init__(self, path: str | os.PathLike[str], header: RecordingHeader, *, append: bool = False,
                 chunk_bytes: int = CHUNK_BYTES) -> None:
        if append:
            raise ConfigError("--append works only for .rbrec recordings (an MCAP file is closed by its summary)")
        self.path = Path(path)
        self.header = header
        self.records_written = 0
        self._stream = _WriteThrough(self.path)
        self._mcap = Writer(self._stream, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._mcap.start(profile="", library=f"rigbus {version('rigbus')}, mcap {version('mcap')}")
        self._mcap.add_metadata(HEADER_METADATA, header_metadata(header))
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[str, int] = {}
        self._finished = False

    @property
    def bytes_written(self) -> int:
        return self._stream.position

    def _schema_id(self, name: str, schema: dict[str, Any]) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self._mcap.register_schema(name, SchemaEncoding.JSONSchema,
                                                                   schema_bytes(schema))
        return sid

    def _channel_id(self, topic: str, kind: str) -> int:
        cid = self._channels.get((topic, kind))
        if cid is not None:
            return cid
        if kind in _EVENT_SCHEMA:
            name = _EVENT_SCHEMA[kind]
            sid = self._schema_id(name, EVENT_SCHEMAS[name])
        else:
            try:
                suffix = parse_key(topic)[1]
            except ConfigError:
                suffix = topic
            sid = self._schema_id(*schema_for(suffix))
        cid = self._channels[(topic, kind)] = self._mcap.register_channel(
            topic, MessageEncoding.JSON, sid, metadata={KIND_KEY: kind})
        return cid

    def write(self, record: Record) -> int:
        """Add ``record``; return the bytes that reached the file (0 while its chunk is open)."""
        before = self._stream.position
        if record.kind is RecordKind.END:
            self._mcap.add_metadata(SUMMARY_METADATA, summary_metadata(record))
        else:
            msg = to_message(record)
            self._mcap.add_message(self._channel_id(msg.topic, msg.kind), log_time=msg.log_time_ns, data=msg.data,
                                   publish_time=msg.publish_time_ns, sequence=msg.sequence)
        self.records_written += 1
        return self._stream.position - before

    def flush(self) -> None:
        """Close the open chunk and write it to the OS (survives a crash of this process)."""
        if not self._finished:
            self._mcap.flush()

    def sync(self) -> None:
        """fsync the file (durable against power loss, not only process death)."""
        if not self._stream.closed:
            os.fsync(self._stream.fileno())

    def close(self) -> None:
        if self._stream.closed:
            return
        try:
            if not self._finished:
                self._finished = True
                self._mcap.finish()
            self.sync()
        finally:
            self._stream.close()

    @property
    def closed(self) -> bool:
        return self._stream.closed

    def __enter__(self) -> McapRecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def rewrite_mcap(path: str | os.PathLike[str]) -> Any:
    """Rewrite a torn MCAP recording as a complete one (intact records, summary, footer).

    Returns the :class:`~gateway.telemetry.reader.ScanReport` of the original file; a file that
    already ends cleanly is left alone.
    """
    from gateway.telemetry.mcap_reader import McapRecordingReader

    reader = McapRecordingReader(path)
    tmp = Path(f"{os.fspath(path)}.recover-tmp")
    writer: McapRecordingWriter | None = None
    try:
        for record in reader:
            if writer is None:
                header = reader.report.header or RecordingHeader(rig_id="", created_wall_s=0.0)
                writer = McapRecordingWriter(tmp, header)
            writer.write(record)
        report = reader.report
        if report.clean_end and report.dropped_bytes == 0:
            return report
        if writer is None:
            writer = McapRecordingWriter(tmp, report.header or RecordingHeader(rig_id="", created_wall_s=0.0))
        writer.close()
        os.replace(tmp, path)
        return report
    finally:
        if writer is not None:
            writer.close()
        tmp.unlink(missing_ok=True)
