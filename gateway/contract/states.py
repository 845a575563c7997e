"""Published states and fault bits: the gateway's state machine and the drives' status values.

Every value here is part of the wire contract. The drive values are the ``VAL_`` tables of
``rig.dbc`` (a test checks each enum against them); the gateway values are the ``state`` and
``safe_stop_phase`` strings of ``meas`` and ``state/gateway``.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag, StrEnum


class GatewayState(StrEnum):
    """The gateway's safety state, published as ``state`` in ``state/gateway`` and ``meas``."""

    IDLE = "IDLE"
    ACTIVE = "ACTIVE"
    SAFE_STOP = "SAFE_STOP"
    ESTOP = "ESTOP"
    LINK_LOST = "LINK_LOST"


#: Gateway states in which a controller may command the rig (the others refuse motion).
HEALTHY_GATEWAY_STATES = frozenset({GatewayState.IDLE, GatewayState.ACTIVE})


class SafeStopPhase(StrEnum):
    """Step of the safe-stop sequence, published as ``safe_stop_phase``."""

    NONE = "NONE"
    HALT = "HALT"
    LIFT_OFF = "LIFT_OFF"
    SPIN_DOWN = "SPIN_DOWN"
    DONE = "DONE"


class DriveState(IntEnum):
    """HOIST_STATUS / TOPDRIVE_STATUS ``state`` (``VAL_ 512`` / ``VAL_ 528``)."""

    DISABLED = 0
    ENABLED = 1
    FAULT = 2
    ESTOP = 3


class PumpState(IntEnum):
    """PUMP_STATUS ``state`` (``VAL_ 560``)."""

    OFF = 0
    RUNNING = 1
    FAULT = 2


class HoistFault(IntFlag):
    """HOIST_STATUS ``fault`` bits (``VAL_ 512 fault``, one value per bit)."""

    COMM_TIMEOUT = 1 << 0
    UPPER_LIMIT = 1 << 1
    LOWER_LIMIT = 1 << 2
    OVERLOAD = 1 << 3
    DRIVE_FAULT = 1 << 4


class TopdriveFault(IntFlag):
    """TOPDRIVE_STATUS ``fault`` bits (``VAL_ 528 fault``, one value per bit)."""

    COMM_TIMEOUT = 1 << 0
    STALL = 1 << 1
    OVER_TORQUE = 1 << 2
    LIMIT = 1 << 3
    DRIVE_FAULT = 1 << 4


#: Hoist faults that latch in the drive (FAULT until a reset); the limit switches are live
#: indicators that the travel interlock handles.
HOIST_LATCHED = HoistFault.COMM_TIMEOUT | HoistFault.OVERLOAD | HoistFault.DRIVE_FAULT
#: Top-drive faults that latch; over_torque and limit (setpoint clamped) are live indicators.
TOPDRIVE_LATCHED = TopdriveFault.COMM_TIMEOUT | TopdriveFault.STALL | TopdriveFault.DRIVE_FAULT

#: Hoist faults that send the gateway to SAFE_STOP (comm_timeout is the gateway's own silence,
#: cleared by the gateway itself; limits are interlocks).
HOIST_STOP_FAULTS = HoistFault.OVERLOAD | HoistFault.DRIVE_FAULT
#: Top-drive faults that send the gateway to SAFE_STOP.
TOPDRIVE_STOP_FAULTS = TopdriveFault.STALL | TopdriveFault.OVER_TORQUE | TopdriveFault.DRIVE_FAULT


def fault_names(flags: IntFlag) -> list[str]:
    """Lower-case names of the bits set in ``flags`` (e.g. ``["stall", "drive_fault"]``)."""
    return [member.name.lower() for member in type(flags) if member.name and member in flags]
