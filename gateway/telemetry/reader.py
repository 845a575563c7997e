"""Read a recording up to its first torn or corrupt frame; report what was dropped; recover the tail.

Two formats: MCAP (the default of ``telemetry record``, :mod:`~gateway.telemetry.mcap_reader`)
and the legacy ``.rbrec`` (this module). :func:`open_reader` picks by the file's magic bytes, so
every function here takes either.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gateway.telemetry.mcap_codec import MCAP_MAGIC
from gateway.telemetry.recording import (
    FILE_MAGIC,
    FrameStatus,
    Record,
    RecordingError,
    RecordingHeader,
    RecordKind,
    parse_frame,
)

logger = logging.getLogger(__name__)

#: Bytes read from disk at a time by the reader.
READ_CHUNK_BYTES = 1 << 20


@dataclass(slots=True)
class ScanReport:
    """What a reader found; complete once iteration has finished."""

    header: RecordingHeader | None = None
    records: int = 0
    valid_bytes: int = 0  # length of the intact prefix (file magic, header and whole records)
    file_bytes: int = 0
    status: FrameStatus = FrameStatus.END  # END: the file ends cleanly; TORN/CORRUPT: the tail
    clean_end: bool = False  # the last record is an END record (the recorder stopped cleanly)

    @property
    def dropped_bytes(self) -> int:
        return self.file_bytes - self.valid_bytes


class RecordingReader:
    """Iterate the records of a recording; ``report`` says where and why iteration stopped.

    Raises :class:`RecordingError` only if the file is not a recording at all (bad magic or
    header). A torn or corrupt frame ends iteration; everything before it is yielded.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.report = ScanReport()

    def __iter__(self) -> Iterator[Record]:
        report = self.report = ScanReport()
        with open(self.path, "rb") as f:
            # A file still being written grows while it is read: count what was read too, so
            # dropped_bytes never goes negative (and recover() never cuts a live tail short).
            report.file_bytes = os.fstat(f.fileno()).st_size
            buf = f.read(READ_CHUNK_BYTES)
            read_bytes = len(buf)
            if len(buf) < len(FILE_MAGIC):
                if FILE_MAGIC.startswith(buf):
                    report.status = FrameStatus.TORN if buf else FrameStatus.END
                    return
                raise RecordingError(f"{self.path} is not a rigbus recording (bad magic)")
            if buf[:len(FILE_MAGIC)] != FILE_MAGIC:
                raise RecordingError(f"{self.path} is not a rigbus recording (bad magic)")
            base = 0  # file offset of buf[0]
            pos = len(FILE_MAGIC)
            header_seen = False
            last_kind: RecordKind | None = None
            while True:
                status, body, nxt = parse_frame(buf, pos)
                if status is FrameStatus.TORN or status is FrameStatus.END:
                    more = f.read(READ_CHUNK_BYTES)
                    if more:
                        read_bytes += len(more)
                        report.file_bytes = max(report.file_bytes, read_bytes)
                        buf = buf[pos:] + more
                        base += pos
                        pos = 0
                        continue
                if status is not FrameStatus.OK:
                    if not header_seen:
                        # No intact header: nothing in the file is usable.
                        report.status = FrameStatus.TORN if status is FrameStatus.END else status
                        report.valid_bytes = 0
                    else:
                        report.status = status
                        report.valid_bytes = base + pos
                    report.clean_end = last_kind is RecordKind.END
                    return
                if not header_seen:
                    report.header = RecordingHeader.from_body(body)
                    header_seen = True
                else:
                    try:
                        record = Record.from_body(body)
                    except RecordingError:
                        # The CRC matched, so this is a writer bug or a foreign frame, not a torn
                        # write: stop here like for any corrupt frame.
                        logger.warning("%s: undecodable record at offset %d", self.path, base + pos)
                        report.status = FrameStatus.CORRUPT
                        report.valid_bytes = base + pos
                        return
                    report.records += 1
                    last_kind = record.kind
                    report.valid_bytes = base + nxt
                    yield record
                report.valid_bytes = base + nxt
                pos = nxt


def is_mcap(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` starts like an MCAP file (or is named ``*.mcap`` and still empty)."""
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if not head:
        return str(path).endswith(".mcap")
    return MCAP_MAGIC.startswith(head) if len(head) < len(MCAP_MAGIC) else head == MCAP_MAGIC


def open_reader(path: str | os.PathLike[str]) -> Any:
    """A reader of ``path`` (iterate it for :class:`Record`; its ``report`` is a :class:`ScanReport`)."""
    if is_mcap(path):
        from gateway.telemetry.mcap_reader import McapRecordingReader

        return McapRecordingReader(path)
    return RecordingReader(path)


def read_recording(path: str | os.PathLike[str]) -> Iterator[Record]:
    """Yield the records of ``path`` up to the first torn or corrupt frame (logged as a warning)."""
    reader = open_reader(path)
    yield from reader
    if reader.report.dropped_bytes:
        logger.warning("%s: %s tail, dropped %d of %d bytes after %d records", path, reader.report.status.value,
                       reader.report.dropped_bytes, reader.report.file_bytes, reader.report.records)


def scan_recording(path: str | os.PathLike[str]) -> ScanReport:
    """Read the whole recording and return its :class:`ScanReport`."""
    reader = open_reader(path)
    for _ in reader:
        pass
    return reader.report


def recover(path: str | os.PathLike[str]) -> ScanReport:
    """Truncate a torn or corrupt tail so the file ends after its last intact record.

    Returns the scan made before truncating (``dropped_bytes`` = bytes removed). A file whose
    header itself is torn is truncated to zero bytes (it held no records). An MCAP file is
    rewritten instead (its intact records into a new file with a summary section and footer).
    """
    if is_mcap(path):
        from gateway.telemetry.mcap_writer import rewrite_mcap

        return rewrite_mcap(path)
    report = scan_recording(path)
    if report.dropped_bytes:
        with open(path, "r+b") as f:
            f.truncate(report.valid_bytes)
            f.flush()
            os.fsync(f.fileno())
        logger.info("%s: recovered, truncated %d bytes after %d records", path, report.dropped_bytes,
                    report.records)
    return report

