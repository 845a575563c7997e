"""Every tool's parser follows the one convention (docs/cli.md): same options, same meaning, same place."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path

import pytest

from gateway.contract.cli_main import log_level
from gateway.contract.cli_options import config_from_namespace, make_config
from gateway.contract.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _parsers() -> dict[str, tuple[Callable[[], argparse.ArgumentParser], list[str]]]:
    """Tool -> (its build_parser, the argv of one Zenoh-using command without options)."""
    from controller.cli import build_parser as controller
    from gateway.cli import build_parser as gateway
    from gateway.router import build_parser as router
    from gateway.telemetry.cli import build_parser as telemetry
    from simrig.cli import build_parser as simrig

    return {"gateway": (gateway, ["run"]), "controller": (controller, ["run"]),
            "simrig-bench": (simrig, ["bench"]), "telemetry-record": (telemetry, ["record", "--out", "x"]),
            "telemetry-monitor": (telemetry, ["monitor"]), "router": (router, [])}


TOOLS = ["gateway", "controller", "simrig-bench", "telemetry-record", "telemetry-monitor", "router"]


@pytest.mark.parametrize("tool", TOOLS)
def test_logging_options_before_or_after_the_subcommand(tool: str) -> None:
    build, command = _parsers()[tool]
    head, tail = command[:1], command[1:]
    assert log_level(build().parse_args([*head, *tail]), "WARNING") == logging.WARNING
    assert log_level(build().parse_args([*head, "-v", *tail]), "WARNING") == logging.INFO
    assert log_level(build().parse_args([*head, "-vv", *tail]), "WARNING") == logging.DEBUG
    assert log_level(build().parse_args([*head, "--log-level", "error", *tail]), "WARNING") == logging.ERROR
    if head:  # the same options before the subcommand, and -v counted on both sides
        assert log_level(build().parse_args(["-v", *head, *tail]), "WARNING") == logging.INFO
        assert log_level(build().parse_args(["-v", *head, "-v", *tail]), "WARNING") == logging.DEBUG
        assert log_level(build().parse_args(["--log-level", "ERROR", *head, *tail]), "WARNING") == logging.ERROR
        assert log_level(build().parse_args(["--debug", *head, *tail]), "WARNING") == logging.DEBUG


@pytest.mark.parametrize("tool", TOOLS)
def test_zenoh_options_are_the_shared_ones(tool: str) -> None:
    build, command = _parsers()[tool]
    ns = build().parse_args([*command, "-m", "client", "-e", "tcp/127.0.0.1:7447", "-l", "tcp/127.0.0.1:7448",
                             "--zenoh-config", "z.json5", "--lease-ms", "500"])
    assert (ns.mode, ns.connect, ns.listen, ns.zenoh_config, ns.lease_ms) == (
        "client", ["tcp/127.0.0.1:7447"], ["tcp/127.0.0.1:7448"], "z.json5", 500)


@pytest.mark.parametrize("tool", ["gateway", "simrig"])
def test_can_options_are_python_cans(tool: str) -> None:
    from gateway.cli import build_parser as gateway
    from simrig.cli import build_parser as simrig

    build = {"gateway": gateway, "simrig": simrig}[tool]
    ns = build().parse_args(["run", "-i", "virtual", "-c", "ch0", "-b", "500000",
                             "--bus-kwargs", "receive_own_messages=True"])
    assert (ns.interface, ns.channel, ns.bitrate, ns.bus_kwargs) == ("virtual", "ch0", 500000,
                                                                     {"receive_own_messages": True})


def test_zenoh_config_comes_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from gateway.cli import build_parser

    conf = tmp_path / "z.json5"
    conf.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7999"] } }')
    monkeypatch.setenv("ZENOH_CONFIG", str(conf))
    zconf = config_from_namespace(build_parser().parse_args(["run"]))
    assert zconf.get_json("mode") == '"client"' and "7999" in zconf.get_json("connect/endpoints")
    monkeypatch.setenv("ZENOH_CONFIG", str(tmp_path / "missing.json5"))
    with pytest.raises(ConfigError, match="no such file"):
        config_from_namespace(build_parser().parse_args(["run"]))


@pytest.mark.parametrize("endpoint", ["foo:bar", "tcp/localhost", "tcp/127.0.0.1:70000", "tcp/:7447", "/x"])
def test_malformed_endpoints_are_config_errors(endpoint: str) -> None:
    with pytest.raises(ConfigError, match="endpoint|HOST:PORT"):
        make_config(connect=[endpoint])


def test_duration_flags_say_their_clock() -> None:
    """``--duration`` is rig time everywhere; a wall-clock bound is ``--wall-duration``."""
    from controller.cli import build_parser as controller
    from gateway.cli import build_parser as gateway
    from gateway.telemetry.cli import build_parser as telemetry
    from simrig.cli import build_parser as simrig

    def flag_help(parser: argparse.ArgumentParser, command: str, flag: str) -> str | None:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
        action = sub._option_string_actions.get(flag)
        return None if action is None else str(action.help)

    cases = [(gateway(), "run"), (controller(), "run"), (controller(), "reproduce"), (simrig(), "run"),
             (simrig(), "bench"), (telemetry(), "record"), (telemetry(), "monitor")]
    seen = 0
    for parser, command in cases:
        rig, wall = flag_help(parser, command, "--duration"), flag_help(parser, command, "--wall-duration")
        assert rig is None or "rig time" in rig, (command, rig)
        assert wall is None or "wall-clock" in wall, (command, wall)
        seen += (rig is not None) + (wall is not None)
    assert seen >= len(cases)


def test_simrig_bench_passes_the_zenoh_options_to_every_child(tmp_path: Path) -> None:
    from simrig.bench import BenchOptions, commands
    from simrig.cli import build_parser

    conf = tmp_path / "z.json5"
    conf.write_text("{}")
    ns = build_parser().parse_args(["bench", "-m", "client", "-e", "tcp/127.0.0.1:7001", "--zenoh-config",
                                    str(conf), "--lease-ms", "700", "-l", "tcp/127.0.0.1:7002"])
    from gateway.contract.cli_options import child_zenoh_args

    zargs = child_zenoh_args(ns)
    assert zargs == ["-m", "client", "-e", "tcp/127.0.0.1:7001", "--zenoh-config", str(conf.resolve()),
                     "--lease-ms", "700"]
    cmds = commands(BenchOptions(endpoint=ns.listen[0], zenoh_args=zargs), tmp_path, can_port=12345)
    for name, argv in cmds.items():
        if name == "simrig":  # on CAN only
            continue
        joined = " ".join(argv)
        assert " ".join(zargs) in joined and "tcp/127.0.0.1:7002" in joined, name


def test_gateway_duration_counts_rig_time(can_channel: str) -> None:
    """``gateway run --duration 20`` against a rig at 50x ends after 20 rig s (0.4 s wall), not 20 wall s."""
    import threading
    import time

    import can

    from gateway.cli import main
    from simrig.node import SimRigNode
    from simrig.plant import LabRig

    stop = threading.Event()
    bus = can.Bus(interface="virtual", channel=can_channel)
    node = SimRigNode(bus, LabRig(rng=0), speed=50.0)
    rig = threading.Thread(target=node.run, kwargs={"duration_s": 600.0, "stop": stop}, daemon=True)
    rig.start()
    try:
        started = time.monotonic()
        assert main(["run", "-i", "virtual", "-c", can_channel, "--duration", "20", "--wall-duration", "15"]) == 0
        elapsed_s = time.monotonic() - started
    finally:
        stop.set()
        rig.join(10.0)
        bus.shutdown()
    assert node.rig.t_s >= 20.0  # the rig ran at least the 20 s of rig time the gateway waited for
    assert elapsed_s < 15.0  # ... and the wall-clock bound did not end it
