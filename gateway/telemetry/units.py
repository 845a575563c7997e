"""Units of exported columns, CSV rounding, and WITS mnemonics, item numbers and units (pure).

rigbus field names carry their unit (``wob_kg``, ``block_pos_m``, ``hoist_vel_m_s``);
:func:`unit_of` reads it back for Parquet schema metadata, :func:`round_for` rounds a value to
the resolution that matters for its unit (a CSV must not print ``-0.7970000000000006``).

WITS (Wellsite Information Transfer Specification) record 01, "General Time-Based", in metric
WITS units: :data:`WITS_ITEMS` maps a rigbus column to its item (``RRII``: record 01, item II),
mnemonic, WITS unit and the factor from the rigbus unit. Loads are in kilo-decanewtons (KDN,
1 kdaN = 10 kN = 1019.7 kgf), torque in kN·m (KNM). Depths are the controller's, relative to the
first tag point (the rock surface on the lab rig); the block position keeps rigbus's sign
(metres below the upper travel limit, increasing downward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

G_M_S2 = 9.80665
#: kg (mass on the hook) -> kdaN (force): kg * g / 10 000.
KG_TO_KDN = G_M_S2 / 10_000.0

#: Unit of a column by name suffix, longest suffix first.
_SUFFIX_UNITS = (
    ("_m_s", "m/s"), ("_m_h", "m/h"), ("_kg", "kg"), ("_nm", "N.m"), ("_lpm", "l/min"), ("_mpa", "MPa"),
    ("_bar", "bar"), ("_hz", "Hz"), ("_s", "s"), ("_m", "m"),
)
_NAMED_UNITS = {"t": "s", "ctl_t": "s", "rpm": "rpm", "rpm0": "rpm", "rpm_sp": "rpm", "rpm_cmd": "rpm",
                "rpm_setpoint": "rpm", "speed": "1", "seq": "1"}
#: Decimal places kept in a CSV, by unit: resolution well below the rig's sensors.
_DECIMALS = {"s": 4, "kg": 3, "m": 5, "m/s": 6, "m/h": 4, "N.m": 4, "rpm": 2, "l/min": 3, "MPa": 4, "bar": 4,
             "Hz": 3, "1": 6}
#: Significant digits for columns without a known unit (gradients, objectives).
SIGNIFICANT = 7


def unit_of(column: str) -> str | None:
    """The unit in a rigbus column name (``wob_kg`` -> ``kg``), or None."""
    name = column.removeprefix("ctl_")
    if column in _NAMED_UNITS or name in _NAMED_UNITS:
        return _NAMED_UNITS.get(column, _NAMED_UNITS.get(name))
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return None


def round_for(column: str, value: Any) -> Any:
    """``value`` rounded for a CSV cell of ``column`` (non-floats unchanged)."""
    if not isinstance(value, float) or not math.isfinite(value):
        return value
    digits = _DECIMALS.get(unit_of(column) or "")
    if digits is None:
        if value == 0.0:
            return 0.0
        digits = max(0, SIGNIFICANT - 1 - math.floor(math.log10(abs(value))))
    rounded = round(value, digits)
    return 0.0 if rounded == 0.0 else rounded  # no "-0.0"


@dataclass(frozen=True, slots=True)
class WitsItem:
    """One WITS record-01 item fed from a rigbus column."""

    item: str  # "RRII", e.g. "0116"
    mnemonic: str
    unit: str  # WITS metric unit
    factor: float  # WITS value = rigbus value * factor
    decimals: int


#: rigbus column -> WITS record 01 item (metric units).
WITS_ITEMS: dict[str, WitsItem] = {
    "bit_depth_m": WitsItem("0108", "DBTM", "M", 1.0, 4),
    "hole_depth_m": WitsItem("0110", "DMEA", "M", 1.0, 4),
    "block_pos_m": WitsItem("0112", "BPOS", "M", 1.0, 4),
    "rop_m_h": WitsItem("0113", "ROPA", "M/HR", 1.0, 4),
    "hookload_kg": WitsItem("0114", "HKLA", "KDN", KG_TO_KDN, 5),
    "wob_kg": WitsItem("0116", "WOBA", "KDN", KG_TO_KDN, 5),
    "torque_nm": WitsItem("0118", "TQA", "KNM", 1e-3, 6),
    "rpm": WitsItem("0120", "RPMA", "RPM", 1.0, 1),
    "pressure_bar": WitsItem("0121", "SPPA", "KPA", 100.0, 1),
    "flow_lpm": WitsItem("0130", "MFIA", "L/M", 1.0, 2),
}
#: Items of the WITS-0 feed (``telemetry wits``), in record order.
WITS_FEED = ("bit_depth_m", "hole_depth_m", "block_pos_m", "rop_m_h", "hookload_kg", "wob_kg", "torque_nm", "rpm")


def to_wits(column: str, value: Any) -> Any:
    """``value`` of a rigbus column in its WITS unit (rounded), or unchanged if it has no item."""
    item = WITS_ITEMS.get(column)
    if item is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    converted = round(float(value) * item.factor, item.decimals)
    return 0.0 if converted == 0.0 else converted


def wits_header(column: str) -> str:
    """CSV header of a column in a ``--wits`` export: ``WOBA [KDN]``; others unchanged."""
    item = WITS_ITEMS.get(column)
    return f"{item.mnemonic} [{item.unit}]" if item else column
