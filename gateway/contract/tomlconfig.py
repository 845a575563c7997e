"""Strict TOML -> dataclass loading: the one loader of the gateway's and the controller's configs.

A config file's tables mirror dataclasses (``[limits]`` -> ``Limits``...). :class:`TomlSchema`
reads the file and builds each table's dataclass, checking every value against its field's
annotation. Unknown tables or keys, wrong types and impossible values raise
:class:`~gateway.contract.errors.ConfigError` naming the key (``limits.max_wob_kg must be > 0, got
-1.0``), so a typo never silently falls back to a default.

Numbers are finite and > 0 unless :class:`NumberRule` lets a field be zero (``zero_ok``) or any
sign (``signed_ok``). Annotations understood: ``float``, ``int`` (> 0), ``bool``, ``str``,
``list[str]``, ``dict[str, float]``, each also ``| None``; others need a converter (e.g. an enum).
Part of the contract so the controller (which may import only ``gateway.contract``) uses it too.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from gateway.contract.errors import ConfigError

#: ``converter(qualified_key, toml_value) -> field value`` for annotations the loader does not know.
Converter = Callable[[str, Any], Any]


@dataclass(frozen=True)
class NumberRule:
    """Which numeric fields may be zero or of any sign; all others must be finite and > 0."""

    zero_ok: frozenset[str] = frozenset()
    signed_ok: frozenset[str] = frozenset()

    @classmethod
    def of(cls, zero_ok: Iterable[str] = (), signed_ok: Iterable[str] = ()) -> NumberRule:
        return cls(frozenset(zero_ok), frozenset(signed_ok))

    def check(self, name: str, value: Any) -> float:
        """``value`` as a float if it is a finite number allowed for key ``name`` (``table.key``)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number, got {value!r}")
        key = name.rsplit(".", 1)[-1]
        if key in self.signed_ok:
            return float(value)
        if key in self.zero_ok:
            if value < 0:
                raise ConfigError(f"{name} must be >= 0, got {value}")
        elif value <= 0:
            raise ConfigError(f"{name} must be > 0, got {value}")
        return float(value)


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse TOML file ``path``; :class:`ConfigError` naming ``what`` if it is unreadable or malformed."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"cannot read {what} {path}: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{what} {path} is not valid TOML: {e}") from e


def _annotation(type_: Any) -> str:
    """A field's annotation as source text (``float``), postponed (a string) or not (a class)."""
    return type_ if isinstance(type_, str) else getattr(type_, "__name__", str(type_))


class TomlSchema:
    """The tables of one config file: ``sections`` (table -> dataclass) plus plain top-level keys."""

    def __init__(self, what: str, sections: Mapping[str, type], numbers: NumberRule = NumberRule(),
                 top_level: Iterable[str] = ("rig_id",), converters: Mapping[str, Converter] | None = None) -> None:
        self.what = what
        self.sections = dict(sections)
        self.numbers = numbers
        self.top_level = tuple(top_level)
        self.converters = dict(converters or {})

    def load(self, path: str | Path) -> dict[str, Any]:
        """Read ``path`` and return the keyword arguments of the config class (see :meth:`from_dict`)."""
        return self.from_dict(read_toml(path, self.what))

    def from_dict(self, data: Mapping[str, Any]) -> dict[str, Any]:
        """Top-level keys verbatim and one built dataclass per table present in ``data``."""
        unknown = sorted(set(data) - set(self.sections) - set(self.top_level))
        if unknown:
            raise ConfigError(f"unknown top-level key(s): {', '.join(unknown)} "
                              f"(known: {', '.join([*self.top_level, *self.sections])})")
        kwargs: dict[str, Any] = {k: data[k] for k in self.top_level if k in data}
        kwargs.update({n: self.section(n, cls, data[n]) for n, cls in self.sections.items() if n in data})
        return kwargs

    def section(self, name: str, cls: type, table: Any) -> Any:
        """``cls(**table)`` with every key known and every value checked against its annotation."""
        if not isinstance(table, dict):
            raise ConfigError(f"[{name}] must be a table, got {type(table).__name__}")
        annotations = {f.name: _annotation(f.type) for f in fields(cls)}
        unknown = sorted(set(table) - set(annotations))
        if unknown:
            raise ConfigError(f"unknown key(s) in [{name}]: {', '.join(unknown)} "
                              f"(known: {', '.join(sorted(annotations))})")
        return cls(**{k: self.convert(f"{name}.{k}", annotations[k], v) for k, v in table.items()})

    def convert(self, name: str, annotation: str, value: Any) -> Any:
        """One TOML value checked against a field annotation (a string: annotations are postponed)."""
        if annotation in self.converters:
            return self.converters[annotation](name, value)
        base = annotation.removesuffix(" | None")
        if base == "float":
            return self.numbers.check(name, value)
        if base == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{name} must be true or false, got {value!r}")
            return value
        if base == "int":
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
            return value
        if base == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{name} must be a string, got {value!r}")
            return value
        if base == "list[str]":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{name} must be a list of strings, got {value!r}")
            return list(value)
        if base == "dict[str, float]":
            if not isinstance(value, dict):
                raise ConfigError(f"{name} must be a table, got {type(value).__name__}")
            return {k: NumberRule(signed_ok=frozenset([k])).check(f"{name}.{k}", v) for k, v in value.items()}
        raise ConfigError(f"{name}: unsupported field type {annotation}")  # a bug in the config class
