"""Command line of the telemetry tools: ``python -m gateway.telemetry monitor|record|replay|web|export|plot|info``."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from types import FrameType

import zenoh

from gateway.contract.cli_main import CliParser, prepare_parser, run_main
from gateway.contract.cli_options import (
    add_zenoh_arguments,
    config_from_namespace,
    positive_float,
    resolve_config_file,
)
from gateway.contract.errors import ConfigError, LinkError
from gateway.contract.extras import import_extra
from gateway.contract.keys import DEFAULT_RIG_ID, validate_rig_id

logger = logging.getLogger(__name__)


def _add_rig_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig-id", type=validate_rig_id, default=DEFAULT_RIG_ID, help="rig id (default %(default)s)")
    add_zenoh_arguments(parser)


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT/SIGTERM, so a recording is closed cleanly (END record, fsync).

    The previous handlers are restored on exit (``main`` may run inside another program).
    """
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def cmd_record(ns: argparse.Namespace) -> int:
    from gateway.telemetry.recorder import Recorder, RecorderConfig

    if not (ns.append or ns.force) and os.path.exists(ns.out) and os.path.getsize(ns.out) > 0:
        raise ConfigError(f"{ns.out} exists: use --append to continue it or --force to overwrite it")
    config = RecorderConfig(fsync_interval_s=ns.fsync_interval, flush_interval_s=ns.flush_interval,
                            append=ns.append, advanced=not ns.plain, history_samples=ns.history,
                            record_commands=ns.cmd)
    started = time.monotonic()
    deadline = started + ns.wall_duration if ns.wall_duration is not None else None
    with _stop_on_signals() as stop, zenoh.open(config_from_namespace(ns)) as session:
        recorder = Recorder(session, ns.rig_id, ns.out, config)
        with recorder:
            print(f"recording rig/{ns.rig_id}/** to {ns.out}", file=sys.stderr, flush=True)
            # Bounded by --wall-duration (if given) and by signals; wakes up to print progress.
            while not stop.is_set() and recorder.exception is None:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    break
                stop.wait(ns.progress if remaining is None else min(ns.progress, remaining))
                if ns.progress_output:
                    s = recorder.stats
                    print(f"{s.records} records, {s.bytes} bytes, {s.gaps} gaps ({s.missed_seq} samples), "
                          f"{s.missed_samples} zenoh misses", file=sys.stderr, flush=True)
        stats = recorder.stats
    print(json.dumps(stats.as_dict(), indent=1))
    recorder.check()
    if stats.heard == 0:
        # shared/network-notes.md: a peer-mode session behind a router hears nothing and used to
        # "succeed" with an empty file.
        where = ", ".join(ns.connect) or resolve_config_file(ns.zenoh_config) or "the local network"
        raise LinkError(f"heard nothing: recorded nothing from rig/{ns.rig_id}/** via {where} in "
                        f"{time.monotonic() - started:.1f} s ({ns.out} holds no samples): no gateway, controller "
                        "or simrig there, or another rig id? Across a router use --mode client")
    return 0


def cmd_export(ns: argparse.Namespace) -> int:
    out = ns.out or ns.csv
    fmt = ns.format or ("parquet" if out and out.endswith(".parquet") else "csv")
    if out is None:
        raise ConfigError("export needs --out FILE (or --csv FILE)")
    if fmt == "parquet":
        if ns.wits:
            raise ConfigError("--wits is for CSV (Parquet keeps rigbus units in its schema metadata)")
        from gateway.telemetry.export_parquet import export_parquet

        rows = export_parquet(ns.input, out)
    else:
        from gateway.telemetry.export import export_csv

        rows = export_csv(ns.input, out, wits=ns.wits)
    print(f"{rows} rows written to {out}")
    return 0


def cmd_plot(ns: argparse.Namespace) -> int:
    plot = import_extra("gateway.telemetry.plot", "plot")
    points = plot.plot_recording(ns.input, ns.png)
    print(f"{points} measurement points plotted to {ns.png}")
    return 0


def cmd_info(ns: argparse.Namespace) -> int:
    from gateway.telemetry.reader import recover, scan_recording

    report = recover(ns.input) if ns.recover else scan_recording(ns.input)
    print(json.dumps({
        "header": None if report.header is None else {"rig_id": report.header.rig_id,
                                                      "created_wall_s": report.header.created_wall_s,
                                                      "contract": report.header.contract,
                                                      "meta": report.header.meta},
        "records": report.records, "valid_bytes": report.valid_bytes, "file_bytes": report.file_bytes,
        "dropped_bytes": report.dropped_bytes, "tail": report.status.value, "clean_end": report.clean_end,
        "recovered": bool(ns.recover and report.dropped_bytes),
    }, indent=1))
    return 0


