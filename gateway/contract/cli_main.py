"""The one ``main()`` of every rigbus tool: parse, configure logging, run, map errors to one line.

:func:`run_main` gives every tool the same edge (docs/cli.md):

- ``-v/--verbose`` (repeatable: ``-v`` INFO, ``-vv`` DEBUG), ``--log-level LEVEL`` and ``--debug``
  (= ``--log-level DEBUG``) are accepted before *and* after the subcommand (they are added to
  every subparser, including ones registered later by other modules);
- a usage mistake (unknown option, bad choice, missing argument) prints ``error: ...`` on one line
  and exits 2 (:class:`CliParser` replaces argparse's usage dump);
- any error of the command prints ``error: ...`` on one line and exits 1; the traceback is shown
  only when the log level is DEBUG; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

import can
import zenoh

from gateway.contract.cli_options import zenoh_error_text
from gateway.contract.errors import RigbusError

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
#: Exit status of a failed command (argparse uses 2 for usage errors, Ctrl-C is 130).
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
#: Namespace attributes of the logging options given after the subcommand.
_SUB = "sub_"


class CliParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one ``error: ...`` line (subparsers inherit it)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"error: {' '.join(message.split())} (see {self.prog} --help)\n")


def add_logging_arguments(parser: argparse.ArgumentParser, subcommand: bool = False) -> None:
    """``-v/--verbose``, ``--log-level``, ``--debug`` on ``parser`` (after a subcommand: ``subcommand``)."""
    if "--log-level" in parser._option_string_actions:
        return
    prefix = _SUB if subcommand else ""
    unset = argparse.SUPPRESS if subcommand else None
    group = parser.add_argument_group("logging")
    group.add_argument("-v", "--verbose", action="count", dest=f"{prefix}verbose",
                       default=argparse.SUPPRESS if subcommand else 0,
                       help="more logging: -v INFO, -vv DEBUG (repeatable; before or after the subcommand)")
    group.add_argument("--log-level", type=str.upper, choices=LOG_LEVELS, dest=f"{prefix}log_level",
                       default=unset, metavar="LEVEL",
                       help=f"log level: {', '.join(LOG_LEVELS)}; DEBUG also shows tracebacks")
    group.add_argument("--debug", action="store_true", dest=f"{prefix}debug", default=unset or False,
                       help="same as --log-level DEBUG")


def _subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    found: list[argparse.ArgumentParser] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                found.append(sub)
                found.extend(_subparsers(sub))
    return found


def prepare_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the logging options to ``parser`` and to every subparser (idempotent)."""
    add_logging_arguments(parser)
    for sub in _subparsers(parser):
        add_logging_arguments(sub, subcommand=True)
    return parser


def log_level(ns: argparse.Namespace, default: str = "WARNING") -> int:
    """The level the options ask for: ``--debug``, else ``--log-level``, else ``-v`` count, else ``default``."""
    if getattr(ns, "debug", False) or getattr(ns, f"{_SUB}debug", False):
        return logging.DEBUG
    name = getattr(ns, f"{_SUB}log_level", None) or getattr(ns, "log_level", None)
    if name:
        return int(logging.getLevelName(name))
    verbose = int(getattr(ns, "verbose", 0) or 0) + int(getattr(ns, f"{_SUB}verbose", 0) or 0)
    if verbose >= 2:
        return logging.DEBUG
    if verbose == 1:
        return min(logging.INFO, int(logging.getLevelName(default)))
    return int(logging.getLevelName(default))


def error_text(error: BaseException) -> str:
    """One line for ``error: ...``: the message of our errors, the type too for anything else."""
    if isinstance(error, zenoh.ZError):
        text = f"zenoh: {zenoh_error_text(error)}"
    elif isinstance(error, (RigbusError, OSError, can.CanError, ValueError)):
        text = str(error) or type(error).__name__
    else:  # a bug, not a user mistake: say so and where to get details
        text = f"internal error {type(error).__name__}: {error} (--log-level DEBUG shows the traceback)"
    return " ".join(text.split())


def run_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None, *,
             default_log_level: str = "WARNING",
             func: Callable[[argparse.Namespace], Any] | None = None) -> int:
    """Parse ``argv``, configure logging, run ``ns.func(ns)`` (or ``func``); the exit status.

    Every exception of the command becomes ``error: <one line>`` on stderr and status 1, unless
    the log level is DEBUG (then it propagates with its traceback).
    """
    ns = prepare_parser(parser).parse_args(argv)
    level = log_level(ns, default_log_level)
    logging.basicConfig(level=level, format=LOG_FORMAT, stream=sys.stderr)
    logging.getLogger().setLevel(level)
    command = func or getattr(ns, "func", None)
    if command is None:
        parser.error("a command is required")
    try:
        return int(command(ns) or 0)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except Exception as e:
        if level <= logging.DEBUG:
            raise
        sys.stderr.write(f"error: {error_text(e)}\n")
        sys.stderr.flush()
        return EXIT_ERROR
