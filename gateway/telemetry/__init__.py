"""Telemetry tools: record a rig's Zenoh key space to a crash-safe file, export, plot, monitor.

Uses only the contract modules (:mod:`gateway.contract.keys`, :mod:`gateway.contract.payloads`,
:mod:`gateway.contract.cli_options`), never the gateway bridge. Public API::

    Recorder(session, rig_id, path, config=None)   start()/stop(), context manager, .stats
    read_recording(path) -> Iterator[Record]        scan_recording(path), recover(path)
    export_csv(path, csv_path, wits=False) -> int   plot_recording(path, png_path)

``python -m gateway.telemetry monitor|record|export|plot ...`` is the command line.
Plotting imports matplotlib, so it is imported from :mod:`gateway.telemetry.plot` on use.
"""

from gateway.telemetry.export import export_csv
from gateway.telemetry.reader import RecordingReader, ScanReport, read_recording, recover, scan_recording
from gateway.telemetry.recorder import Recorder, RecorderConfig, RecorderStats
from gateway.telemetry.recording import Record, RecordingError, RecordingHeader, RecordKind
from gateway.telemetry.sequence import KeyStats, SequenceTracker
from gateway.telemetry.writer import RecordingWriter


def plot_recording(path: str, png_path: str) -> int:
    """Plot a recording to PNG (see :func:`gateway.telemetry.plot.plot_recording`)."""
    from gateway.telemetry.plot import plot_recording as _plot

    return _plot(path, png_path)


__all__ = [
    "KeyStats", "Record", "RecordKind", "Recorder", "RecorderConfig", "RecorderStats", "RecordingError",
    "RecordingHeader", "RecordingReader", "RecordingWriter", "ScanReport", "SequenceTracker", "export_csv",
    "plot_recording", "read_recording", "recover", "scan_recording",
]
