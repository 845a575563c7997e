"""The recording file format: magic, checksummed frames, header and record bodies (pure bytes).

Layout (all integers little-endian)::

    file   = FILE_MAGIC  frame(header)  frame(record)*
    frame  = FRAME_MAGIC  u32 length  u32 crc32(length bytes + body)  body
    header = msgpack {"format": "rigbus-recording", "version": 1, "rig_id", "created_wall_s",
                      "contract", "meta"}
    record = msgpack {"k": key, "y": kind, "w": recv_wall_s, "p": payload bytes,
                      "e": encoding, "ts": zenoh timestamp, "src": publisher id, "sn": source sn}
                      (``e``, ``ts``, ``src`` and ``sn`` are omitted when unknown)

Every frame is self-delimiting and checksummed, so a reader can tell an intact frame from a torn
or corrupt one (:func:`parse_frame`). Writing is :mod:`~gateway.telemetry.writer`, reading and
tail recovery :mod:`~gateway.telemetry.reader`. Nothing here reads a clock: callers pass
``recv_wall_s`` and ``created_wall_s``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import msgpack

from gateway.contract.errors import RigbusError
from gateway.contract.keys import CONTRACT_VERSION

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



def summary_payload(summary: Mapping[str, Any]) -> bytes:
    """msgpack body for a MISS or END record's payload."""
    return msgpack.packb(dict(summary), use_bin_type=True)
