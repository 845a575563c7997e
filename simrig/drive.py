"""Drive state resolution of the simulated rig; the states and fault bits are the contract's
(:mod:`gateway.contract.states`, the VAL_ tables of rig.dbc).

Latched faults put a drive in FAULT until a reset; the others are live indicators.
"""

from __future__ import annotations

from gateway.contract.states import (
    HOIST_LATCHED,
    TOPDRIVE_LATCHED,
    DriveState,
    HoistFault,
    PumpState,
    TopdriveFault,
)

__all__ = [
    "HOIST_FAULT_BY_VALUE", "HOIST_LATCHED", "TOPDRIVE_FAULT_BY_VALUE", "TOPDRIVE_LATCHED", "DriveState",
    "HoistFault", "PumpState", "TopdriveFault", "resolve_state",
]


#: Every hoist / top-drive fault value as a flag, by value (constructing an IntFlag is slow).
HOIST_FAULT_BY_VALUE = tuple(HoistFault(v) for v in range(32))
TOPDRIVE_FAULT_BY_VALUE = tuple(TopdriveFault(v) for v in range(32))


def resolve_state(estop: bool, latched_faults: int, enable: bool) -> DriveState:
    """A drive's state: e-stop first, then a latched fault, then the enable request."""
    if estop:
        return DriveState.ESTOP
    if latched_faults:
        return DriveState.FAULT
    return DriveState.ENABLED if enable else DriveState.DISABLED
