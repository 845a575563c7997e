"""Typed status payloads: strict parsing, unknown keys kept, JSON Schema that matches the wire map."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgpack
import pytest
from gateway_rig import RigHarness

from gateway.contract.errors import PayloadError
from gateway.contract.payloads import HoistMode
from gateway.contract.reports import ControllerStatus, GatewayConfigReport, GatewayStatus, TareReply
from gateway.contract.typed import from_map, json_schema, to_map


@dataclass
class Inner:
    x_m: float
    ok: bool = False


@dataclass
class Outer:
    t: float
    seq: int
    mode: HoistMode
    inner: Inner
    ages_s: dict[str, float | None]
    tags: list[str]
    maybe: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def test_round_trip_keeps_unknown_keys_in_extra() -> None:
    wire = {"t": 1.5, "seq": 3, "mode": "wob", "inner": {"x_m": 2, "ok": True}, "ages_s": {"A": None, "B": 0.1},
            "tags": ["a"], "future_field": [1, 2]}
    obj = from_map(Outer, wire)
    assert obj.mode is HoistMode.WOB and obj.inner == Inner(2.0, True) and obj.extra == {"future_field": [1, 2]}
    assert to_map(obj) == {**wire, "inner": {"x_m": 2.0, "ok": True}, "maybe": None}


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"t": "1"}, 'field "t" must be a number'),
        ({"t": True}, 'field "t" must be a number'),
        ({"seq": 1.0}, 'field "seq" must be an integer'),
        ({"mode": "fly"}, 'field "mode" has unknown value'),
        ({"inner": {"ok": True}}, 'required field "inner.x_m" is missing'),
        ({"inner": {"x_m": float("nan")}}, 'field "inner.x_m" must be finite'),
        ({"ages_s": {"A": "old"}}, 'field "ages_s.A" must be a number'),
        ({"tags": "a"}, 'field "tags" must be a list'),
        ({"inner": [1]}, "inner must be a map"),
    ],
)
def test_bad_fields_are_payload_errors_naming_the_field(patch: dict[str, Any], message: str) -> None:
    wire = {"t": 1.0, "seq": 1, "mode": "hold", "inner": {"x_m": 0.0}, "ages_s": {}, "tags": []}
    with pytest.raises(PayloadError, match=message.replace("(", r"\(")):
        from_map(Outer, {**wire, **patch})


def test_non_finite_floats_go_out_as_null() -> None:
    obj = Outer(t=math.inf, seq=0, mode=HoistMode.HOLD, inner=Inner(math.nan), ages_s={}, tags=[])
    wire = to_map(obj)
    assert wire["t"] is None and wire["inner"]["x_m"] is None


def test_json_schema_describes_the_wire_map() -> None:
    schema = json_schema(Outer)
    props = schema["properties"]
    assert props["seq"] == {"type": "integer"}
    assert props["mode"] == {"type": "string", "enum": ["wob", "velocity", "hold"]}
    assert props["inner"]["properties"]["x_m"] == {"type": "number"}
    assert props["maybe"] == {"anyOf": [{"type": "number"}, {"type": "null"}]}
    assert set(schema["required"]) == {"t", "seq", "mode", "inner", "ages_s", "tags"}
    assert schema["additionalProperties"] is True and "extra" not in props


def _validate(schema: dict[str, Any], value: Any) -> None:
    """A minimal JSON Schema check of the subset json_schema emits (no third-party validator needed)."""
    if "anyOf" in schema:
        errors = []
        for sub in schema["anyOf"]:
            try:
                _validate(sub, value)
                return
            except AssertionError as e:
                errors.append(e)
        raise AssertionError(f"{value!r} matches none of {schema['anyOf']}")
    kind = schema.get("type")
    py = {"number": (int, float), "integer": int, "boolean": bool, "string": str, "null": type(None),
          "array": list, "object": dict}
    if kind:
        assert isinstance(value, py[kind]) and not (kind in ("number", "integer") and isinstance(value, bool)), (
            f"{value!r} is not {kind}")
    if kind == "object":
        for key in schema.get("required", []):
            assert key in value, f"missing {key}"
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                _validate(sub, value[key])
        extra = schema.get("additionalProperties")
        if isinstance(extra, dict):
            for key, v in value.items():
                if key not in schema.get("properties", {}):
                    _validate(extra, v)


def test_the_running_gateway_publishes_typed_state_and_config() -> None:
    """The real gateway's ``state/gateway`` and ``config/gateway`` parse as the typed classes and fit their schema."""
    rig = RigHarness()
    try:
        rig.step(25)
        tare_ok = rig.query(rig.keys.tare)
        rig.hoist(HoistMode.WOB, 5.0)
        rig.step(10)
        tare_refused = rig.query(rig.keys.tare)
        state = rig.latest_state()
        config = rig.query(rig.keys.config_gateway)
    finally:
        rig.close()
    accepted, refused = from_map(TareReply, tare_ok), from_map(TareReply, tare_refused)
    assert accepted.ok and accepted.previous_tare_kg is not None and accepted.reason is None, tare_ok
    assert not refused.ok and refused.reason in ("lowering", "hoist_moving"), tare_refused
    assert refused.error is not None and refused.error.startswith(f"{refused.reason}: "), tare_refused
    assert refused.tare_kg == accepted.tare_kg
    for reply in (tare_ok, tare_refused):
        _validate(json_schema(TareReply), reply)
    status = from_map(GatewayStatus, state)
    assert status.state == "ACTIVE" and status.watchdog.timeout_s > 0 and status.can.link_up
    _validate(json_schema(GatewayStatus), state)
    report = from_map(GatewayConfigReport, config)
    assert report.contract_version == "v0" and "timeouts" in report.extra
    _validate(json_schema(GatewayConfigReport), config)


def test_controller_status_round_trips_through_msgpack() -> None:
    wire = {name: 0.0 for name in ControllerStatus.__dataclass_fields__ if name != "extra"}
    wire.update(seq=4, phase="optimize", reason="", halts=0, adapting=True, predictive_active=False,
                reactive_active=False, apriori_active=False, rop_limit_active=False, rop_m_h=None, seeker="wob")
    status = ControllerStatus.from_payload(msgpack.packb(wire))
    assert status.extra == {"seeker": "wob"} and status.rop_m_h is None
    assert msgpack.unpackb(status.to_payload()) == wire
    _validate(json_schema(ControllerStatus), wire)
