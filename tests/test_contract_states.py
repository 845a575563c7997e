"""The contract's state and fault enums are the DBC's VAL_ tables, value for value."""

from __future__ import annotations

from enum import Enum

import cantools
import pytest

from gateway.contract.codec import default_dbc_path
from gateway.contract.states import (
    HOIST_STOP_FAULTS,
    TOPDRIVE_STOP_FAULTS,
    DriveState,
    HoistFault,
    PumpState,
    TopdriveFault,
    fault_names,
)

DB = cantools.database.load_file(str(default_dbc_path()))


def _choices(message: str, signal: str) -> dict[int, str]:
    sig = DB.get_message_by_name(message).get_signal_by_name(signal)
    assert sig.choices, f"{message}.{signal} has no VAL_ table"
    return {int(k): str(v) for k, v in sig.choices.items()}


@pytest.mark.parametrize(
    ("enum", "message", "signal"),
    [
        (DriveState, "HOIST_STATUS", "state"),
        (DriveState, "TOPDRIVE_STATUS", "state"),
        (PumpState, "PUMP_STATUS", "state"),
    ],
)
def test_state_enum_matches_the_dbc_value_table(enum: type[Enum], message: str, signal: str) -> None:
    assert {m.value: m.name for m in enum} == _choices(message, signal)


@pytest.mark.parametrize(
    ("flags", "message"), [(HoistFault, "HOIST_STATUS"), (TopdriveFault, "TOPDRIVE_STATUS")]
)
def test_fault_flags_match_the_dbc_value_table_bit_for_bit(flags: type[Enum], message: str) -> None:
    table = _choices(message, "fault")
    assert table.pop(0) == "OK"
    assert {m.value: m.name for m in flags} == table
    width = DB.get_message_by_name(message).get_signal_by_name("fault").length
    assert all(v < (1 << width) for v in table)


def test_cantools_decode_shows_fault_names() -> None:
    msg = DB.get_message_by_name("TOPDRIVE_STATUS")
    data = msg.encode({"rpm": 0, "torque": 0, "state": 2, "fault": int(TopdriveFault.STALL), "counter": 0, "crc": 0})
    decoded = msg.decode(data, decode_choices=True)
    assert str(decoded["fault"]) == "STALL" and str(decoded["state"]) == "FAULT"


def test_stop_faults_are_the_latched_rig_faults_not_the_interlocks() -> None:
    assert HoistFault.UPPER_LIMIT not in HOIST_STOP_FAULTS and HoistFault.LOWER_LIMIT not in HOIST_STOP_FAULTS
    assert HoistFault.COMM_TIMEOUT not in HOIST_STOP_FAULTS
    assert TopdriveFault.STALL in TOPDRIVE_STOP_FAULTS
    assert fault_names(TopdriveFault.STALL | TopdriveFault.DRIVE_FAULT) == ["stall", "drive_fault"]
