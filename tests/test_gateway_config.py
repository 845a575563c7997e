"""Gateway TOML config: the example in deploy/ loads and equals the defaults; strict validation."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from gateway.cli import build_parser, gateway_config, main
from gateway.config import GatewayConfig, config_from_dict, load_config
from gateway.contract.errors import ConfigError

EXAMPLE = Path(__file__).resolve().parent.parent / "deploy" / "rig" / "gateway.toml"


def test_example_config_loads_and_matches_the_defaults() -> None:
    assert load_config(EXAMPLE) == GatewayConfig()


def test_example_config_documents_every_key() -> None:
    data = tomllib.loads(EXAMPLE.read_text())
    for section, value in dataclasses.asdict(GatewayConfig()).items():
        if isinstance(value, dict):
            assert set(data[section]) == set(value), section
    text = EXAMPLE.read_text()
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith("#"):
            assert "#" in line, f"undocumented key: {line}"


@pytest.mark.parametrize(
    "data, fragment",
    [
        ({"limits": {"max_wob_kgs": 3.0}}, "unknown key(s) in [limits]: max_wob_kgs"),
        ({"limitz": {}}, "unknown top-level key(s): limitz"),
        ({"limits": {"max_wob_kg": "heavy"}}, "limits.max_wob_kg must be a finite number"),
        ({"limits": {"max_wob_kg": -1.0}}, "limits.max_wob_kg must be > 0"),
        ({"limits": {"max_rpm": float("nan")}}, "finite"),
        ({"limits": {"travel_min_m": 2.0, "travel_max_m": 1.0}}, "travel_min_m"),
        ({"publish": {"state_hz": 1.0}}, "state_hz must be >= 2"),
        ({"timeouts": {"command_ttl_s": 1.0}}, "command_ttl_s must not exceed"),
        ({"rig_id": "bad/id"}, "rig id"),
        ({"autodriller": True}, "must be a table"),
    ],
)
def test_bad_configs_rejected_with_a_message(data: dict, fragment: str) -> None:
    with pytest.raises(ConfigError) as e:
        config_from_dict(data)
    assert fragment in str(e.value)


def test_partial_config_keeps_other_defaults(tmp_path: Path) -> None:
    path = tmp_path / "g.toml"
    path.write_text('rig_id = "rig7"\n[limits]\nmax_wob_kg = 30\n')
    cfg = load_config(path)
    assert cfg.rig_id == "rig7" and cfg.limits.max_wob_kg == 30.0
    assert cfg.limits.max_rpm == GatewayConfig().limits.max_rpm and cfg.timeouts == GatewayConfig().timeouts


def test_cli_rig_id_overrides_config_and_bad_toml_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "g.toml"
    path.write_text('rig_id = "rig7"\n')
    args = build_parser().parse_args(["run", "-i", "virtual", "-c", "x", "--config", str(path), "--rig-id", "rig8"])
    assert gateway_config(args).rig_id == "rig8"
    path.write_text("[limits\n")
    assert main(["run", "-i", "virtual", "-c", "x", "--config", str(path), "--duration", "0.1"]) == 1
    assert "error: gateway config" in capsys.readouterr().err


def test_cli_refuses_udp_multicast(capsys: pytest.CaptureFixture) -> None:
    assert main(["run", "-i", "udp_multicast", "-c", "239.0.0.1", "--duration", "0.1"]) == 1
    assert "udp_multicast" in capsys.readouterr().err


def test_max_tare_drift_is_configured_and_published() -> None:
    assert GatewayConfig().loadcell.max_tare_drift_kg == 3.0
    assert GatewayConfig().as_dict()["loadcell"]["max_tare_drift_kg"] == 3.0  # config/gateway
    cfg = config_from_dict({"loadcell": {"max_tare_drift_kg": 1.5}})
    assert cfg.loadcell.max_tare_drift_kg == 1.5
    with pytest.raises(ConfigError):
        config_from_dict({"loadcell": {"max_tare_drift_kg": -1.0}})
