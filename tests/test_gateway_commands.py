"""Command acceptance (pure): malformed, stale, future, out-of-order, new streams, clamping, fuzzing."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.commands import CommandGate, CommandKind, RejectReason
from gateway.config import Limits, Timeouts
from gateway.contract.payloads import EstopCommand, HoistCommand, HoistMode, ResetCommand, TopdriveCommand, pack

LIMITS = Limits()
TIMEOUTS = Timeouts()


def gate() -> CommandGate:
    return CommandGate(LIMITS, TIMEOUTS)


def wob(seq: int, t: float, wob_kg: float = 20.0) -> bytes:
    return HoistCommand(HoistMode.WOB, seq, t, wob_kg=wob_kg).to_payload()


def test_fresh_command_accepted() -> None:
    v = gate().check(CommandKind.HOIST, wob(1, 10.0), now_s=10.05)
    assert v.accepted and isinstance(v.command, HoistCommand) and v.command.wob_kg == 20.0


@pytest.mark.parametrize(
    "payload, fragment",
    [
        (b"\xc1", "not valid msgpack"),
        (pack({"mode": "wob", "seq": 1, "t": 1.0}), '"wob_kg" is missing'),
        (pack({"mode": "drill", "seq": 1, "t": 1.0}), '"mode" must be one of'),
        (pack({"mode": "wob", "seq": 1, "t": 1.0, "wob_kg": "20"}), "must be a number"),
        (pack({"mode": "wob", "seq": -1, "t": 1.0, "wob_kg": 2.0}), '"seq" must be an integer'),
        (pack({"mode": "wob", "seq": 1, "t": 1.0, "wob_kg": True}), "must be a number"),
        (msgpack.packb({"mode": "wob", "seq": 1, "t": 1.0, "wob_kg": math.nan}), "finite"),
        (msgpack.packb({"mode": "velocity", "seq": 1, "t": math.inf, "velocity_m_s": 0.0}), "finite"),
        (msgpack.packb([1, 2, 3]), "must be a msgpack map"),
        (b"\x00" * 2000, "exceeds the limit"),
    ],
)
def test_malformed_rejected(payload: bytes, fragment: str) -> None:
    v = gate().check(CommandKind.HOIST, payload, now_s=1.0)
    assert v.reason is RejectReason.MALFORMED and fragment in v.message and v.command is None


def test_stale_and_future_rejected() -> None:
    g = gate()
    assert g.check(CommandKind.HOIST, wob(1, 10.0), now_s=10.0 + TIMEOUTS.command_ttl_s + 0.01).reason \
        is RejectReason.STALE
    assert g.check(CommandKind.HOIST, wob(2, 10.0 + TIMEOUTS.future_tolerance_s + 0.01), now_s=10.0).reason \
        is RejectReason.FUTURE
    assert g.check(CommandKind.HOIST, wob(3, 10.0), now_s=10.0 + TIMEOUTS.command_ttl_s - 0.01).accepted


def test_no_clock_rejects_motion_but_not_estop() -> None:
    g = gate()
    assert g.check(CommandKind.HOIST, wob(1, 0.0), now_s=None).reason is RejectReason.NO_CLOCK
    assert g.check(CommandKind.ESTOP, EstopCommand(True, 1, 0.0).to_payload(), now_s=None).accepted


def test_out_of_order_and_repeated_seq_rejected() -> None:
    g = gate()
    assert g.check(CommandKind.HOIST, wob(5, 1.0), 1.0).accepted
    assert g.check(CommandKind.HOIST, wob(5, 1.02), 1.02).reason is RejectReason.OUT_OF_ORDER
    assert g.check(CommandKind.HOIST, wob(4, 1.04), 1.04).reason is RejectReason.OUT_OF_ORDER
    assert g.check(CommandKind.HOIST, wob(6, 1.06), 1.06).accepted
    # seq is per key: the top drive has its own stream
    assert g.check(CommandKind.TOPDRIVE, TopdriveCommand(200.0, 1, 1.06).to_payload(), 1.06).accepted


def test_restarted_publisher_is_a_new_stream_only_after_the_old_one_died() -> None:
    g = gate()
    assert g.check(CommandKind.HOIST, wob(100, 1.0), 1.0).accepted
    assert g.check(CommandKind.HOIST, wob(0, 1.3), 1.3).reason is RejectReason.OUT_OF_ORDER
    t = 1.0 + TIMEOUTS.watchdog_s + 0.02
    assert g.check(CommandKind.HOIST, wob(0, t), t).accepted


def test_new_epoch_forgets_streams() -> None:
    g = gate()
    assert g.check(CommandKind.HOIST, wob(100, 1.0), 1.0).accepted
    g.new_epoch()
    assert g.check(CommandKind.HOIST, wob(0, 1.1), 1.1).accepted


def test_estop_press_is_never_rejected_for_age_or_order_but_release_is() -> None:
    g = gate()
    assert g.check(CommandKind.ESTOP, EstopCommand(True, 10, 5.0).to_payload(), 5.0).accepted
    assert g.check(CommandKind.ESTOP, EstopCommand(True, 3, 0.0).to_payload(), 5.0).accepted  # old, replayed
    assert g.check(CommandKind.ESTOP, EstopCommand(False, 9, 5.0).to_payload(), 5.0).reason \
        is RejectReason.OUT_OF_ORDER
    assert g.check(CommandKind.ESTOP, EstopCommand(False, 11, 1.0).to_payload(), 5.0).reason is RejectReason.STALE


@pytest.mark.parametrize(
    "kind, payload, field, value",
    [
        (CommandKind.HOIST, HoistCommand(HoistMode.WOB, 1, 1.0, wob_kg=500.0).to_payload(), "wob_kg",
         LIMITS.max_wob_kg),
        (CommandKind.HOIST, HoistCommand(HoistMode.WOB, 1, 1.0, wob_kg=-3.0).to_payload(), "wob_kg", 0.0),
        (CommandKind.HOIST, HoistCommand(HoistMode.VELOCITY, 1, 1.0, velocity_m_s=1.0).to_payload(),
         "velocity_m_s", LIMITS.max_hoist_speed_m_s),
        (CommandKind.HOIST, HoistCommand(HoistMode.VELOCITY, 1, 1.0, velocity_m_s=-1.0).to_payload(),
         "velocity_m_s", -LIMITS.max_hoist_speed_m_s),
        (CommandKind.TOPDRIVE, TopdriveCommand(5000.0, 1, 1.0).to_payload(), "rpm", LIMITS.max_rpm),
        (CommandKind.TOPDRIVE, TopdriveCommand(-50.0, 1, 1.0).to_payload(), "rpm", 0.0),
    ],
)
def test_setpoints_clamped_and_reported(kind: CommandKind, payload: bytes, field: str, value: float) -> None:
    v = gate().check(kind, payload, 1.0)
    assert v.accepted and v.clamped == (field,)
    assert getattr(v.command, field) == pytest.approx(value)


def test_in_range_setpoint_not_clamped() -> None:
    v = gate().check(CommandKind.TOPDRIVE, TopdriveCommand(200.0, 1, 1.0).to_payload(), 1.0)
    assert v.accepted and v.clamped == () and v.command == TopdriveCommand(200.0, 1, 1.0)


def test_reset_parsed() -> None:
    v = gate().check(CommandKind.RESET, ResetCommand(1, 1.0).to_payload(), 1.0)
    assert v.accepted and v.command == ResetCommand(1, 1.0)


scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True),
                    st.text(max_size=12), st.binary(max_size=12))
keys = st.sampled_from(["mode", "seq", "t", "wob_kg", "velocity_m_s", "rpm", "active", "x"])
mode_values = st.sampled_from(["wob", "velocity", "hold", "WOB", ""])
maps = st.dictionaries(keys, st.one_of(scalars, mode_values), max_size=6)


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(list(CommandKind)), obj=maps)
def test_fuzzed_maps_never_crash_and_accepted_ones_are_in_limits(kind: CommandKind, obj: dict) -> None:
    data = msgpack.packb(obj, use_bin_type=True)
    v = gate().check(kind, data, now_s=float(obj["t"]) if isinstance(obj.get("t"), float) and
                     math.isfinite(obj["t"]) else 0.0)
    if not v.accepted:
        assert v.reason is not None
        return
    cmd = v.command
    if isinstance(cmd, HoistCommand):
        assert cmd.mode in HoistMode
        if cmd.wob_kg is not None:
            assert 0.0 <= cmd.wob_kg <= LIMITS.max_wob_kg
        if cmd.velocity_m_s is not None:
            assert abs(cmd.velocity_m_s) <= LIMITS.max_hoist_speed_m_s
    elif isinstance(cmd, TopdriveCommand):
        assert 0.0 <= cmd.rpm <= LIMITS.max_rpm and math.isfinite(cmd.rpm)


COMMAND_TYPES = {CommandKind.HOIST: HoistCommand, CommandKind.TOPDRIVE: TopdriveCommand,
                 CommandKind.ESTOP: EstopCommand, CommandKind.RESET: ResetCommand}


def _is_msgpack_map(data: bytes) -> bool:
    try:
        return isinstance(msgpack.unpackb(data, raw=False, strict_map_key=False), dict)
    except Exception:  # any msgpack error, trailing bytes, unhashable keys...
        return False


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(list(CommandKind)), data=st.one_of(
    st.binary(max_size=64),
    st.binary(max_size=12).map(lambda b: b"\x83" + b),  # starts like a 3-entry map: deeper into the parser
))
def test_fuzzed_bytes_never_crash(kind: CommandKind, data: bytes) -> None:
    """Random bytes: never an exception; bytes that are not a msgpack map are *malformed* (with no
    command and a message); whatever is not malformed parsed to a command of the key's own type."""
    v = gate().check(kind, data, now_s=0.0)
    if not _is_msgpack_map(data):
        assert v.reason is RejectReason.MALFORMED and v.command is None and v.message, v
    if v.reason is not RejectReason.MALFORMED:
        assert isinstance(v.command, COMMAND_TYPES[kind]), v
