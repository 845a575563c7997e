"""Command line of the controller: ``python -m controller <subcommand>`` (subcommands registered explicitly).

The shared options and the error/logging edge are the contract's (:mod:`gateway.contract.cli_main`).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from controller.program_cli import add_program_parser
from controller.reproduce.cli import add_reproduce_parser
from controller.run_cli import add_run_parser
from gateway.contract.cli_main import CliParser, prepare_parser, run_main


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = CliParser(prog="rig-controller", description="rigbus extremum-seeking controller")
    subparsers = parser.add_subparsers(dest="command", required=True)
    add_reproduce_parser(subparsers)
    add_run_parser(subparsers)
    add_program_parser(subparsers)
    return prepare_parser(parser)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, configure logging, run the subcommand; ``error: <message>`` and exit 1 on failure."""
    return run_main(build_parser(), argv)
