"""The one command-line convention of every rigbus tool: shared options and their Zenoh config.

Every tool (``rig-gateway``, ``rig-controller``, ``rig-simrig``, ``rig-telemetry``,
``python -m gateway.router``) takes the same options with the same meaning (docs/cli.md):

- Zenoh (:func:`add_zenoh_arguments`): ``-m/--mode``, ``-e/--connect``, ``-l/--listen``,
  ``--zenoh-config FILE`` (json5, default ``$ZENOH_CONFIG``), ``--multicast-scouting`` (off by
  default), ``--lease-ms``;
- CAN (:func:`add_can_arguments`): python-can's own ``-i/-c/-b/--bus-kwargs`` ... options;
- logging (:mod:`gateway.contract.cli_main`): ``-v/--verbose``, ``--log-level``, ``--debug``,
  before or after the subcommand.

Part of the contract (the controller and simrig import it); it builds configs and never opens a
session or a bus. Every mistake in these options is a :class:`ConfigError` naming the option.
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import zenoh
from can.cli import add_bus_arguments

from gateway.contract.errors import ConfigError
from gateway.contract.extras import extra_installed, missing_extra_message

#: Link lease used by rigbus unless a config file says otherwise, ms. Short, so a hung peer
#: (SIGSTOP) is noticed in about a second instead of the default 10 s.
DEFAULT_LEASE_MS = 1000
#: Batches per transmit queue for the priorities rigbus publishes on (Zenoh's default is 2). With
#: DROP congestion control, Zenoh drops a sample after 1 ms without a free batch, so a 5 ms
#: scheduling stall at 400 meas/s (--speed 8) loses samples with 2; 16 absorb ~40 ms.
TX_QUEUE_BATCHES = 16
_TX_QUEUE_PRIORITIES = ("real_time", "interactive_high", "interactive_low", "data_high", "data")
#: Listen endpoint used when none is given and no config file is loaded.
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
#: Where a router listens without an endpoint or a config file: Zenoh's own default port, loopback
#: only (Zenoh's built-in router default, tcp/[::]:7447, is every interface with no authentication).
LOOPBACK_ROUTER = "tcp/127.0.0.1:7447"
#: Environment variable naming the Zenoh config file when ``--zenoh-config`` is not given
#: (zenohd and the zenoh examples use the same name).
ZENOH_CONFIG_ENV = "ZENOH_CONFIG"
ZENOH_MODES = ("peer", "client", "router")
#: python-can interface name of python-can-remote (the [desk] extra).
REMOTE_INTERFACE = "remote"

#: ``<protocol>/<address>[?<metadata>][#<config>]`` (Zenoh's endpoint syntax).
_ENDPOINT = re.compile(r"(?P<proto>[a-z][a-z0-9-]*)/(?P<address>[^?#]+)(\?[^#]*)?(#.*)?")
#: Protocols whose address is HOST:PORT (checked here, so a typo fails before Zenoh starts).
_HOST_PORT_PROTOCOLS = {"tcp", "udp", "tls", "quic", "ws"}
#: Errors of opening a bus that mean the interface is not there: no such device (``can0``
#: missing), no CAN support in the kernel at all.
_ABSENT_ERRNOS = {errno.ENODEV, errno.EAFNOSUPPORT}
#: Zenoh appends the Rust source location to its messages; users need only the first part.
_RUST_LOCATION = re.compile(r"\s+at /\S+:\d+\.?")


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the Zenoh options to ``parser`` (one ``zenoh`` group)."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("-m", "--mode", choices=ZENOH_MODES, default=None,
                       help="Zenoh session mode (default: peer, or what --zenoh-config says)")
    group.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                       help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                       help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help=f"Zenoh json5 config file (default: ${ZENOH_CONFIG_ENV} if set); "
                            "the options above override it")
    group.add_argument("--multicast-scouting", action="store_true", default=False,
                       help="enable multicast scouting (off by default: rigs connect explicitly)")
    group.add_argument("--lease-ms", type=int, default=None,
                       help=f"transport link lease in ms (default {DEFAULT_LEASE_MS} unless the config file sets it)")


def add_can_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's own bus options (``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--bus-kwargs``...)."""
    add_bus_arguments(parser, group_title="CAN bus (python-can)")
    interface = parser._option_string_actions["--interface"]
    if interface.choices is not None and REMOTE_INTERFACE not in interface.choices:
        # python-can lists only installed interfaces; without the [desk] extra, "-i remote" should
        # say which extra to install rather than list the other interfaces.
        interface.choices = sorted([*interface.choices, REMOTE_INTERFACE])


