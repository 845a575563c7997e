"""Export a recording's ``meas`` rows, merged with the latest controller state by rig time (CSV here,
Parquet in :mod:`~gateway.telemetry.export_parquet`).

One row per ``meas`` record, in recording order: the measurement's fields (``t``, ``seq``,
``wob_kg``, ...; scalar extras after the standard ones), then the controller columns of
:mod:`~gateway.telemetry.tables` (``phase``, ``wob0_kg``, ``rpm0``, ``rop_m_h``, ``mse_mpa``,
``objective``, ``grad_*``, other scalar fields prefixed ``ctl_``) taken from the latest
``state/controller`` whose ``t`` is <= the row's ``t`` (as-of join on rig time, not on arrival).
``ctl_t`` is that state's own ``t``. Empty cells mean "not known at that time".

CSV floats are rounded to their unit's resolution (:func:`~gateway.telemetry.units.round_for`).
``wits=True`` converts the columns that have a WITS record-01 item to WITS metric units and
heads them ``MNEMONIC [UNIT]`` (:data:`~gateway.telemetry.units.WITS_ITEMS`); the controller's
``depth_m`` / ``max_depth_m`` become bit depth ``DBTM`` / hole depth ``DMEA``.
"""

from __future__ import annotations

import csv
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from gateway.telemetry.tables import (
    CONTROLLER_ALIASES,
    MEAS,
    STATE_CONTROLLER,
    AsOfTrack,
    DecodeCounts,
    flatten_controller,
    iter_telemetry,
)
from gateway.telemetry.units import WITS_ITEMS, round_for, to_wits, wits_header

logger = logging.getLogger(__name__)

#: Standard measurement columns, in CSV order (fields of :class:`gateway.contract.payloads.Measurement`).
MEAS_COLUMNS = (
    "t", "seq", "wob_kg", "wob_filt_kg", "hookload_kg", "tare_kg", "block_pos_m", "hoist_vel_m_s", "rpm",
    "torque_nm", "flow_lpm", "on_bottom", "state", "estop", "stall", "upper_limit", "lower_limit",
    "target_depth", "hoist_fault", "topdrive_fault", "speed",
)
#: Controller columns that stand for a WITS item when the meas has no such field itself.
WITS_ALIASES = {"ctl_depth_m": "bit_depth_m", "ctl_max_depth_m": "hole_depth_m"}
_CONTROLLER_FIXED = tuple(CONTROLLER_ALIASES)


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return int(value)
    return value


def load_controller(path: str | os.PathLike[str], counts: DecodeCounts | None = None) -> tuple[AsOfTrack, list[str]]:
    """Controller states of a recording as an as-of track, and the scalar meas extras seen."""
    track = AsOfTrack()
    extras: dict[str, None] = {}
    for sample in iter_telemetry(path, counts):
        if sample.suffix == STATE_CONTROLLER:
            track.add(sample.t, flatten_controller(sample.obj))
        elif sample.suffix == MEAS:
            for name, value in sample.obj.items():
                if name not in extras and name not in MEAS_COLUMNS and (
                        value is None or isinstance(value, (bool, int, float, str))):
                    extras.setdefault(name)
    return track, list(extras)


def controller_columns(track: AsOfTrack) -> list[str]:
    """Controller columns: the state's ``t``, the fixed ones, ``grad_*``, then the rest (sorted)."""
    seen = list(track.columns)
    grads = sorted(c for c in seen if c.startswith("grad_"))
    others = sorted(c for c in seen if c not in _CONTROLLER_FIXED and c != "t" and not c.startswith("grad_"))
    return ["t", *_CONTROLLER_FIXED, *grads, *others]


@dataclass
class ExportTable:
    """Column names (rigbus names) and a one-pass iterator of rows (controller state joined)."""

    columns: list[str]
    rows: Iterator[list[Any]]
    controller_states: int
    counts: DecodeCounts


def export_table(path: str | os.PathLike[str]) -> ExportTable:
    """The export rows of ``path``: two passes, the first collects the controller states (sorted by
    rig time) and the meas fields present, the second (the iterator) streams the rows."""
    counts = DecodeCounts()
    track, meas_extras = load_controller(path, counts)
    ctl_cols = controller_columns(track)
    ctl_names = [c if c in _CONTROLLER_FIXED or c.startswith("grad_") else f"ctl_{c}" for c in ctl_cols]
    columns = [*MEAS_COLUMNS, *meas_extras]

    def rows() -> Iterator[list[Any]]:
        for sample in iter_telemetry(path):
            if sample.suffix != MEAS:
                continue
            obj = sample.obj
            out = [obj.get(c) for c in columns]
            ctl = track.at(sample.t)
            out.extend([None] * len(ctl_cols) if ctl is None else [ctl.get(c) for c in ctl_cols])
            yield out

    return ExportTable([*columns, *ctl_names], rows(), len(track), counts)


def export_csv(path: str | os.PathLike[str], csv_path: str | os.PathLike[str], wits: bool = False) -> int:
    """Write ``path``'s measurements, merged with the controller state, to ``csv_path``; return rows."""
    table = export_table(path)
    names = table.columns
    if wits:
        present = set(names)
        names = [WITS_ALIASES[n] if n in WITS_ALIASES and WITS_ALIASES[n] not in present else n for n in names]
    headers = [wits_header(n) for n in names] if wits else names
    rows = 0
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(headers)
        for row in table.rows:
            # A WITS column is converted and rounded to its WITS unit; the rest to its rigbus unit.
            writer.writerow([_cell(to_wits(n, v) if wits and n in WITS_ITEMS else round_for(n, v))
                             for n, v in zip(names, row, strict=True)])
            rows += 1
    logger.info("exported %d rows (%d controller states, %d bad payloads skipped) to %s", rows,
                table.controller_states, table.counts.bad_payloads, csv_path)
    return rows
