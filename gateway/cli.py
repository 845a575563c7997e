"""Command line of the gateway: ``python -m gateway run|bench`` (also ``rig-gateway``).

``run`` bridges one rig's CAN bus (python-can's own bus options: ``-i/--interface``,
``-c/--channel``, ``-b/--bitrate``, ``--bus-kwargs``...) to Zenoh (``--listen``, ``--connect``,
``--mode``, ``--zenoh-config``, see :mod:`gateway.contract.cli_options`) with the limits, gains and
timeouts of ``--config FILE.toml``. ``bench`` measures the gateway's added latency (see
:mod:`rigbus_bench.gateway_bench`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType

import can
import zenoh
from can.cli import create_bus_from_namespace

from gateway.config import GatewayConfig, load_config
from gateway.contract.cli_main import CliParser, prepare_parser, run_main
from gateway.contract.cli_options import (
    add_can_arguments,
    add_zenoh_arguments,
    bus_absent,
    bus_description,
    bus_open_error_text,
    config_from_namespace,
    positive_float,
)
from gateway.contract.errors import ConfigError, LinkError
from gateway.contract.extras import MissingExtraError, extra_installed, missing_extra_message
from gateway.contract.keys import validate_rig_id
from gateway.drives.config import PROFILE_NAMES
from gateway.latch import default_latch_path

logger = logging.getLogger(__name__)

#: GIL switch interval of the gateway process, s (CPython's default is 5 ms).
SWITCH_INTERVAL_S = 1e-4


def add_run_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = subparsers.add_parser("run", help="bridge a rig's CAN bus to Zenoh",
                                   description="Run the gateway: the rig's single door between Zenoh and CAN.")
    add_can_arguments(parser)
    add_zenoh_arguments(parser)
    parser.add_argument("--rig-id", default=None, help="rig id in the key space rig/<rig_id>/... "
                                                       "(default: the config file's, else sim0)")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="gateway TOML config (limits, gains, timeouts); example: deploy/rig/gateway.toml")
    parser.add_argument("--drives", choices=PROFILE_NAMES, default=None,
                        help="drive profile of the hoist and top drive: rigbus (rig.dbc frames) or cia402 "
                             "(CANopen CiA 402 nodes, needs rigbus[cia402]); default: the config's [drives] "
                             "profile, else rigbus")
    parser.add_argument("--record", metavar="FILE", default=None,
                        help="record every CAN frame received and sent (.blf, .asc, or any python-can log format)")
    parser.add_argument("--latch-file", metavar="FILE", default=None,
                        help="persist the e-stop latch here so it survives a restart (default: "
                             "$STATE_DIRECTORY/gateway-<rig_id>.estop under systemd, else not persisted)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="RIG_S",
                        help="stop after this many seconds of rig time (RIG_CLOCK; default: run until "
                             "SIGINT/SIGTERM)")
    parser.add_argument("--wall-duration", type=positive_float, default=None, metavar="WALL_S",
                        help="stop after this many seconds of wall-clock time (a bound for scripts)")
    parser.set_defaults(func=cmd_run)


def add_bench_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    # The harness lives outside the product packages (rigbus_bench); it runs python-can-remote.
    from rigbus_bench import gateway_bench as bench

    parser = subparsers.add_parser("bench", help="latency and throughput benchmark of the gateway",
                                   description=bench.__doc__)
    bench.add_arguments(parser)
    parser.set_defaults(func=cmd_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = CliParser(prog="gateway", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True)
    add_run_parser(subparsers)
    add_bench_parser(subparsers)
    return prepare_parser(parser)


def gateway_config(args: argparse.Namespace) -> GatewayConfig:
    cfg = load_config(args.config) if args.config else GatewayConfig()
    if args.rig_id:
        cfg = cfg.with_rig_id(validate_rig_id(args.rig_id))
    if args.drives:
        cfg = dataclasses.replace(cfg, drives=dataclasses.replace(cfg.drives, profile=args.drives))
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from gateway.bridge import Gateway

    if getattr(args, "interface", None) == "udp_multicast":
        raise ConfigError("the udp_multicast interface is not allowed: rigbus CAN stays on loopback or real CAN")
    cfg = gateway_config(args)
    zconf = config_from_namespace(args)
    description = bus_description(args)
    stop = threading.Event()
    bus = BusOpener(args, description, stop)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        logger.warning("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Three threads share the GIL (CAN reader, Zenoh callbacks, control loop): a short switch
    # interval lets the control thread run within ~0.1 ms of an event instead of up to 5 ms.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    wall_deadline = None if args.wall_duration is None else time.monotonic() + args.wall_duration
    with zenoh.open(zconf) as session:
        latch = args.latch_file or default_latch_path(cfg.rig_id)
        gateway = Gateway(cfg, session, bus.open, record_path=args.record, bus_description=description,
                          latch_path=latch)
        gateway.start()
        rig_start_s: float | None = None
        try:
            while not stop.is_set():
                # Short waits while a rig-time bound is set: rig time may run many times faster.
                timeout = 0.5 if args.duration is None else 0.02
                if wall_deadline is not None:
                    timeout = min(timeout, wall_deadline - time.monotonic())
                if timeout <= 0:
                    break
                stop.wait(timeout)
                gateway.check()
                rig_s = gateway.core.rig_time_s
                if rig_s is not None:
                    rig_start_s = rig_s if rig_start_s is None else rig_start_s
                    if args.duration is not None and rig_s - rig_start_s >= args.duration:
                        break
        finally:
            gateway.stop()
    bus.check()
    return 0


class BusOpener:
    """The gateway's bus factory: python-can's bus from the options, with the CLI's failure rules.

    An interface that does not exist (no ``can0``, no kernel CAN) stops the gateway at once; any
    other failure is a :class:`LinkError` the CAN link retries. :meth:`check` at the end of the run
    fails if the bus never opened, so a gateway that bridged nothing does not exit 0.
    """

    def __init__(self, ns: argparse.Namespace, description: str, stop: threading.Event) -> None:
        self._ns = ns
        self._description = description
        self._stop = stop
        self.opened = False
        self.last_error: str | None = None
        self.fatal: str | None = None

    def open(self) -> can.BusABC:
        # python-can wraps a failed open (e.g. the python-can-remote server is down) in an
        # argparse.ArgumentError; CanLink retries LinkErrors, anything else would kill its thread.
        try:
            bus = create_bus_from_namespace(self._ns)
        except argparse.ArgumentError as e:
            self.last_error = bus_open_error_text(e, self._description)
            if bus_absent(e):
                self.fatal = self.last_error
                self._stop.set()
            raise LinkError(self.last_error) from e
        self.opened = True
        return bus

    def check(self) -> None:
        """Raise :class:`LinkError` if the bus was absent or never opened during the run."""
        if self.fatal is not None:
            hint = "" if "install rigbus[" in self.fatal else " (is the interface up? see deploy/can/)"
            raise LinkError(f"{self.fatal}{hint}")
        if not self.opened:
            raise LinkError(self.last_error or f"CAN bus {self._description} never opened")


def cmd_bench(args: argparse.Namespace) -> int:
    from rigbus_bench import gateway_bench as bench

    if not extra_installed("desk"):  # its fake rig is a python-can-remote server
        raise MissingExtraError(missing_extra_message("python-can-remote", "desk"))

    figures = bench.run_bench(samples=args.samples, rate_seconds=args.rate_seconds, rounds=args.rounds)
    if args.json:
        print(json.dumps(figures))
    else:
        print(bench.format_table(figures))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
