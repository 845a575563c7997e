"""Typed payload classes <-> msgpack maps and JSON Schema, driven by dataclass annotations.

A published payload is a ``@dataclass`` whose fields carry the wire names and types: ``float``,
``int``, ``bool``, ``str``, ``X | None``, ``list[X]``, ``dict[str, X]``, ``Any`` or another such
dataclass. A field named ``extra`` (``dict[str, Any]``) takes the keys a reader does not know, so
an older reader accepts a newer publisher's map and republishes it unchanged.

- :func:`to_map` flattens ``extra`` into the map; :func:`from_map` checks every known field's type
  (untrusted input: raises :class:`~gateway.contract.errors.PayloadError`, never anything else);
- :func:`json_schema` gives the JSON Schema (draft 2020-12) of the map, used by recorders (MCAP
  channels) and documented in ``docs/``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from functools import cache
from typing import Any, TypeVar, Union

from gateway.contract.errors import PayloadError

T = TypeVar("T")

EXTRA = "extra"


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _fields(cls: type) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(cls) if f.name != EXTRA]


def _has_extra(cls: type) -> bool:
    return any(f.name == EXTRA for f in dataclasses.fields(cls))


def to_map(obj: Any) -> dict[str, Any]:
    """The wire map of a payload dataclass (nested dataclasses become maps, ``extra`` merged)."""
    out: dict[str, Any] = {}
    for f in _fields(type(obj)):
        out[f.name] = _to_wire(getattr(obj, f.name))
    if _has_extra(type(obj)):
        for key, value in getattr(obj, EXTRA).items():
            out.setdefault(key, value)
    return out


def _to_wire(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_map(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None  # readers reject non-finite floats; None means "undefined"
    if isinstance(value, list | tuple):
        return [_to_wire(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_wire(v) for k, v in value.items()}
    if isinstance(value, str):  # StrEnum members go out as plain strings
        return str(value)
    return value


def from_map(cls: type[T], obj: Any, where: str = "") -> T:
    """Build ``cls`` from an untrusted map, checking every known field; unknown keys go to ``extra``."""
    if not isinstance(obj, dict):
        raise PayloadError(f"{where or cls.__name__} must be a map, got {type(obj).__name__}")
    hints = _hints(cls)
    kwargs: dict[str, Any] = {}
    for f in _fields(cls):
        name = f"{where}.{f.name}" if where else f.name
        if f.name not in obj:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise PayloadError(f'required field "{name}" is missing')
            continue
        kwargs[f.name] = _check(hints[f.name], obj[f.name], name)
    if _has_extra(cls):
        known = {f.name for f in _fields(cls)}
        kwargs[EXTRA] = {k: v for k, v in obj.items() if k not in known}
    return cls(**kwargs)


def _check(tp: Any, value: Any, name: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        for arg in args:
            if arg is type(None) and value is None:
                return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _check(arg, value, name)
            except PayloadError as e:
                errors.append(str(e))
        raise PayloadError(errors[0] if errors else f'field "{name}" must not be null')
    if origin is list:
        if not isinstance(value, list):
            raise PayloadError(f'field "{name}" must be a list, got {type(value).__name__}')
        return [_check(args[0] if args else Any, v, f"{name}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise PayloadError(f'field "{name}" must be a map, got {type(value).__name__}')
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _check(vt, v, f"{name}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        return from_map(tp, value, name)
    if tp is bool:
        if not isinstance(value, bool):
            raise PayloadError(f'field "{name}" must be a boolean, got {type(value).__name__}')
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise PayloadError(f'field "{name}" must be an integer, got {type(value).__name__}')
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise PayloadError(f'field "{name}" must be a number, got {type(value).__name__}')
        if not math.isfinite(value):
            raise PayloadError(f'field "{name}" must be finite, got {value}')
        return float(value)
    if isinstance(tp, type) and issubclass(tp, str):
        if not isinstance(value, str):
            raise PayloadError(f'field "{name}" must be a string, got {type(value).__name__}')
        try:
            return tp(value)
        except ValueError:
            raise PayloadError(f'field "{name}" has unknown value {value!r}') from None
    raise PayloadError(f'field "{name}" has an unsupported declared type {tp!r}')  # pragma: no cover


def json_schema(cls: type, title: str | None = None) -> dict[str, Any]:
    """JSON Schema of the wire map of ``cls`` (field docs from ``#:`` are not needed by tools)."""
    schema = _object_schema(cls)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = title or cls.__name__
    if cls.__doc__:
        schema["description"] = cls.__doc__.strip().splitlines()[0]
    return schema


def _object_schema(cls: type) -> dict[str, Any]:
    hints = _hints(cls)
    props = {f.name: _type_schema(hints[f.name]) for f in _fields(cls)}
    required = [
        f.name for f in _fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    return {"type": "object", "properties": props, "required": required, "additionalProperties": _has_extra(cls)}


def _type_schema(tp: Any) -> dict[str, Any]:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return {}
    if origin in (Union, types.UnionType):
        return {"anyOf": [_type_schema(a) for a in args]}
    if tp is type(None):
        return {"type": "null"}
    if origin is list:
        return {"type": "array", "items": _type_schema(args[0]) if args else {}}
    if origin is dict:
        return {"type": "object", "additionalProperties": _type_schema(args[1]) if len(args) == 2 else {}}
    if dataclasses.is_dataclass(tp):
        return _object_schema(tp)  # type: ignore[arg-type]
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if isinstance(tp, type) and issubclass(tp, str):
        members = [str(m) for m in tp] if issubclass(tp, enum.Enum) else None
        return {"type": "string", "enum": members} if members else {"type": "string"}
    return {}
