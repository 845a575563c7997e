"""Command line of the controller: ``python -m controller <subcommand>`` (subcommands registered explicitly)."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from controller.reproduce.cli import add_reproduce_parser
from controller.run_cli import add_run_parser
from gateway.contract.errors import RigbusError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(prog="rig-controller", description="rigbus extremum-seeking controller")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    parser.add_argument("--log-level", default="WARNING", help="logging level (default WARNING)")
    subparsers = parser.add_subparsers(dest="command", required=True)
    add_reproduce_parser(subparsers)
    add_run_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, configure logging, run the subcommand; ``error: <message>`` and exit 1 on failure."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.debug else getattr(logging, str(args.log_level).upper(), logging.WARNING)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except (RigbusError, OSError, ValueError) as e:
        if args.debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