def cmd_monitor(ns: argparse.Namespace) -> int:
    from gateway.telemetry.monitor import run_monitor

    tty = sys.stdout.isatty()
    ansi = tty if ns.ansi is None else ns.ansi
    # The coloured view for people at a terminal (or --rich); plain frames for logs and pipes,
    # or when --plain / --ansi / --no-ansi asks for them.
    rich = ns.rich or (tty and not ns.plain and ns.ansi is None)
    if rich:
        from gateway.telemetry.monitor_rich import require_rich

        require_rich()
    with _stop_on_signals() as stop, zenoh.open(config_from_namespace(ns)) as session:
        run_monitor(session, ns.rig_id, sys.stdout, duration_s=ns.wall_duration, refresh_hz=ns.refresh_hz,
                    ansi=ansi, stop=stop, rich=rich)
    return 0


def cmd_replay(ns: argparse.Namespace) -> int:
    from gateway.telemetry.replay import Replayer, ReplayStats

    def progress(stats: ReplayStats) -> None:
        if not ns.progress_output:
            return
        pct = 100.0 * stats.replayed_s / stats.total_s if stats.total_s > 0 else 100.0
        print(f"\rreplay {ns.input}: {stats.replayed_s:7.1f} / {stats.total_s:.1f} s ({pct:3.0f} %), "
              f"{stats.published} samples, pass {stats.passes + 1}, x{ns.speed:g}",
              end="", file=sys.stderr, flush=True)

    with _stop_on_signals() as stop, zenoh.open(config_from_namespace(ns)) as session:
        replayer = Replayer(session, ns.input, speed=ns.speed, rig_id=ns.rig_id, loop=ns.loop, progress=progress,
                            wait_subscriber_s=ns.wait_subscriber)
        stats = replayer.run(stop)
    if ns.progress_output:
        print(file=sys.stderr)
    print(json.dumps({"published": stats.published, "skipped": stats.skipped, "passes": stats.passes,
                      "per_key": stats.per_key}, indent=1))
    return 0


def cmd_web(ns: argparse.Namespace) -> int:
    from gateway.telemetry.web import require_aiohttp, serve

    require_aiohttp()

    def ready(url: str) -> None:
        print(f"dashboard of rig/{ns.rig_id} at {url}", file=sys.stderr, flush=True)

    with _stop_on_signals() as stop, zenoh.open(config_from_namespace(ns)) as session:
        if ns.wall_duration is not None:
            timer = threading.Timer(ns.wall_duration, stop.set)
            timer.daemon = True
            timer.start()
        serve(session, ns.rig_id, ns.http, stop, ready)
    return 0


