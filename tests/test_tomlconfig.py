"""The one strict TOML loader (gateway.contract.tomlconfig) behind both the gateway and controller configs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from gateway.contract.errors import ConfigError
from gateway.contract.tomlconfig import NumberRule, TomlSchema


@dataclass
class Part:
    size_m: float = 1.0
    offset_m: float = 0.0
    gain: float | None = None
    count: int = 1
    on: bool = False
    name: str = "x"
    tags: list[str] = field(default_factory=list)
    extra: dict[str, float] = field(default_factory=dict)


SCHEMA = TomlSchema("test config", {"part": Part}, NumberRule.of(zero_ok={"gain"}, signed_ok={"offset_m"}))


def test_every_annotation_is_checked_and_converted() -> None:
    got = SCHEMA.from_dict({"rig_id": "r1", "part": {"size_m": 2, "offset_m": -0.5, "gain": 0, "count": 3,
                                                     "on": True, "name": "y", "tags": ["a"], "extra": {"k": -1}}})
    assert got["rig_id"] == "r1"
    assert got["part"] == Part(2.0, -0.5, 0.0, 3, True, "y", ["a"], {"k": -1.0})
    assert isinstance(got["part"].size_m, float)


@pytest.mark.parametrize(("doc", "message"), [
    ({"part": {"size_m": 0}}, "part.size_m must be > 0, got 0"),
    ({"part": {"gain": -1}}, "part.gain must be >= 0, got -1"),
    ({"part": {"size_m": True}}, "part.size_m must be a finite number"),
    ({"part": {"size_m": float("nan")}}, "part.size_m must be a finite number"),
    ({"part": {"count": 0}}, "part.count must be a positive integer"),
    ({"part": {"on": 1}}, "part.on must be true or false"),
    ({"part": {"name": 3}}, "part.name must be a string"),
    ({"part": {"tags": "a"}}, "part.tags must be a list of strings"),
    ({"part": {"extra": {"k": "v"}}}, "part.extra.k must be a finite number"),
    ({"part": {"sise_m": 1}}, r"unknown key\(s\) in \[part\]: sise_m"),
    ({"part": 3}, r"\[part\] must be a table"),
    ({"parts": {}}, r"unknown top-level key\(s\): parts"),
])
def test_mistakes_name_the_key(doc: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        SCHEMA.from_dict(doc)


def test_files_missing_or_malformed(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read test config"):
        SCHEMA.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[part\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        SCHEMA.load(bad)


def test_gateway_and_controller_use_it_with_their_own_number_rules() -> None:
    from controller.runconfig import SCHEMA as CONTROLLER
    from controller.runconfig import config_from_dict as controller_config
    from gateway.config import SCHEMA as GATEWAY
    from gateway.config import config_from_dict as gateway_config

    assert isinstance(GATEWAY, TomlSchema) and isinstance(CONTROLLER, TomlSchema)
    assert gateway_config({"limits": {"travel_min_m": -0.1}}).limits.travel_min_m == -0.1  # signed
    assert gateway_config({"pump": {"flow_lpm": 0}}).pump.flow_lpm == 0.0  # zero: the pump never runs
    # [lockstep]'s module does not postpone annotations: its field types are classes, not strings
    assert gateway_config({"lockstep": {"reply_timeout_s": 2}}).lockstep.reply_timeout_s == 2.0
    with pytest.raises(ConfigError, match="pump.flow_lpm must be >= 0"):
        gateway_config({"pump": {"flow_lpm": -1}})
    assert controller_config({"seeker": {"wob_min_kg": 0}}).seeker.wob_min_kg == 0.0
    with pytest.raises(ConfigError, match="seeker.wob_min_kg must be >= 0"):
        controller_config({"seeker": {"wob_min_kg": -1}})
    with pytest.raises(ConfigError, match="seeker.kind must be one of"):
        controller_config({"seeker": {"kind": "wobble"}})
