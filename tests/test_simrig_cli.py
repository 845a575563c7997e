"""simrig command line: parser, errors, run on a virtual bus, demo/bench table."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import can
import pytest

from gateway.contract.cli_main import log_level
from gateway.contract.codec import RigCodec
from simrig.cli import build_parser, main, make_rig


def test_help_explains_every_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--interface", "--channel", "--serve-can", "--speed", "--formation", "--founder", "--no-founder",
                 "--seed", "--duration", "--debug"):
        assert flag in text


def test_console_entry_point_help() -> None:
    out = subprocess.run([sys.executable, "-m", "simrig", "run", "--help"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and "--serve-can HOST:PORT" in out.stdout


def test_founder_flag_and_formation_reach_the_rig() -> None:
    ns = build_parser().parse_args(["run", "--formation", "ab", "--no-founder", "--seed", "3"])
    assert ns.formation == "AB" and ns.founder is False and ns.seed == 3 and ns.speed == 1.0
    rig = make_rig(ns.formation, ns.founder, ns.seed)
    assert [layer.rock.name for layer in rig.config.formation.layers] == ["A", "B"]
    assert not any(layer.founder for layer in rig.config.formation.layers)
    assert all(layer.founder for layer in make_rig("A", None, 0).config.formation.layers)


def test_errors_are_one_line_without_debug(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
                                          tmp_path: Path) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))  # keep any ~/.canrc / CAN_* settings out of the test
    monkeypatch.chdir(tmp_path)
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    assert main(["run"]) == 1  # no bus given
    assert capsys.readouterr().err.startswith("error: cannot open CAN bus")
    assert main(["run", "--serve-can", "127.0.0.1:0", "-i", "virtual"]) == 1
    assert "do not combine" in capsys.readouterr().err
    assert main(["run", "--serve-can", "127.0.0.1:notaport"]) == 1
    assert 'Expected HOST:PORT' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "--speed", "0"])


def test_debug_shows_the_traceback() -> None:
    with pytest.raises(Exception, match="do not combine"):
        main(["--debug", "run", "--serve-can", "127.0.0.1:0", "-i", "virtual"])


def test_run_on_a_virtual_bus_for_a_duration(can_channel: str, capsys: pytest.CaptureFixture[str]) -> None:
    codec = RigCodec()
    with can.Bus(interface="virtual", channel=can_channel) as listener:
        assert main(["run", "-i", "virtual", "-c", can_channel, "--duration", "1", "--speed", "50"]) == 0
        clock = []
        for _ in range(1000):
            msg = listener.recv(timeout=0.0)
            if msg is None:
                break
            frame = codec.decode_message(msg)
            if frame.name == "RIG_CLOCK":
                clock.append(frame.signals)
    assert len(clock) == 50 and clock[-1]["time"] == pytest.approx(1.0) and clock[-1]["speed"] == 50.0
    assert "stopped at rig time 1.00 s" in capsys.readouterr().out


def test_demo_prints_the_drill_off_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--hold", "10"]) == 0
    out = capsys.readouterr().out
    assert "A, founder (Eq. 17)" in out and "STALL" in out and "13 -> 7.86 cm/min" in out
    assert main(["demo", "--hold", "10"]) == 0
    assert capsys.readouterr().out == out  # same seed, same table


def test_bench_subcommand_is_the_three_process_bench() -> None:
    ns = build_parser().parse_args(["bench", "--formation", "ab", "--speed", "20", "--debug"])
    assert ns.func.__module__ == "simrig.bench" and ns.formation == "AB" and ns.speed == 20.0
    assert log_level(ns) == logging.DEBUG