def positive_float(text: str) -> float:
    """argparse ``type`` of durations, speeds and rates: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def zenoh_error_text(error: BaseException) -> str:
    """A Zenoh binding error as one readable line (without the Rust source location)."""
    text = _RUST_LOCATION.sub("", str(error)).strip()
    return " ".join(text.split())


def validate_endpoint(endpoint: str, option: str = "endpoint") -> str:
    """``endpoint`` if it is a well-formed Zenoh endpoint, else :class:`ConfigError` naming ``option``."""
    m = _ENDPOINT.fullmatch(endpoint)
    if m is None:
        raise ConfigError(f"{option} {endpoint!r} is not a Zenoh endpoint: expected PROTOCOL/ADDRESS, "
                          "e.g. tcp/127.0.0.1:7447")
    if m["proto"] in _HOST_PORT_PROTOCOLS:
        host, sep, port = m["address"].rpartition(":")
        if not sep or not host or not port.isdigit() or int(port) > 65535:
            raise ConfigError(f"{option} {endpoint!r}: the address must be HOST:PORT with a port 0-65535")
    return endpoint


def resolve_config_file(path: str | None, fallback: str | None = None) -> str | None:
    """The Zenoh config file to use: ``path`` (the option), else ``fallback``, else ``$ZENOH_CONFIG``."""
    return path or fallback or os.environ.get(ZENOH_CONFIG_ENV) or None


def load_config_file(path: str) -> zenoh.Config:
    """``zenoh.Config.from_file`` with a :class:`ConfigError` for a missing or malformed file."""
    if not Path(path).is_file():
        raise ConfigError(f"--zenoh-config {path}: no such file")
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as e:
        raise ConfigError(f"--zenoh-config {path} is not a valid Zenoh json5 config: {zenoh_error_text(e)}") from e


def _insert(conf: zenoh.Config, key: str, value: object, what: str) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ConfigError(f"{what}: {zenoh_error_text(e)}") from e


#: Reconnection of a lost ``connect`` endpoint: first retry after 250 ms, then at most every 1 s.
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}


def make_config(
    mode: str | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | None = None,
    multicast_scouting: bool = False,
    lease_ms: int | None = None,
    timestamping: bool = True,
) -> zenoh.Config:
    """Build a ``zenoh.Config`` from the rigbus options (file first, options on top).

    Raises :class:`ConfigError` for a missing or malformed file, an unknown mode, a malformed
    endpoint or a non-positive lease.
    """
    if mode is not None and mode not in ZENOH_MODES:
        raise ConfigError(f"--mode {mode!r} is not one of {', '.join(ZENOH_MODES)}")
    for endpoint in connect:
        validate_endpoint(endpoint, "--connect")
    for endpoint in listen:
        validate_endpoint(endpoint, "--listen")
    if lease_ms is not None and lease_ms <= 0:
        raise ConfigError(f"--lease-ms must be > 0, got {lease_ms}")
    conf = load_config_file(config_file) if config_file else zenoh.Config()
    if mode is not None:
        _insert(conf, "mode", mode, "--mode")
    if connect:
        _insert(conf, "connect/endpoints", list(connect), "--connect")
    if listen:
        _insert(conf, "listen/endpoints", list(listen), "--listen")
    elif not config_file and mode in (None, "peer"):
        # Zenoh's built-in peer default is tcp/[::]:0, a random port on every interface. Without
        # an explicit endpoint or a deploy config, listen on loopback only (peers on this machine
        # can still reach each other directly, nothing outside can reach us).
        _insert(conf, "listen/endpoints", [LOOPBACK_ANY_PORT], "--listen")
    elif not config_file and mode == "router":
        _insert(conf, "listen/endpoints", [LOOPBACK_ROUTER], "--listen")
    if not config_file or not multicast_scouting:
        _insert(conf, "scouting/multicast/enabled", bool(multicast_scouting), "--multicast-scouting")
    if lease_ms is not None or not config_file:
        _insert(conf, "transport/link/tx/lease", int(lease_ms or DEFAULT_LEASE_MS), "--lease-ms")
    if not config_file:
        # Reconnect fast after a link comes back (Zenoh's default backs off to 4 s): live data
        # must be back within ~2 s of a healed partition (tests/network).
        _insert(conf, "connect/retry", CONNECT_RETRY, "connect retry")
        for priority in _TX_QUEUE_PRIORITIES:
            _insert(conf, f"transport/link/tx/queue/size/{priority}", TX_QUEUE_BATCHES, "queue size")
    if timestamping:
        _insert(conf, "timestamping/enabled", True, "timestamping")
    return conf


def config_from_namespace(ns: argparse.Namespace, mode: str | None = None) -> zenoh.Config:
    """``make_config`` from parsed :func:`add_zenoh_arguments` options (``mode``: the tool's default)."""
    return make_config(
        mode=ns.mode or mode,
        connect=ns.connect,
        listen=ns.listen,
        config_file=resolve_config_file(ns.zenoh_config),
        multicast_scouting=ns.multicast_scouting,
        lease_ms=ns.lease_ms,
    )


def child_zenoh_args(ns: argparse.Namespace) -> list[str]:
    """The Zenoh options of ``ns`` except ``--listen``, as arguments for a child rigbus process.

    A tool that starts others (``simrig bench``) passes its ``-m``, ``-e``, ``--zenoh-config``,
    ``--lease-ms`` and ``--multicast-scouting`` on, so one set of options configures them all.
    """
    args: list[str] = []
    if ns.mode:
        args += ["-m", ns.mode]
    for endpoint in ns.connect:
        args += ["-e", validate_endpoint(endpoint, "--connect")]
    config_file = resolve_config_file(ns.zenoh_config)
    if config_file:
        load_config_file(config_file)  # fail here, not in four children
        args += ["--zenoh-config", str(Path(config_file).resolve())]
    if ns.lease_ms is not None:
        args += ["--lease-ms", str(ns.lease_ms)]
    if ns.multicast_scouting:
        args.append("--multicast-scouting")
    return args


def bus_open_cause(error: BaseException) -> BaseException:
    """The real reason a bus did not open (python-can's CLI wraps it in an ``argparse.ArgumentError``)."""
    if isinstance(error, argparse.ArgumentError) and error.__cause__ is not None:
        return error.__cause__
    return error


def bus_open_error_text(error: BaseException, description: str) -> str:
    """``cannot open CAN bus <description>: <reason>`` for a failed ``create_bus_from_namespace``."""
    cause = bus_open_cause(error)
    if description.startswith(f"{REMOTE_INTERFACE}:") and not extra_installed("desk"):
        return f"cannot open CAN bus {description}: {missing_extra_message('python-can-remote', 'desk')}"
    return f"cannot open CAN bus {description}: {type(cause).__name__}: {cause}"


def bus_absent(error: BaseException) -> bool:
    """True if the bus failed because its interface does not exist (retrying cannot help)."""
    cause = bus_open_cause(error)
    while cause is not None:
        if isinstance(cause, OSError) and cause.errno in _ABSENT_ERRNOS:
            return True
        if isinstance(cause, (ImportError, NotImplementedError)):  # backend missing on this machine
            return True
        cause = cause.__cause__
    return False


def bus_description(ns: argparse.Namespace) -> str:
    """``interface:channel`` of the parsed CAN options, for messages."""
    return f"{getattr(ns, 'interface', None) or 'default'}:{getattr(ns, 'channel', None) or ''}"
