"""Export a recording to Parquet (pyarrow, the ``parquet`` extra): typed columns, units in the schema.

The same rows as the CSV export (:func:`~gateway.telemetry.export.export_table`: one per ``meas``,
the controller state as-of joined on rig time), but typed (float64, int64, bool, string; empty
cells are nulls, never ``""``) and unrounded. Every field with a unit has field metadata
``unit`` (``kg``, ``m``, ``m/s``, ``N.m``, ``rpm``, ...); the schema metadata ``rigbus`` holds
JSON ``{"source", "rig_id", "join", "units": {column: unit}}``. pandas, polars and DuckDB read it
as is, e.g. ``duckdb.sql("select avg(wob_kg) from 'run.parquet' where phase = 'es'")``.
"""

from __future__ import annotations

import json
import logging
import os
from typing import Any

from gateway.contract.errors import ConfigError
from gateway.telemetry.export import export_table
from gateway.telemetry.reader import scan_recording
from gateway.telemetry.units import unit_of

logger = logging.getLogger(__name__)

JOIN_NOTE = "one row per meas; controller columns = latest state/controller with t <= row t (as-of on rig time)"


def _arrow() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError("Parquet export needs pyarrow: install rigbus[parquet]") from None
    return pa, pq


def _column_type(pa: Any, values: list[Any]) -> Any:
    kinds = {type(v) for v in values if v is not None}
    if not kinds:
        return pa.float64()  # never known: an all-null numeric column
    if kinds == {bool}:
        return pa.bool_()
    if kinds <= {int}:
        return pa.int64()
    if kinds <= {int, float}:
        return pa.float64()
    return pa.string()


def _coerce(values: list[Any], kind: Any, pa: Any) -> list[Any]:
    if kind == pa.string():
        return [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in values]
    if kind == pa.float64():
        return [None if v is None else float(v) for v in values]
    return values


def export_parquet(path: str | os.PathLike[str], out_path: str | os.PathLike[str]) -> int:
    """Write ``path``'s rows to the Parquet file ``out_path``; return the number of rows."""
    pa, pq = _arrow()
    table = export_table(path)
    columns: list[list[Any]] = [[] for _ in table.columns]
    for row in table.rows:
        for col, value in zip(columns, row, strict=True):
            col.append(value)
    fields, arrays, units = [], [], {}
    for name, values in zip(table.columns, columns, strict=True):
        kind = _column_type(pa, values)
        unit = unit_of(name)
        meta = {"unit": unit} if unit else None
        if unit:
            units[name] = unit
        fields.append(pa.field(name, kind, nullable=True, metadata=meta))
        arrays.append(pa.array(_coerce(values, kind, pa), type=kind))
    header = scan_recording(path).header
    meta = {"rigbus": json.dumps({"source": os.path.basename(os.fspath(path)),
                                  "rig_id": header.rig_id if header else None, "join": JOIN_NOTE,
                                  "units": units})}
    schema = pa.schema(fields, metadata=meta)
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), out_path, compression="zstd")
    rows = len(columns[0]) if columns else 0
    logger.info("exported %d rows (%d controller states) to %s", rows, table.controller_states, out_path)
    return rows
