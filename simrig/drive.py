"""Drive states and fault bits of the simulated rig, as rig.dbc defines them (VAL_ and CM_).

``DriveState`` is the ``state`` of HOIST_STATUS and TOPDRIVE_STATUS, ``PumpState`` that of
PUMP_STATUS. Fault bits are ``IntFlag``s whose values are the bit masks of the ``fault`` signals.
Latched faults put a drive in FAULT until a reset; the others are live indicators.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag


class DriveState(IntEnum):
    """HOIST_STATUS / TOPDRIVE_STATUS ``state`` (VAL_ 512 / 528)."""

    DISABLED = 0
    ENABLED = 1
    FAULT = 2
    ESTOP = 3


class PumpState(IntEnum):
    """PUMP_STATUS ``state`` (VAL_ 560)."""

    OFF = 0
    RUNNING = 1
    FAULT = 2


class HoistFault(IntFlag):
    """HOIST_STATUS ``fault`` bits (CM_ BO_ 512)."""

    COMM_TIMEOUT = 1 << 0
    UPPER_LIMIT = 1 << 1
    LOWER_LIMIT = 1 << 2
    OVERLOAD = 1 << 3
    DRIVE_FAULT = 1 << 4


class TopdriveFault(IntFlag):
    """TOPDRIVE_STATUS ``fault`` bits (CM_ BO_ 528)."""

    COMM_TIMEOUT = 1 << 0
    STALL = 1 << 1
    OVER_TORQUE = 1 << 2
    LIMIT = 1 << 3
    DRIVE_FAULT = 1 << 4


#: Hoist faults that latch (drive in FAULT until reset); limit switches are live indicators.
HOIST_LATCHED = HoistFault.COMM_TIMEOUT | HoistFault.OVERLOAD | HoistFault.DRIVE_FAULT
#: Top-drive faults that latch; over_torque and limit (setpoint clamped) are live indicators.
TOPDRIVE_LATCHED = TopdriveFault.COMM_TIMEOUT | TopdriveFault.STALL | TopdriveFault.DRIVE_FAULT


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
