"""JSON Schemas (draft 2020-12) of the rig's keys, from the typed payload classes of the contract (pure).

MCAP recordings (:mod:`~gateway.telemetry.mcap_codec`) carry one schema per channel so that
Foxglove, PlotJuggler and the ``mcap`` CLI know every field's type without a plugin. A key's
schema is :func:`gateway.contract.typed.json_schema` of the class that defines its payload
(:mod:`gateway.contract.payloads`, :mod:`gateway.contract.reports`); keys without a typed class
get an open object schema with ``t`` and ``seq``.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from gateway.contract import payloads, reports
from gateway.contract.typed import json_schema

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

#: Key suffix (after ``rig/<id>/``) -> name of its payload class in the contract modules.
PAYLOAD_CLASSES: dict[str, str] = {
    "meas": "Measurement",
    "state/gateway": "GatewayStatus",
    "state/controller": "ControllerStatus",
    "config/gateway": "GatewayConfigReport",
    "cmd/hoist": "HoistCommand",
    "cmd/topdrive": "TopdriveCommand",
    "cmd/estop": "EstopCommand",
    "cmd/reset": "ResetCommand",
    "cmd/program": "ProgramCommand",
}

#: Fields every rigbus telemetry map carries (contract: docs/gateway.md).
_COMMON = {"t": {"type": "number", "description": "rig time, s"},
           "seq": {"type": "integer", "minimum": 0, "description": "per-publisher counter"}}


def payload_class(suffix: str) -> type | None:
    """The typed payload class of a key suffix, if the contract defines one."""
    name = PAYLOAD_CLASSES.get(suffix)
    if name is None:
        return None
    for module in (payloads, reports):
        cls = getattr(module, name, None)
        if isinstance(cls, type) and dataclasses.is_dataclass(cls):
            return cls
    return None


def schema_for(suffix: str) -> tuple[str, dict[str, Any]]:
    """(schema name, JSON Schema) of the payload on ``rig/<id>/<suffix>``."""
    cls = payload_class(suffix)
    if cls is not None:
        schema = dict(json_schema(cls))
        # Publishers may add fields (meas extras) and an old recording must stay valid against a
        # newer schema: never forbid unknown fields in a recording.
        schema["additionalProperties"] = True
        return f"rigbus.{cls.__name__}", schema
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
