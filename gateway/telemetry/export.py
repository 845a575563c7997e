"""Export a recording's ``meas`` rows to CSV, merged with the latest controller state by rig time.

One row per ``meas`` record, in recording order: the measurement's fields (``t``, ``seq``,
``wob_kg``, ...; scalar extras after the standard ones), then the controller columns of
:mod:`~gateway.telemetry.tables` (``phase``, ``wob0_kg``, ``rpm0``, ``rop_m_h``, ``mse_mpa``,
``objective``, ``grad_*``, other scalar fields prefixed ``ctl_``) taken from the latest
``state/controller`` whose ``t`` is <= the row's ``t`` (as-of join on rig time, not on arrival).
``ctl_t`` is that state's own ``t``. Empty cells mean "not known at that time".

``wits=True`` replaces column names that have a WITS (Wellsite Information Transfer
Specification, record 1) mnemonic by the mnemonic; the values keep rigbus units (see
:data:`WITS_MNEMONICS`).
"""

from __future__ import annotations

import csv
import logging
import os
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

logger = logging.getLogger(__name__)

#: Standard measurement columns, in CSV order (fields of :class:`gateway.contract.payloads.Measurement`).
MEAS_COLUMNS = (
    "t", "seq", "wob_kg", "wob_filt_kg", "hookload_kg", "tare_kg", "block_pos_m", "hoist_vel_m_s", "rpm",
    "torque_nm", "flow_lpm", "on_bottom", "state", "estop", "stall", "upper_limit", "lower_limit",
    "target_depth", "hoist_fault", "topdrive_fault", "speed",
)
#: rigbus column -> WITS record-1 mnemonic, with the unit the column keeps.
WITS_MNEMONICS: dict[str, tuple[str, str]] = {
    "block_pos_m": ("BPOS", "m"),
    "hookload_kg": ("HKLA", "kg"),
    "wob_kg": ("WOBA", "kg"),
    "torque_nm": ("TQA", "N.m"),
    "rpm": ("RPMA", "rpm"),
    "rop_m_h": ("ROPA", "m/h"),
    "flow_lpm": ("MFIA", "l/min"),
    "bit_depth_m": ("DBTM", "m"),
    "hole_depth_m": ("DMEA", "m"),
}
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


def export_csv(path: str | os.PathLike[str], csv_path: str | os.PathLike[str], wits: bool = False) -> int:
    """Write ``path``'s measurements, merged with the controller state, to ``csv_path``; return rows.

    Two passes over the recording: the first collects controller states (sorted by rig time)
    and the meas fields present, the second streams the rows.
    """
    counts = DecodeCounts()
    track, meas_extras = load_controller(path, counts)
    ctl_cols = controller_columns(track)
    ctl_names = [c if c in _CONTROLLER_FIXED or c.startswith("grad_") else f"ctl_{c}" for c in ctl_cols]
    columns = [*MEAS_COLUMNS, *meas_extras]
    names = [*columns, *ctl_names]
    if wits:
        names = [WITS_MNEMONICS[n][0] if n in WITS_MNEMONICS else n for n in names]
    rows = 0
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        for sample in iter_telemetry(path):
            if sample.suffix != MEAS:
                continue
            obj = sample.obj
            out = [_cell(obj.get(c)) for c in columns]
            ctl = track.at(sample.t)
            if ctl is None:
                out.extend("" for _ in ctl_cols)
            else:
                out.extend(_cell(ctl.get(c)) for c in ctl_cols)
            writer.writerow(out)
            rows += 1
    logger.info("exported %d rows (%d controller states, %d bad payloads skipped) to %s", rows, len(track),
                counts.bad_payloads, csv_path)
    return rows
