"""Decoded views of a recording: telemetry maps per key suffix, flattened controller state, as-of merge.

Shared by :mod:`~gateway.telemetry.export` and :mod:`~gateway.telemetry.plot`. Payloads are
parsed with :func:`gateway.contract.payloads.telemetry`; a record that is not contract msgpack with a
finite ``t`` is skipped and counted, never fatal.

The controller's state map is still being defined; these names are accepted (first match wins)
and anything else scalar is kept under its own name:

============  ==========================================
column        state fields accepted
============  ==========================================
phase         ``phase``, ``state``
wob0_kg       ``wob0_kg``, ``wob0``
rpm0          ``rpm0``, ``rpm0_rpm``
rop_m_h       ``rop_m_h``, ``rop``
mse_mpa       ``mse_mpa``, ``mse``
objective     ``objective``, ``j``
grad_<name>   each entry of the ``gradients`` (or ``gradient``) map
============  ==========================================
"""

from __future__ import annotations

import bisect
import logging
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from gateway.contract.errors import ConfigError, PayloadError
from gateway.contract.keys import parse_key
from gateway.contract.payloads import get_number, telemetry
from gateway.telemetry.reader import open_reader
from gateway.telemetry.recording import Record, RecordKind

logger = logging.getLogger(__name__)

MEAS = "meas"
STATE_CONTROLLER = "state/controller"
STATE_GATEWAY = "state/gateway"

#: Controller columns and the state fields accepted for each, first match wins.
CONTROLLER_ALIASES: dict[str, tuple[str, ...]] = {
    "phase": ("phase", "state"),
    "wob0_kg": ("wob0_kg", "wob0"),
    "rpm0": ("rpm0", "rpm0_rpm"),
    "rop_m_h": ("rop_m_h", "rop"),
    "mse_mpa": ("mse_mpa", "mse"),
    "objective": ("objective", "j"),
}
_GRADIENT_FIELDS = ("gradients", "gradient")


@dataclass(slots=True)
class TelemetrySample:
    """One decoded telemetry record."""

    suffix: str  # key after ``rig/<id>/``
    t: float  # rig time, s
    obj: dict[str, Any]
    record: Record


@dataclass(slots=True)
class DecodeCounts:
    """What :func:`iter_telemetry` skipped."""

    decoded: int = 0
    bad_payloads: int = 0
    foreign_keys: int = 0
    events: int = 0  # liveliness / miss / end records


def iter_telemetry(path: str | os.PathLike[str], counts: DecodeCounts | None = None) -> Iterator[TelemetrySample]:
    """Yield every PUT record of ``path`` whose payload is a telemetry map with a finite ``t``."""
    counts = counts if counts is not None else DecodeCounts()
    reader = open_reader(path)
    rig_id = None
    for record in reader:
        if rig_id is None and reader.report.header is not None:
            rig_id = reader.report.header.rig_id
        if record.kind is not RecordKind.PUT:
            counts.events += 1
            continue
        try:
            rec_rig, suffix = parse_key(record.key)
        except ConfigError:
            counts.foreign_keys += 1
            continue
        if rig_id and rec_rig != rig_id:
            counts.foreign_keys += 1
            continue
        try:
            obj = telemetry(record.payload)
            t = get_number(obj, "t")
        except PayloadError as e:
            counts.bad_payloads += 1
            logger.debug("%s at %.3f: skipped: %s", record.key, record.recv_wall_s, e)
            continue
        counts.decoded += 1
        yield TelemetrySample(suffix, t, obj, record)
    if reader.report.dropped_bytes:
        logger.warning("%s: %s tail, %d bytes after %d records not read", path, reader.report.status.value,
                       reader.report.dropped_bytes, reader.report.records)


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def flatten_controller(obj: Mapping[str, Any]) -> dict[str, Any]:
    """Controller state map -> flat columns (see the module docstring); nested maps other than
    the gradients are flattened as ``<field>_<key>``, lists are dropped."""
    out: dict[str, Any] = {}
    used: set[str] = {"seq"}
    for column, aliases in CONTROLLER_ALIASES.items():
        for name in aliases:
            if name in obj and _scalar(obj[name]):
                out[column] = obj[name]
                used.add(name)
                break
        used.update(a for a in aliases if a in obj and a not in out)
    for name in _GRADIENT_FIELDS:
        grads = obj.get(name)
        if isinstance(grads, dict):
            used.add(name)
            for k, v in grads.items():
                if _scalar(v):
                    out[f"grad_{k}"] = v
    for name, value in obj.items():
        if name in used or name in out:
            continue
        if _scalar(value):
            out[name] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                if _scalar(v):
                    out[f"{name}_{k}"] = v
    return out


@dataclass(slots=True)
class AsOfTrack:
    """Rows keyed by rig time; :meth:`at` returns the latest row with ``t <= t_query``."""

    times: list[float] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    columns: dict[str, None] = field(default_factory=dict)  # insertion-ordered set

    def add(self, t: float, row: dict[str, Any]) -> None:
        for name in row:
            self.columns.setdefault(name)
        if self.times and t < self.times[-1]:
            # Out of order (reordered delivery or a restarted publisher): keep the list sorted.
            i = bisect.bisect_right(self.times, t)
            self.times.insert(i, t)
            self.rows.insert(i, row)
            return
        self.times.append(t)
        self.rows.append(row)

    def at(self, t: float) -> dict[str, Any] | None:
        i = bisect.bisect_right(self.times, t)
        return self.rows[i - 1] if i else None

    def __len__(self) -> int:
        return len(self.times)
