"""The crash-safe recording file format: framing, checksums, writer, reader and tail recovery.

Layout (all integers little-endian)::

    file   = FILE_MAGIC  frame(header)  frame(record)*
    frame  = FRAME_MAGIC  u32 length  u32 crc32(length bytes + body)  body
    header = msgpack {"format": "rigbus-recording", "version": 1, "rig_id", "created_wall_s",
                      "contract", "meta"}
    record = msgpack {"k": key, "y": kind, "w": recv_wall_s, "p": payload bytes,
                      "e": encoding, "ts": zenoh timestamp, "src": publisher id, "sn": source sn}
                      (``e``, ``ts``, ``src`` and ``sn`` are omitted when unknown)

Every frame is self-delimiting and checksummed and is written with one ``write`` call and
flushed to the OS before the next one, so a killed writer leaves at most one torn frame at the
end. The reader yields frames up to the first torn or corrupt one and reports how many bytes it
dropped; :func:`recover` truncates that tail so the file can be appended to again. Nothing here
reads a clock: callers pass ``recv_wall_s`` and ``created_wall_s``.
"""

from __future__ import annotations

import logging
import os
import struct
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, BinaryIO

import msgpack

from gateway.errors import RigbusError
from gateway.keys import CONTRACT_VERSION

logger = logging.getLogger(__name__)

#: First bytes of every recording (PNG-style: a high byte and CR LF catch text-mode mangling).
FILE_MAGIC = b"\x89RBREC\r\n"
#: First bytes of every frame; lets a human (or a future resync tool) find frame starts.
FRAME_MAGIC = b"RREC"
FORMAT_NAME = "rigbus-recording"
FORMAT_VERSION = 1
_FRAME_HEAD = struct.Struct("<4sII")
#: Largest frame body accepted, bytes. Telemetry payloads are <= 64 KiB; a larger length field
#: can only be corruption.
MAX_FRAME_BYTES = 1 << 20
#: Bytes read from disk at a time by the reader.
READ_CHUNK_BYTES = 1 << 20


class RecordingError(RigbusError, ValueError):
    """A recording that cannot be opened (not a recording, unsupported version, bad header)."""


class RecordKind(StrEnum):
    """What a record holds."""

    PUT = "put"  # a Zenoh sample (payload = the sample's bytes)
    DELETE = "delete"  # a Zenoh delete sample
    ALIVE = "alive"  # a liveliness token appeared (key = the token's key)
    DEAD = "dead"  # a liveliness token disappeared
    MISS = "miss"  # zenoh-ext reported missed samples (payload = msgpack {"nb", "source"})
    REPLY = "reply"  # a reply to the recorder's own query of ``config/gateway``
    END = "end"  # the recorder stopped cleanly (payload = msgpack summary of its stats)


@dataclass(frozen=True, slots=True)
class RecordingHeader:
    """The first frame of a recording."""

    rig_id: str
    created_wall_s: float
    contract: str = CONTRACT_VERSION
    version: int = FORMAT_VERSION
    meta: dict[str, Any] = field(default_factory=dict)

    def to_body(self) -> bytes:
        return msgpack.packb(
            {"format": FORMAT_NAME, "version": self.version, "rig_id": self.rig_id,
             "created_wall_s": self.created_wall_s, "contract": self.contract, "meta": self.meta},
            use_bin_type=True,
        )

    @classmethod
    def from_body(cls, body: bytes) -> RecordingHeader:
        try:
            obj = msgpack.unpackb(body, raw=False, strict_map_key=True)
        except (ValueError, TypeError) as e:
            raise RecordingError(f"recording header is not valid msgpack: {e}") from e
        if not isinstance(obj, dict) or obj.get("format") != FORMAT_NAME:
            raise RecordingError(f"recording header must have format {FORMAT_NAME!r}")
        version = obj.get("version")
        if version != FORMAT_VERSION:
            raise RecordingError(f"recording format version {version!r} is not supported (expected {FORMAT_VERSION})")
        return cls(rig_id=str(obj.get("rig_id", "")), created_wall_s=float(obj.get("created_wall_s", 0.0)),
                   contract=str(obj.get("contract", "")), version=version, meta=dict(obj.get("meta") or {}))


