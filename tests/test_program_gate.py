"""``cmd/program`` payloads (gateway.contract.payloads.ProgramCommand) and their acceptance
(controller.program_gate.ProgramGate): pure, fixed rig times, no Zenoh."""

from __future__ import annotations

import msgpack
import pytest

from controller.program_gate import ProgramGate, ProgramReject
from gateway.contract.errors import PayloadError
from gateway.contract.payloads import ProgramAction, ProgramCommand, pack

START, STOP = ProgramAction.START, ProgramAction.STOP


def cmd(action: ProgramAction, seq: int, t: float) -> bytes:
    return ProgramCommand(action, seq, t).to_payload()


def test_program_command_round_trips_with_the_pinned_field_names() -> None:
    data = cmd(START, 7, 12.5)
    assert msgpack.unpackb(data) == {"action": "start", "seq": 7, "t": 12.5}
    assert ProgramCommand.from_payload(data) == ProgramCommand(START, 7, 12.5)


NAN_T = b"\x83\xa6action\xa5start\xa3seq\x03\xa1t\xcb\x7f\xf8" + bytes(6)


@pytest.mark.parametrize(
    "data",
    [b"", b"\xc1", b"\x93\x01\x02\x03", pack({"seq": 1, "t": 1.0}), pack({"action": "go", "seq": 1, "t": 1.0}),
     pack({"action": 1, "seq": 1, "t": 1.0}), pack({"action": "start", "seq": True, "t": 1.0}),
     pack({"action": "start", "seq": -1, "t": 1.0}), pack({"action": "start", "seq": 1.5, "t": 1.0}),
     pack({"action": "start", "seq": 1}), pack({"action": "start", "seq": 1, "t": "1.0"}), NAN_T,
     msgpack.packb({"action": "start", "seq": 1, "t": 1.0, "x": [1]}), b"\x81" + b"\xa1a" * 2000],
)
def test_malformed_commands_are_rejected_and_counted(data: bytes) -> None:
    with pytest.raises(PayloadError):
        ProgramCommand.from_payload(data)
    gate = ProgramGate()
    verdict = gate.check(data, now_s=10.0)
    assert verdict.reason is ProgramReject.MALFORMED and not verdict.accepted
    assert gate.rejected == {"malformed": 1} and gate.accepted == 0 and gate.last_reject.startswith("malformed")


def test_start_needs_rig_time_and_must_be_fresh() -> None:
    gate = ProgramGate(ttl_s=5.0, future_tolerance_s=1.0)
    assert gate.check(cmd(START, 1, 0.0), now_s=None).reason is ProgramReject.NO_CLOCK
    assert gate.check(cmd(START, 2, 94.9), now_s=100.0).reason is ProgramReject.STALE
    assert gate.check(cmd(START, 3, 101.1), now_s=100.0).reason is ProgramReject.FUTURE
    assert gate.rejected == {"no_clock": 1, "stale": 1, "future": 1} and gate.accepted == 0
    assert gate.check(cmd(START, 4, 95.0), now_s=100.0).accepted  # at the TTL: still fresh
    assert gate.check(cmd(START, 5, 101.0), now_s=100.0).accepted  # at the tolerance
    assert gate.accepted == 2


def test_seq_must_increase_while_the_stream_lives() -> None:
    gate = ProgramGate(ttl_s=5.0)
    assert gate.check(cmd(START, 10, 100.0), now_s=100.0).accepted
    replay = cmd(START, 10, 100.0)
    assert gate.check(replay, now_s=100.5).reason is ProgramReject.OUT_OF_ORDER
    assert gate.check(cmd(START, 9, 101.0), now_s=101.0).reason is ProgramReject.OUT_OF_ORDER
    assert gate.check(cmd(START, 11, 101.0), now_s=101.0).accepted
    # A new operator stream (seq from 1) once the last accepted command is older than the TTL:
    # anything the old stream could replay is stale by then.
    assert gate.check(cmd(START, 1, 107.0), now_s=107.0).accepted


def test_stop_is_the_safe_direction_and_never_lowers_the_bar() -> None:
    gate = ProgramGate(ttl_s=5.0)
    assert gate.check(cmd(START, 10, 100.0), now_s=100.0).accepted
    assert gate.check(cmd(STOP, 3, 0.0), now_s=100.5).accepted  # stale and out of order: still a stop
    assert gate.check(cmd(STOP, 4, 0.0), now_s=None).accepted  # before any rig time too
    assert gate.check(cmd(START, 5, 101.0), now_s=101.0).reason is ProgramReject.OUT_OF_ORDER
    assert gate.accepted == 3 and gate.rejected_total == 1
