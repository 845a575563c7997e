"""Strict codec: round trips of every message, CRC, length, id, range and counter checks."""

from __future__ import annotations

import can
import pytest
from crccheck.crc import Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.contract.codec import CounterTracker, RigCodec, TxCounter, crc8_sae_j1850
from gateway.contract.errors import (
    CounterError,
    CrcError,
    FrameError,
    FrameLengthError,
    SignalRangeError,
    UnknownFrameError,
)

CODEC = RigCodec()

PINNED = {
    "HOIST_CMD": {"velocity_setpoint", "enable", "reset", "counter", "crc"},
    "HOIST_STATUS": {"position", "velocity", "state", "fault", "counter", "crc"},
    "TOPDRIVE_CMD": {"rpm_setpoint", "enable", "reset", "counter", "crc"},
    "TOPDRIVE_STATUS": {"rpm", "torque", "state", "fault", "counter", "crc"},
    "LOADCELL": {"hookload", "counter", "crc"},
    "RIG_CLOCK": {"time", "counter", "crc"},
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_pinned_messages_and_signals_exist(name: str) -> None:
    signals = {s.name for s in CODEC.message(name).signals}
    assert PINNED[name] <= signals


def _mid_values(name: str) -> dict[str, float]:
    msg = CODEC.message(name)
    values = {}
    for sig in msg.signals:
        if sig.name in ("counter", "crc"):
            continue
        lo, hi = float(sig.minimum), float(sig.maximum)
        raw = round(((lo + hi) / 2 + (hi - lo) / 7) / sig.scale)
        values[sig.name] = raw * sig.scale
    return values


@pytest.mark.parametrize("name", CODEC.names)
def test_every_message_round_trips(name: str) -> None:
    msg = CODEC.message(name)
    assert msg.length == 8
    values = _mid_values(name)
    data = CODEC.encode(name, values, counter=257)
    frame = CODEC.decode(msg.frame_id, data)
    assert frame.name == name and frame.counter == 1
    for key, value in values.items():
        assert frame.signals[key] == pytest.approx(value, abs=float(msg.get_signal_by_name(key).scale))
    assert data[-1] == Crc8SaeJ1850.calc(data[:-1])


def test_crc_matches_crccheck_on_known_vector() -> None:
    assert crc8_sae_j1850(b"123456789") == Crc8SaeJ1850.calc(b"123456789") == 0x4B


def test_bad_crc_rejected() -> None:
    data = bytearray(CODEC.encode("LOADCELL", {"hookload": 12.0, "overload": 0}, counter=3))
    data[0] ^= 0x01
    with pytest.raises(CrcError, match="CRC of message \"LOADCELL\""):
        CODEC.decode(CODEC.frame_id("LOADCELL"), bytes(data))


def test_unknown_id_and_wrong_length_rejected() -> None:
    with pytest.raises(UnknownFrameError, match="0x7FF"):
        CODEC.decode(0x7FF, bytes(8))
    data = CODEC.encode("LOADCELL", {"hookload": 1.0, "overload": 0}, counter=0)
    with pytest.raises(FrameLengthError, match="DLC"):
        CODEC.decode(CODEC.frame_id("LOADCELL"), data[:7])
    with pytest.raises(UnknownFrameError):
        CODEC.decode_message(can.Message(arbitration_id=CODEC.frame_id("LOADCELL"), data=data, is_extended_id=True))


def test_out_of_range_rejected_on_encode_and_decode() -> None:
    with pytest.raises(SignalRangeError):
        CODEC.encode("HOIST_CMD", {"velocity_setpoint": 1.0, "enable": 1, "reset": 0}, counter=0)
    # Hand-build a frame whose raw velocity is beyond the DBC range but with a valid CRC.
    raw = int(0.5 / 1e-7).to_bytes(4, "little", signed=True) + bytes([1, 0, 0])
    data = raw + bytes([crc8_sae_j1850(raw)])
    with pytest.raises(SignalRangeError, match="velocity_setpoint"):
        CODEC.decode(CODEC.frame_id("HOIST_CMD"), data)


def test_counter_tracker_rejects_repeats_and_replays_counts_gaps() -> None:
    tx, rx = TxCounter(), CounterTracker()
    fid = CODEC.frame_id("RIG_CLOCK")
    frames = [CODEC.decode(fid, CODEC.encode("RIG_CLOCK", {"time": i, "speed": 1}, tx.next("RIG_CLOCK")))
              for i in range(5)]
    assert rx.check(frames[0]) == 0
    assert rx.check(frames[1]) == 0
    with pytest.raises(CounterError):
        rx.check(frames[1])
    with pytest.raises(CounterError):
        rx.check(frames[0])
    assert rx.check(frames[4]) == 2


def test_counter_wraps_mod_256() -> None:
    tx, rx = TxCounter(), CounterTracker()
    fid = CODEC.frame_id("RIG_CLOCK")
    for i in range(600):
        frame = CODEC.decode(fid, CODEC.encode("RIG_CLOCK", {"time": i, "speed": 1}, tx.next("RIG_CLOCK")))
        assert rx.check(frame) == 0


@settings(max_examples=2000, deadline=None)
@given(frame_id=st.integers(0, 0x7FF), data=st.binary(min_size=0, max_size=8))
def test_garbage_frames_raise_only_frame_errors(frame_id: int, data: bytes) -> None:
    try:
        frame = CODEC.decode(frame_id, data)
    except FrameError:
        return
    # Anything that decodes must be a known, full-length frame with a valid CRC.
    assert len(data) == 8 and data[-1] == crc8_sae_j1850(data[:-1]) and frame.frame_id == frame_id


@settings(max_examples=500, deadline=None)
@given(name=st.sampled_from(CODEC.names), payload=st.binary(min_size=7, max_size=7))
def test_random_payloads_with_valid_crc_decode_or_raise_range(name: str, payload: bytes) -> None:
    data = payload + bytes([crc8_sae_j1850(payload)])
    try:
        frame = CODEC.decode(CODEC.frame_id(name), data)
    except SignalRangeError:
        return
    assert frame.name == name
