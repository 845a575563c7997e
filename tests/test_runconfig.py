"""Controller run config: the example TOML, presets, strict validation with the key in the message."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from controller.runconfig import (
    LAB_WOB_RPM_TORQUE_LIMIT_NM,
    PRESETS,
    ControllerConfig,
    SeekerKind,
    build_program,
    config_from_dict,
    load_config,
)
from controller.wob_rpm_seeker import WobRpmSeeker
from controller.wob_seeker import WobSeeker
from gateway.contract.errors import ConfigError

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "rig" / "controller.toml"


def test_example_config_loads_and_builds_the_article2_seeker() -> None:
    cfg = load_config(EXAMPLE)
    assert cfg.rig_id == "sim0"
    assert cfg.seeker.resolved_kind is SeekerKind.WOB
    assert cfg.zenoh.connect == ["tcp/127.0.0.1:7447"]
    program = build_program(cfg)
    assert isinstance(program.seeker, WobSeeker)
    sc = program.seeker.config
    assert (sc.wob0_kg, sc.rpm, sc.amplitude_kg, sc.period_s, sc.mu) == (15.0, 200.0, 2.5, 40.0, 0.1)
    assert math.isinf(sc.torque_limit_nm)
    assert sc.limits.wob_max_kg == 45.0


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_builds(name: str) -> None:
    program = build_program(config_from_dict({"seeker": {"preset": name}}))
    preset = PRESETS[name]
    cls = WobSeeker if preset.kind is SeekerKind.WOB else WobRpmSeeker
    assert isinstance(program.seeker, cls)
    assert program.seeker.wob0 == preset.wob0_kg


def test_torque_preset_and_overrides_reach_the_seeker() -> None:
    cfg = config_from_dict({"seeker": {"preset": "article2_torque", "wob0_kg": 20,
                                       "overrides": {"mu": 0.2, "safety_factor": 2}}})
    seeker = build_program(cfg).seeker
    assert isinstance(seeker, WobSeeker)
    assert (seeker.config.torque_limit_nm, seeker.config.mu, seeker.config.safety_factor) == (4.5, 0.2, 2.0)
    assert seeker.wob0 == 20.0


def test_wob_rpm_kind_overrides_the_preset_kind() -> None:
    cfg = ControllerConfig().with_overrides(kind=SeekerKind.WOB_RPM, wob0_kg=25.0, torque_limit_nm=5.0)
    seeker = build_program(cfg).seeker
    assert isinstance(seeker, WobRpmSeeker)
    assert (seeker.wob0, seeker.rpm0, seeker.config.torque_limit_nm) == (25.0, 200.0, 5.0)


@pytest.mark.parametrize(
    ("doc", "words"),
    [
        ({"seekr": {}}, "seekr"),
        ({"seeker": {"wob0": 15}}, "wob0"),
        ({"seeker": {"kind": "rpm"}}, "seeker.kind"),
        ({"seeker": {"preset": "article9"}}, "article9"),
        ({"seeker": {"wob0_kg": "15"}}, "seeker.wob0_kg"),
        ({"seeker": {"wob0_kg": -1.0}}, "seeker.wob0_kg"),
        ({"seeker": {"wob_min_kg": 30, "wob_max_kg": 20}}, "seeker.wob_min_kg"),
        ({"seeker": {"overrides": {"not_a_field": 1.0}}}, "not_a_field"),
        ({"seeker": {"overrides": {"mu": True}}}, "seeker.overrides.mu"),
        ({"program": {"tag_speed_m_s": 0}}, "program.tag_speed_m_s"),
        ({"program": {"tare_attempts": 1.5}}, "program.tare_attempts"),
        ({"program": {"use_filtered_wob": 1}}, "program.use_filtered_wob"),
        ({"loop": {"state_hz": math.nan}}, "loop.state_hz"),
        ({"zenoh": {"connect": "tcp/127.0.0.1:7447"}}, "zenoh.connect"),
        ({"rig_id": "a/b"}, "a/b"),
        ({"program": 3}, "[program]"),
    ],
)
def test_bad_configs_raise_config_error_naming_the_key(doc: dict, words: str) -> None:
    with pytest.raises(ConfigError, match=None) as info:
        build_program(config_from_dict(doc))
    assert words in str(info.value)


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[seeker\nkind = 'wob'\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_wob_rpm_seeker_gets_a_torque_limit_below_the_stall_by_default() -> None:
    seeker = build_program(ControllerConfig().with_overrides(kind=SeekerKind.WOB_RPM)).seeker
    assert isinstance(seeker, WobRpmSeeker)
    assert seeker.config.torque_limit_nm == LAB_WOB_RPM_TORQUE_LIMIT_NM < 7.2
    assert math.isinf(build_program(ControllerConfig()).seeker.config.torque_limit_nm)


def test_command_line_overrides_are_validated_too() -> None:
    with pytest.raises(ConfigError, match="seeker.wob0_kg"):
        ControllerConfig().with_overrides(wob0_kg=-3.0)
    with pytest.raises(ConfigError, match="seeker.torque_limit_nm"):
        ControllerConfig().with_overrides(torque_limit_nm=math.inf)


def test_run_command_line_overrides_the_file(tmp_path: Path) -> None:
    from controller.cli import build_parser
    from controller.run_cli import config_from_args, static_state

    path = tmp_path / "c.toml"
    path.write_text('rig_id = "rigA"\n[seeker]\nwob0_kg = 18.0\n[program]\ntarget_depth_m = 0.4\n')
    args = build_parser().parse_args(["run", "--config", str(path), "--preset", "article2_torque", "--seeker",
                                      "wob_rpm", "--target-depth", "0.3", "--rig-id", "rig7", "--exit-when-done"])
    cfg = config_from_args(args)
    assert (cfg.rig_id, cfg.seeker.preset, cfg.seeker.resolved_kind) == ("rig7", "article2_torque", SeekerKind.WOB_RPM)
    assert cfg.seeker.resolved_wob0_kg == 18.0 and cfg.program.target_depth_m == 0.3 and cfg.loop.exit_when_done
    assert static_state(cfg)["torque_limit_nm"] == 4.5
    bad = build_parser().parse_args(["run", "--rig-id", "no/slash"])
    with pytest.raises(ConfigError, match="no/slash"):
        config_from_args(bad)
