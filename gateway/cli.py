"""Command line of the gateway: ``python -m gateway run|bench`` (also ``rig-gateway``).

``run`` bridges one rig's CAN bus (python-can's own bus options: ``-i/--interface``,
``-c/--channel``, ``-b/--bitrate``, ``--bus-kwargs``...) to Zenoh (``--listen``, ``--connect``,
``--mode``, ``--zenoh-config``, see :mod:`gateway.contract.cli_options`) with the limits, gains and
timeouts of ``--config FILE.toml``. ``bench`` measures the gateway's added latency (see
:mod:`gateway.bench`).
"""

from __future__ import annotations

import argparse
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
from can.cli import add_bus_arguments, create_bus_from_namespace

from gateway.config import GatewayConfig, load_config
from gateway.contract.cli_options import add_zenoh_arguments, config_from_namespace
from gateway.contract.errors import ConfigError, LinkError, RigbusError
from gateway.contract.keys import validate_rig_id
from gateway.latch import default_latch_path

logger = logging.getLogger(__name__)

#: GIL switch interval of the gateway process, s (CPython's default is 5 ms).
SWITCH_INTERVAL_S = 1e-4


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")


def add_run_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = subparsers.add_parser("run", help="bridge a rig's CAN bus to Zenoh",
                                   description="Run the gateway: the rig's single door between Zenoh and CAN.")
    _add_common(parser)
    add_bus_arguments(parser, group_title="CAN bus (python-can)")
    add_zenoh_arguments(parser)
    parser.add_argument("--rig-id", default=None, help="rig id in the key space rig/<rig_id>/... "
                                                       "(default: the config file's, else sim0)")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="gateway TOML config (limits, gains, timeouts); example: deploy/rig/gateway.toml")
    parser.add_argument("--record", metavar="FILE", default=None,
                        help="record every CAN frame received and sent (.blf, .asc, or any python-can log format)")
    parser.add_argument("--latch-file", metavar="FILE", default=None,
                        help="persist the e-stop latch here so it survives a restart (default: "
                             "$STATE_DIRECTORY/gateway-<rig_id>.estop under systemd, else not persisted)")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many wall seconds (default: run until SIGINT/SIGTERM)")
    parser.set_defaults(func=cmd_run)


def add_bench_parser(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from gateway import bench

    parser = subparsers.add_parser("bench", help="latency and throughput benchmark of the gateway",
                                   description=bench.__doc__)
    _add_common(parser)
    bench.add_arguments(parser)
    parser.set_defaults(func=cmd_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gateway", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True)
    add_run_parser(subparsers)
    add_bench_parser(subparsers)
    return parser


def configure_logging(args: argparse.Namespace) -> None:
    level = logging.DEBUG if args.debug or args.verbose >= 2 else logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def gateway_config(args: argparse.Namespace) -> GatewayConfig:
    cfg = load_config(args.config) if args.config else GatewayConfig()
    if args.rig_id:
        cfg = cfg.with_rig_id(validate_rig_id(args.rig_id))
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from gateway.bridge import Gateway

    if args.interface == "udp_multicast":
        raise ConfigError("the udp_multicast interface is not allowed: rigbus CAN stays on loopback or real CAN")
    cfg = gateway_config(args)
    zconf = config_from_namespace(args)
    description = f"{args.interface or 'default'}:{args.channel or ''}"

    def bus_factory() -> can.BusABC:
        # python-can wraps a failed open (e.g. the python-can-remote server is down) in an
        # argparse.ArgumentError; CanLink retries LinkErrors, anything else would kill its thread.
        try:
            return create_bus_from_namespace(args)
        except argparse.ArgumentError as e:
            cause = e.__cause__ or e
            raise LinkError(f"cannot open CAN bus {description}: {type(cause).__name__}: {cause}") from e

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        logger.warning("signal %d: stopping", signum)
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Three threads share the GIL (CAN reader, Zenoh callbacks, control loop): a short switch
    # interval lets the control thread run within ~0.1 ms of an event instead of up to 5 ms.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    with zenoh.open(zconf) as session:
        latch = args.latch_file or default_latch_path(cfg.rig_id)
        gateway = Gateway(cfg, session, bus_factory, record_path=args.record, bus_description=description,
                          latch_path=latch)
        gateway.start()
        try:
            while not stop.is_set():
                timeout = 0.5 if deadline is None else min(0.5, deadline - time.monotonic())
                if timeout <= 0:
                    break
                stop.wait(timeout)
                gateway.check()
        finally:
            gateway.stop()
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from gateway import bench

    figures = bench.run_bench(samples=args.samples, rate_seconds=args.rate_seconds, rounds=args.rounds)
    if args.json:
        print(json.dumps(figures))
    else:
        print(bench.format_table(figures))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args)
    try:
        return int(args.func(args))
    except (RigbusError, OSError, can.CanError) as e:
        if args.debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