def cmd_wits(ns: argparse.Namespace) -> int:
    from gateway.telemetry.wits import run_wits

    def ready(address: str) -> None:
        print(f"WITS-0 feed of rig/{ns.rig_id} on tcp {address}", file=sys.stderr, flush=True)

    with _stop_on_signals() as stop, zenoh.open(config_from_namespace(ns)) as session:
        if ns.wall_duration is not None:
            timer = threading.Timer(ns.wall_duration, stop.set)
            timer.daemon = True
            timer.start()
        records = run_wits(session, ns.rig_id, ns.wits_listen, stop, period_s=ns.period, ready=ready)
    print(json.dumps({"records_sent": records}))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = CliParser(prog="python -m gateway.telemetry", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("record", help="record rig/<id>/** and liveliness to a crash-safe MCAP file")
    _add_rig_arguments(p)
    p.add_argument("--out", required=True, help="file to write: MCAP, or the legacy format if it ends in .rbrec")
    p.add_argument("--wall-duration", type=positive_float, default=None, metavar="WALL_S",
                   help="stop after this many seconds of wall-clock time (default: on SIGINT/SIGTERM)")
    p.add_argument("--append", action="store_true", help="append to an existing recording (recovering its tail)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.add_argument("--fsync-interval", type=float, default=0.5, help="fsync period, s (0: never; default 0.5)")
    p.add_argument("--flush-interval", type=float, default=1.0,
                   help="close and write the open MCAP chunk this often, s: what a crash can lose (default 1)")
    p.add_argument("--plain", action="store_true", help="plain subscriber instead of zenoh-ext AdvancedSubscriber")
    p.add_argument("--cmd", action="store_true", help="record the cmd/* keys too (commands; off by default)")
    p.add_argument("--history", type=int, default=1000, metavar="N",
                   help="samples per key asked from publishers' caches at start, for late publishers and "
                        "after an outage (AdvancedSubscriber; default 1000)")
    p.add_argument("--progress", type=float, default=5.0, help="progress period, s (default 5)")
    p.add_argument("--quiet", dest="progress_output", action="store_false", help="no progress lines")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("monitor", help="live terminal view of meas, state/* and liveliness")
    _add_rig_arguments(p)
    p.add_argument("--wall-duration", type=positive_float, default=None, metavar="WALL_S",
                   help="stop after this many seconds of wall-clock time")
    p.add_argument("--refresh-hz", type=float, default=4.0, help="redraws per second (default 4)")
    p.add_argument("--ansi", dest="ansi", action="store_true", default=None, help="force ANSI redraw")
    p.add_argument("--no-ansi", dest="ansi", action="store_false", help="plain frames (default when not a tty)")
    p.add_argument("--plain", action="store_true",
                   help="plain text frames for logs (default when stdout is not a terminal)")
    p.add_argument("--rich", action="store_true",
                   help="the coloured view with units and trends even when stdout is not a terminal "
                        "(default on a terminal; needs rigbus[monitor])")
    p.set_defaults(func=cmd_monitor)

    p = sub.add_parser("replay", help="republish a recording on Zenoh with its original timing (never cmd/*)")
    p.add_argument("input", help="recording file (.mcap or .rbrec)")
    p.add_argument("--rig-id", type=validate_rig_id, default=None,
                   help="publish as this rig (default: the rig ids of the recording)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="time scale: 2 replays twice as fast, 0 as fast as possible (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end (until SIGINT/SIGTERM)")
    p.add_argument("--wait-subscriber", type=float, default=0.0, metavar="WALL_S",
                   help="wait up to this long for a subscriber before starting (default 0: start at once)")
    p.add_argument("--quiet", dest="progress_output", action="store_false", help="no progress line")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("web", help="live web dashboard (read-only) on --http, default 127.0.0.1:8080")
    _add_rig_arguments(p)
    p.add_argument("--http", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="address to serve on (default 127.0.0.1:8080; port 0: any free port)")
    p.add_argument("--wall-duration", type=positive_float, default=None, metavar="WALL_S",
                   help="stop after this many seconds of wall-clock time (default: on SIGINT/SIGTERM)")
    p.set_defaults(func=cmd_web)

    # --listen is the WITS TCP address here (pinned by issue 13); -l stays the Zenoh listen endpoint.
    p = sub.add_parser("wits", help="WITS-0 ASCII feed (record 01) over TCP for rig displays and mud logging",
                       conflict_handler="resolve")
    _add_rig_arguments(p)
    p.add_argument("--listen", dest="wits_listen", required=True, metavar="HOST:PORT",
                   help="TCP address WITS clients connect to, e.g. 127.0.0.1:7890 (port 0: any free port)")
    p.add_argument("--period", type=positive_float, default=1.0, metavar="WALL_S",
                   help="one record every this many seconds (default 1)")
    p.add_argument("--wall-duration", type=positive_float, default=None, metavar="WALL_S",
                   help="stop after this many seconds of wall-clock time (default: on SIGINT/SIGTERM)")
    p.set_defaults(func=cmd_wits)

    p = sub.add_parser("export", help="export a recording to CSV or Parquet (one row per meas, controller joined)")
    p.add_argument("input", help="recording file")
    p.add_argument("--format", choices=("csv", "parquet"), default=None,
                   help="output format (default: parquet if --out ends in .parquet, else csv)")
    p.add_argument("--out", default=None, help="file to write")
    p.add_argument("--csv", default=None, help="CSV file to write (same as --format csv --out FILE)")
    p.add_argument("--wits", action="store_true",
                   help="CSV in WITS metric units, headed 'MNEMONIC [UNIT]' (WOBA [KDN], TQA [KNM], ...)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("plot", help="plot a recording to PNG (WOB/WOB0, ROP, objective, gradients, torque)")
    p.add_argument("input", help="recording file")
    p.add_argument("--png", required=True, help="PNG file to write")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("info", help="check a recording: records, torn tail; --recover repairs it")
    p.add_argument("input", help="recording file")
    p.add_argument("--recover", action="store_true",
                   help="repair a torn or corrupt tail (.rbrec: truncate it; MCAP: rewrite with a summary)")
    p.set_defaults(func=cmd_info)
    return prepare_parser(parser)


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(build_parser(), argv)