@dataclass(frozen=True, slots=True)
class Record:
    """One received sample or event. ``recv_wall_s`` is the recorder's wall clock (UNIX s)."""

    key: str
    kind: RecordKind
    recv_wall_s: float
    payload: bytes = b""
    encoding: str | None = None
    timestamp: str | None = None  # zenoh timestamp "<ntp64>/<id hex>", if the sample had one
    source: str | None = None  # publisher identity "<zid hex>" or "<zid hex>/<eid>"
    source_sn: int | None = None  # zenoh source sequence number (advanced publishers)

    def to_body(self) -> bytes:
        obj: dict[str, Any] = {"k": self.key, "y": self.kind.value, "w": self.recv_wall_s, "p": self.payload}
        for name, value in (("e", self.encoding), ("ts", self.timestamp), ("src", self.source),
                            ("sn", self.source_sn)):
            if value is not None:
                obj[name] = value
        return msgpack.packb(obj, use_bin_type=True)

    @classmethod
    def from_body(cls, body: bytes) -> Record:
        """Parse a frame body; raise :class:`RecordingError` if it is not a record."""
        try:
            obj = msgpack.unpackb(body, raw=False, strict_map_key=True)
            return cls(key=obj["k"], kind=RecordKind(obj["y"]), recv_wall_s=float(obj["w"]),
                       payload=bytes(obj["p"]), encoding=obj.get("e"), timestamp=obj.get("ts"),
                       source=obj.get("src"), source_sn=obj.get("sn"))
        except (ValueError, TypeError, KeyError) as e:
            raise RecordingError(f"frame body is not a record: {type(e).__name__}: {e}") from e


def encode_frame(body: bytes) -> bytes:
    """``body`` framed: magic, length, CRC-32 over length and body."""
    if len(body) > MAX_FRAME_BYTES:
        raise RecordingError(f"frame body of {len(body)} bytes exceeds the limit of {MAX_FRAME_BYTES} bytes")
    length = struct.pack("<I", len(body))
    return FRAME_MAGIC + length + struct.pack("<I", zlib.crc32(body, zlib.crc32(length))) + body


class FrameStatus(StrEnum):
    """Outcome of parsing one frame."""

    OK = "ok"
    END = "end"  # no bytes left
    TORN = "torn"  # the file ends inside the frame
    CORRUPT = "corrupt"  # bad magic, impossible length or CRC mismatch


def parse_frame(data: bytes | bytearray | memoryview, offset: int) -> tuple[FrameStatus, bytes, int]:
    """Parse the frame at ``offset``: ``(status, body, next_offset)`` (body empty unless OK)."""
    available = len(data) - offset
    if available <= 0:
        return FrameStatus.END, b"", offset
    head_len = _FRAME_HEAD.size
    if available < head_len:
        # A short tail that is still a prefix of a frame head is torn, anything else is corrupt.
        torn = bytes(data[offset:offset + len(FRAME_MAGIC)]) == FRAME_MAGIC[:min(available, len(FRAME_MAGIC))]
        return (FrameStatus.TORN if torn else FrameStatus.CORRUPT), b"", offset
    magic, length, crc = _FRAME_HEAD.unpack_from(data, offset)
    if magic != FRAME_MAGIC or length > MAX_FRAME_BYTES:
        return FrameStatus.CORRUPT, b"", offset
    end = offset + head_len + length
    if end > len(data):
        return FrameStatus.TORN, b"", offset
    body = bytes(data[offset + head_len:end])
    if zlib.crc32(body, zlib.crc32(struct.pack("<I", length))) != crc:
        return FrameStatus.CORRUPT, b"", offset
    return FrameStatus.OK, body, end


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


def read_recording(path: str | os.PathLike[str]) -> Iterator[Record]:
    """Yield the records of ``path`` up to the first torn or corrupt frame (logged as a warning)."""
    reader = RecordingReader(path)
    yield from reader
    if reader.report.dropped_bytes:
        logger.warning("%s: %s tail, dropped %d of %d bytes after %d records", path, reader.report.status.value,
                       reader.report.dropped_bytes, reader.report.file_bytes, reader.report.records)


def scan_recording(path: str | os.PathLike[str]) -> ScanReport:
    """Read the whole recording and return its :class:`ScanReport`."""
    reader = RecordingReader(path)
    for _ in reader:
        pass
    return reader.report


def recover(path: str | os.PathLike[str]) -> ScanReport:
    """Truncate a torn or corrupt tail so the file ends after its last intact record.

    Returns the scan made before truncating (``dropped_bytes`` = bytes removed). A file whose
    header itself is torn is truncated to zero bytes (it held no records).
    """
    report = scan_recording(path)
    if report.dropped_bytes:
        with open(path, "r+b") as f:
            f.truncate(report.valid_bytes)
            f.flush()
            os.fsync(f.fileno())
        logger.info("%s: recovered, truncated %d bytes after %d records", path, report.dropped_bytes,
                    report.records)
    return report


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


def summary_payload(summary: Mapping[str, Any]) -> bytes:
    """msgpack body for a MISS or END record's payload."""
    return msgpack.packb(dict(summary), use_bin_type=True)
