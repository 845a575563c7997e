"""JSON Schemas (draft 2020-12) of the rig's keys, generated from the typed payload classes (pure).

MCAP recordings (:mod:`~gateway.telemetry.mcap_file`) carry one schema per channel so that
Foxglove, PlotJuggler and the ``mcap`` CLI know every field's type without a plugin. A schema is
generated from the dataclass of :mod:`gateway.contract.payloads` that defines a key's payload
(field types from its annotations; ``X | None`` becomes ``[X, "null"]``, a ``StrEnum`` a string
with its values); keys without a typed class yet get an open object schema titled with the key.
``additionalProperties`` stays true: publishers may add fields (``meas`` extras) and an old
recording must stay valid against a newer schema.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import types
import typing
from typing import Any

from gateway.contract import payloads

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

#: Key suffix (after ``rig/<id>/``) -> name of the payload class in :mod:`gateway.contract.payloads`,
#: first one that exists wins (the state classes are being added by the contract owner).
PAYLOAD_CLASSES: dict[str, tuple[str, ...]] = {
    "meas": ("Measurement",),
    "state/gateway": ("GatewayStatus", "GatewayStateReport", "StateGateway"),
    "state/controller": ("ControllerStatus", "ControllerState", "StateController"),
    "config/gateway": ("GatewayConfigReport", "ConfigGateway"),
    "cmd/hoist": ("HoistCommand",),
    "cmd/topdrive": ("TopdriveCommand",),
    "cmd/estop": ("EstopCommand",),
    "cmd/reset": ("ResetCommand",),
    "cmd/program": ("ProgramCommand",),
}

#: Fields every rigbus telemetry map carries (contract: docs/gateway.md).
_COMMON = {"t": {"type": "number", "description": "rig time, s"},
           "seq": {"type": "integer", "minimum": 0, "description": "per-publisher counter"}}


def _type_schema(tp: Any) -> dict[str, Any]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        parts = [_type_schema(a) for a in args if a is not type(None)]
        nullable = any(a is type(None) for a in args)
        if len(parts) == 1 and "type" in parts[0] and nullable:
            t = parts[0]["type"]
            return {**parts[0], "type": [*(t if isinstance(t, list) else [t]), "null"]}
        return {"anyOf": parts + ([{"type": "null"}] if nullable else [])}
    if origin in (list, tuple, typing.Sequence):
        args = typing.get_args(tp)
        return {"type": "array", **({"items": _type_schema(args[0])} if args else {})}
    if origin in (dict, typing.Mapping):
        return {"type": "object"}
    if isinstance(tp, type):
        if issubclass(tp, enum.Enum):
            values = [m.value for m in tp]
            kind = "string" if all(isinstance(v, str) for v in values) else "integer"
            return {"type": kind, "enum": values}
        if issubclass(tp, bool):
            return {"type": "boolean"}
        if issubclass(tp, int):
            return {"type": "integer"}
        if issubclass(tp, float):
            return {"type": "number"}
        if issubclass(tp, str):
            return {"type": "string"}
        if dataclasses.is_dataclass(tp):
            return dataclass_schema(tp, top=False)
    return {}


def dataclass_schema(cls: type, top: bool = True, title: str | None = None) -> dict[str, Any]:
    """JSON Schema of a payload dataclass; a field named ``extra`` (a dict) means "more fields"."""
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    required: list[str] = []
    for f in dataclasses.fields(cls):
        if f.name == "extra":
            continue  # flattened into the map by to_payload: additionalProperties covers it
        props[f.name] = _type_schema(hints.get(f.name, Any))
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    schema: dict[str, Any] = {"type": "object", "title": title or cls.__name__, "properties": props,
                              "additionalProperties": True}
    if required:
        schema["required"] = required
    if top:
        schema = {"$schema": SCHEMA_DIALECT, **schema}
    doc = (cls.__doc__ or "").strip().splitlines()
    if doc:
        schema["description"] = doc[0]
    return schema


def payload_class(suffix: str) -> type | None:
    """The typed payload class of a key suffix, if the contract defines one."""
    for name in PAYLOAD_CLASSES.get(suffix, ()):
        cls = getattr(payloads, name, None)
        if isinstance(cls, type) and dataclasses.is_dataclass(cls):
            return cls
    return None


def schema_for(suffix: str) -> tuple[str, dict[str, Any]]:
    """(schema name, JSON Schema) of the payload on ``rig/<id>/<suffix>``."""
    cls = payload_class(suffix)
    if cls is not None:
        return f"rigbus.{cls.__name__}", dataclass_schema(cls)
    name = "rigbus." + "".join(part.capitalize() for part in suffix.replace("_", "/").split("/"))
    schema: dict[str, Any] = {"$schema": SCHEMA_DIALECT, "type": "object", "title": suffix,
                              "additionalProperties": True}
    if not suffix.startswith("alive/"):
        schema["properties"] = dict(_COMMON)
    return name, schema


#: Schemas of the recorder's own event channels (not rig payloads).
EVENT_SCHEMAS: dict[str, dict[str, Any]] = {
    "rigbus.Liveliness": {"$schema": SCHEMA_DIALECT, "type": "object", "title": "liveliness token event",
                          "properties": {"alive": {"type": "boolean"}}, "required": ["alive"]},
    "rigbus.Miss": {"$schema": SCHEMA_DIALECT, "type": "object", "title": "zenoh-ext sample miss",
                    "properties": {"nb": {"type": "integer"}, "source": {"type": "string"}},
                    "required": ["nb"]},
    "rigbus.RawPayload": {"$schema": SCHEMA_DIALECT, "type": "object",
                          "title": "a sample whose payload is not a JSON-able msgpack map",
                          "properties": {"key": {"type": "string"}, "payload_b64": {"type": "string"},
                                         "encoding": {"type": ["string", "null"]}},
                          "required": ["key", "payload_b64"]},
    "rigbus.Delete": {"$schema": SCHEMA_DIALECT, "type": "object", "title": "a Zenoh delete sample",
                      "properties": {"key": {"type": "string"}}, "required": ["key"]},
}


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()
