"""Read an MCAP recording back as records, tolerating a torn tail (a recorder killed mid-write).

It reads sequentially with the ``mcap`` library's :class:`~mcap.stream_reader.StreamReader`
(chunk CRCs checked), never through the summary section, so a file without one - the recorder
was SIGKILLed - reads the same way as a closed one, up to its first incomplete record:
``EndOfFile`` there means a torn tail, any other decoding error a corrupt one; every message of
every complete chunk before it is yielded. Third parties do the same with
``mcap.reader.NonSeekingReader(f).iter_messages(log_time_order=False)`` catching
``mcap.exceptions.EndOfFile``, or rewrite the file with the Go CLI's ``mcap recover``.
"""

from __future__ import annotations

import logging
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import zstandard
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader

from gateway.telemetry.mcap_codec import (
    HEADER_METADATA,
    KIND_KEY,
    SUMMARY_METADATA,
    from_message,
    header_from_metadata,
    summary_record,
)
from gateway.telemetry.reader import ScanReport
from gateway.telemetry.recording import FrameStatus, Record, RecordingError

logger = logging.getLogger(__name__)


class McapRecordingReader:
    """Iterate the records of an MCAP recording; ``report`` says where and why iteration stopped."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.report = ScanReport()

    def __iter__(self) -> Iterator[Record]:
        report = self.report = ScanReport()
        channels: dict[int, Channel] = {}
        root = ""
        last_t = 0.0
        with open(self.path, "rb") as f:
            report.file_bytes = os.fstat(f.fileno()).st_size
            reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 28)
            records = reader.records
            try:
                for rec in records:
                    if isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            raise RecordingError(f"message on unknown channel {rec.channel_id}")
                        record = from_message(ch.topic, ch.metadata.get(KIND_KEY, "put"), rec.data, rec.log_time,
                                              root)
                        last_t = record.recv_wall_s
                        report.records += 1
                        report.valid_bytes = f.tell()
                        yield record
                    elif isinstance(rec, Metadata):
                        if rec.name == HEADER_METADATA:
                            report.header = header_from_metadata(rec.metadata)
                            root = f"rig/{report.header.rig_id}"
                        elif rec.name == SUMMARY_METADATA:
                            report.records += 1
                            report.clean_end = True
                            yield summary_record(rec.metadata, root, last_t)
                    elif isinstance(rec, Footer):
                        report.status = FrameStatus.END
                    report.valid_bytes = f.tell()
            except InvalidMagic as e:
                raise RecordingError(f"{self.path} is not an MCAP recording (bad magic)") from e
            except (McapError, CRCValidationError, zlib.error, zstandard.ZstdError, ValueError, EOFError,
                    struct.error) as e:
                # A short read inside the last record surfaces as whatever failed to parse it:
                # it is a torn tail when the reader got to the end of the file, else corruption.
                end = max(report.file_bytes, f.tell())
                at_end = isinstance(e, EndOfFile) or f.tell() >= end
                report.file_bytes = end
                report.status = FrameStatus.TORN if at_end else FrameStatus.CORRUPT
                report.clean_end = False
                if not at_end:
                    logger.warning("%s: corrupt record after %d records: %s", self.path, report.records, e)
            if report.status is FrameStatus.END:
                report.valid_bytes = report.file_bytes
            if report.header is None and report.status is FrameStatus.END and report.records == 0:
                raise RecordingError(f"{self.path} is an MCAP file but not a rigbus recording (no {HEADER_METADATA})")
