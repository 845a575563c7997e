"""Receive counters: a forged frame that jumps the counter ahead cannot silence the real node."""

from __future__ import annotations

import pytest

from gateway.contract.codec import RigCodec
from gateway.contract.errors import CounterError
from gateway.contract.rxcounter import ResyncingCounterTracker

CODEC = RigCodec()


def frame(counter: int):  # type: ignore[no-untyped-def]
    data = CODEC.encode("LOADCELL", {"hookload": 30.0, "overload": 0}, counter=counter)
    return CODEC.decode(CODEC.frame_id("LOADCELL"), data)


def test_real_stream_recovers_after_a_forged_jump() -> None:
    rx = ResyncingCounterTracker()
    for c in range(10, 20):
        assert rx.check(frame(c)) == 0
    assert rx.check(frame(100)) == 80  # forged: far ahead, accepted as "80 lost frames"
    rejected = 0
    for c in range(20, 40):  # the real node carries on
        try:
            rx.check(frame(c))
        except CounterError:
            rejected += 1
    assert rejected == ResyncingCounterTracker.RESYNC_FRAMES - 1 and rx.resyncs == 1


def test_replays_stay_rejected() -> None:
    rx = ResyncingCounterTracker()
    for c in range(5):
        rx.check(frame(c))
    for c in (4, 2, 4, 3, 1, 0, 4):  # repeated and old counters, never a consecutive run of 3
        with pytest.raises(CounterError):
            rx.check(frame(c))
    assert rx.resyncs == 0
    assert rx.check(frame(5)) == 0
