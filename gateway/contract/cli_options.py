"""Zenoh command-line arguments in zenoh-python's style, shared by every rigbus CLI.

``--mode``, ``--connect/-e``, ``--listen/-l``, ``--zenoh-config FILE`` (json5), plus
``--no-multicast-scouting`` (default on: scouting is off) and ``--lease-ms``. Part of the
contract: the gateway, controller, simrig bench and telemetry tools all take the same options.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import zenoh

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


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the Zenoh options to ``parser``."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                       help="Zenoh session mode (default: peer, or what --zenoh-config says)")
    group.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                       help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                       help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help="Zenoh json5 config file; the options above override it")
    group.add_argument("--multicast-scouting", action="store_true", default=False,
                       help="enable multicast scouting (off by default: rigs connect explicitly)")
    group.add_argument("--lease-ms", type=int, default=None,
                       help=f"transport link lease in ms (default {DEFAULT_LEASE_MS} unless the config file sets it)")


def make_config(
    mode: str | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | None = None,
    multicast_scouting: bool = False,
    lease_ms: int | None = None,
    timestamping: bool = True,
) -> zenoh.Config:
    """Build a ``zenoh.Config`` from the rigbus options (file first, options on top)."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if mode is not None:
        conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif not config_file and mode in (None, "peer"):
        # Zenoh's built-in peer default is tcp/[::]:0, a random port on every interface. Without
        # an explicit endpoint or a deploy config, listen on loopback only (peers on this machine
        # can still reach each other directly, nothing outside can reach us).
        conf.insert_json5("listen/endpoints", json.dumps([LOOPBACK_ANY_PORT]))
    if not config_file or not multicast_scouting:
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    if lease_ms is not None or not config_file:
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms or DEFAULT_LEASE_MS)))
    if not config_file:
        for priority in _TX_QUEUE_PRIORITIES:
            conf.insert_json5(f"transport/link/tx/queue/size/{priority}", str(TX_QUEUE_BATCHES))
    if timestamping:
        conf.insert_json5("timestamping/enabled", "true")
    return conf


def config_from_namespace(ns: argparse.Namespace) -> zenoh.Config:
    """``make_config`` from parsed :func:`add_zenoh_arguments` options."""
    return make_config(
        mode=ns.mode,
        connect=ns.connect,
        listen=ns.listen,
        config_file=ns.zenoh_config,
        multicast_scouting=ns.multicast_scouting,
        lease_ms=ns.lease_ms,
    )
