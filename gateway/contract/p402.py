"""CiA 402 power state machine, as pure functions: statusword -> state, (state, request) -> controlword.

Part of the wire contract: the gateway's master side (:mod:`gateway.drives.cia402`) and the simrig's emulated
drives both use these tables (CiA 402 / IEC 61800-7-201 section "state machine"); the values are the ones in
``docs/drives.md``. No I/O.
"""

from __future__ import annotations

from enum import StrEnum


class State402(StrEnum):
    """The drive's power state, decoded from the statusword 0x6041."""

    NOT_READY_TO_SWITCH_ON = "NOT_READY_TO_SWITCH_ON"
    SWITCH_ON_DISABLED = "SWITCH_ON_DISABLED"
    READY_TO_SWITCH_ON = "READY_TO_SWITCH_ON"
    SWITCHED_ON = "SWITCHED_ON"
    OPERATION_ENABLED = "OPERATION_ENABLED"
    QUICK_STOP_ACTIVE = "QUICK_STOP_ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT_REACTION_ACTIVE"
    FAULT = "FAULT"


#: (mask, value, state) in the order they must be tested (the 0x4F masks first is not enough:
#: quick stop active 0x07/0x6F would otherwise read as something else).
_STATUS_TABLE: tuple[tuple[int, int, State402], ...] = (
    (0x4F, 0x00, State402.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State402.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State402.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State402.SWITCHED_ON),
    (0x6F, 0x27, State402.OPERATION_ENABLED),
    (0x6F, 0x07, State402.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State402.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State402.FAULT),
)

#: The statusword bits of each state (what an emulated drive reports; voltage-enabled bit 4 set
#: whenever the power stage is on, remote bit 9 always).
STATUSWORD: dict[State402, int] = {
    State402.NOT_READY_TO_SWITCH_ON: 0x0200,
    State402.SWITCH_ON_DISABLED: 0x0240,
    State402.READY_TO_SWITCH_ON: 0x0231,
    State402.SWITCHED_ON: 0x0233,
    State402.OPERATION_ENABLED: 0x0237,
    State402.QUICK_STOP_ACTIVE: 0x0217,
    State402.FAULT_REACTION_ACTIVE: 0x021F,
    State402.FAULT: 0x0218,
}

# Controlword commands (0x6040).
SHUTDOWN = 0x0006
SWITCH_ON = 0x0007
ENABLE_OPERATION = 0x000F
DISABLE_VOLTAGE = 0x0000
QUICK_STOP = 0x0002
FAULT_RESET = 0x0080
HALT_BIT = 0x0100

#: Modes of operation (0x6060 / 0x6061).
PROFILE_VELOCITY_MODE = 3


def decode_statusword(statusword: int) -> State402:
    """The power state a statusword reports (every 16-bit value maps to one state)."""
    for mask, value, state in _STATUS_TABLE:
        if statusword & mask == value:
            return state
    return State402.NOT_READY_TO_SWITCH_ON  # unreachable: the table covers every bit pattern of 0x4F


def controlword(state: State402, enable: bool, reset: bool) -> int:
    """The controlword that moves a drive in ``state`` one step towards what is asked.

    ``enable``: reach OPERATION_ENABLED (shutdown -> switch on -> enable operation, one step per
    statusword update); otherwise quick stop (from OPERATION_ENABLED: quick stop active, then
    switch on disabled with quick stop option 2). ``reset``: a fault reset (bit 7) is asked for;
    the caller sends it for one cycle only, so the drive sees a rising edge (never a blind reset:
    the gateway sends it only for ``cmd/reset``).
    """
    if state in (State402.FAULT, State402.FAULT_REACTION_ACTIVE):
        return FAULT_RESET if reset and state is State402.FAULT else DISABLE_VOLTAGE
    if not enable:
        return QUICK_STOP
    if state is State402.SWITCH_ON_DISABLED:
        return SHUTDOWN
    if state is State402.READY_TO_SWITCH_ON:
        return SWITCH_ON
    if state in (State402.SWITCHED_ON, State402.OPERATION_ENABLED):
        return ENABLE_OPERATION
    if state is State402.QUICK_STOP_ACTIVE:
        return DISABLE_VOLTAGE  # leave quick stop through switch on disabled
    return SHUTDOWN  # NOT_READY_TO_SWITCH_ON: the drive moves on by itself


def next_state(state: State402, word: int, fault: bool) -> State402:
    """The slave side: the state after controlword ``word`` (``fault``: a fault is present).

    Quick stop active leaves to switch on disabled once stopped (quick stop option code 2); the
    caller does that transition (it knows when the axis has stopped).
    """
    if fault:
        return State402.FAULT
    if state is State402.FAULT:
        return State402.SWITCH_ON_DISABLED if word & FAULT_RESET else state
    if state is State402.NOT_READY_TO_SWITCH_ON:
        return State402.SWITCH_ON_DISABLED
    cmd = word & 0x8F
    if cmd & 0x02 == 0:  # disable voltage (bit 1 = 0)
        return State402.SWITCH_ON_DISABLED
    if cmd & 0x04 == 0:  # quick stop (bit 2 = 0)
        return State402.QUICK_STOP_ACTIVE if state is State402.OPERATION_ENABLED else (
            state if state is State402.QUICK_STOP_ACTIVE else State402.SWITCH_ON_DISABLED)
    if state is State402.QUICK_STOP_ACTIVE:
        return state
    if cmd & 0x0F == SHUTDOWN:
        return State402.READY_TO_SWITCH_ON
    if cmd & 0x0F == SWITCH_ON:
        return State402.SWITCHED_ON if state in (State402.READY_TO_SWITCH_ON, State402.SWITCHED_ON,
                                                 State402.OPERATION_ENABLED) else state
    if cmd & 0x0F == ENABLE_OPERATION:
        return State402.OPERATION_ENABLED if state in (State402.SWITCHED_ON, State402.OPERATION_ENABLED) else state
    return state
