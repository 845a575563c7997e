"""Append records to a recording: one ``write`` of a whole frame per record, flushed, optional fsync."""

from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO

from gateway.telemetry.reader import recover
from gateway.telemetry.recording import (
    FILE_MAGIC,
    Record,
    RecordingError,
    RecordingHeader,
    encode_frame,
)


class RecordingWriter:
    """Append records to a recording, one ``write`` and flush per frame.

    ``append=True`` recovers an existing file (truncating a torn tail) and appends to it; its
    header must name the same rig. Otherwise the file is created or truncated. ``fsync_every``
    > 0 also fsyncs every that many records; :meth:`sync` fsyncs on demand (the recorder calls it
    on a timer).
    """

    def __init__(self, path: str | os.PathLike[str], header: RecordingHeader, *, append: bool = False,
                 fsync_every: int = 0) -> None:
        self.path = Path(path)
        self.header = header
        self.fsync_every = fsync_every
        self.records_written = 0
        self.bytes_written = 0
        self._since_sync = 0
        existing = append and self.path.exists() and self.path.stat().st_size > 0
        if existing:
            report = recover(self.path)
            if report.header is None:
                existing = False  # the header itself was torn: start over
            elif report.header.rig_id != header.rig_id:
                raise RecordingError(f"{self.path} records rig {report.header.rig_id!r}, not {header.rig_id!r}")
        self._file: BinaryIO = open(self.path, "ab" if existing else "wb", buffering=0)  # noqa: SIM115
        if not existing:
            self._write_all(FILE_MAGIC + encode_frame(header.to_body()))

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            view = view[n:]
        self.bytes_written += len(data)

    def write(self, record: Record) -> int:
        """Append ``record``; return the number of bytes written."""
        frame = encode_frame(record.to_body())
        self._write_all(frame)
        self.records_written += 1
        self._since_sync += 1
        if self.fsync_every and self._since_sync >= self.fsync_every:
            self.sync()
        return len(frame)

    def sync(self) -> None:
        """fsync the file (durable against power loss, not only process death)."""
        if not self._file.closed:
            os.fsync(self._file.fileno())
            self._since_sync = 0

    def close(self) -> None:
        if not self._file.closed:
            self.sync()
            self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
