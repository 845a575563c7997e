"""Receive counters against rig time (pure): replayed bursts are not the live stream, the real node is."""

from __future__ import annotations

import pytest

from gateway.contract.codec import DecodedFrame, RigCodec
from gateway.contract.errors import CounterError
from gateway.rxstream import LiveStreamTracker

CODEC = RigCodec()
FID = CODEC.frame_id("LOADCELL")
CYCLE_S = CODEC.cycle_time_s("LOADCELL")


def frame(counter: int) -> DecodedFrame:
    return DecodedFrame("LOADCELL", FID, {"hookload": 30.0, "overload": 0.0}, counter % 256)


def tracker() -> LiveStreamTracker:
    return LiveStreamTracker({FID: CYCLE_S})


def accepted(rx: LiveStreamTracker, counter: int, now_s: float) -> bool:
    try:
        rx.check(frame(counter), now_s)
    except CounterError:
        return False
    return True


def live(rx: LiveStreamTracker, counters: range, t0_s: float) -> float:
    """The real node: one frame per cycle; returns the rig time of the last one."""
    t = t0_s
    for i, c in enumerate(counters):
        t = round(t0_s + i * CYCLE_S, 6)
        assert accepted(rx, c, t), f"live frame {c} rejected at {t}"
    return t


def test_a_burst_behind_the_live_counter_never_resyncs() -> None:
    rx = tracker()
    t = live(rx, range(100, 140), 1.0)
    burst = [accepted(rx, c, t) for c in range(110, 120)]  # 10 consecutive recorded frames, back to back
    assert not any(burst) and rx.resyncs == 0
    live(rx, range(140, 160), t + CYCLE_S)  # the real node carries on untouched


def test_a_burst_ahead_of_the_live_counter_gets_at_most_one_frame_in() -> None:
    rx = tracker()
    t = live(rx, range(0, 60), 1.0)
    burst = [accepted(rx, c, t) for c in range(60, 66)]  # recorded 256 frames ago: counters just ahead
    assert sum(burst) <= LiveStreamTracker.JITTER_FRAMES and rx.too_fast >= 5
    # the live frame whose counter the burst took is lost once, then the real stream is followed
    results = [accepted(rx, c, round(t + (i + 1) * CYCLE_S, 6)) for i, c in enumerate(range(60, 80))]
    assert results.count(False) <= LiveStreamTracker.JITTER_FRAMES and all(results[2:])


def test_lost_frames_are_still_a_jump_ahead() -> None:
    rx = tracker()
    t = live(rx, range(0, 10), 1.0)
    assert rx.check(frame(15), round(t + 6 * CYCLE_S, 6)) == 5  # 5 frames lost on the bus


def test_a_forged_far_jump_is_rejected_and_cannot_silence_the_node() -> None:
    rx = tracker()
    t = live(rx, range(10, 20), 1.0)
    assert not accepted(rx, 100, t)  # 80 frames ahead in no time: not the live stream
    live(rx, range(20, 40), t + CYCLE_S)


def test_a_restarted_node_is_followed_after_its_silence() -> None:
    rx = tracker()
    t = live(rx, range(200, 220), 1.0)
    # the node restarts: counters from 0 (behind), after a short gap
    results = [accepted(rx, c, round(t + (i + 2) * CYCLE_S, 6)) for i, c in enumerate(range(0, 10))]
    assert results[:2] == [False, False] and all(results[2:]) and rx.resyncs == 1


def test_without_rig_time_the_plain_counter_rules_apply() -> None:
    rx = tracker()
    for c in range(5):
        rx.check(frame(c), None)
    with pytest.raises(CounterError):
        rx.check(frame(4), None)
    assert rx.check(frame(9), None) == 4


def test_frames_the_receiver_dropped_itself_restart_the_budget() -> None:
    rx = tracker()
    t = live(rx, range(0, 10), 1.0)
    t_lag = t + CYCLE_S  # its own queue dropped 3 frames and a clock frame: rig time lags behind
    assert not accepted(rx, 13, t_lag)  # unexplained by rig time ...
    rx.relax()  # ... but the gateway knows it dropped frames
    assert accepted(rx, 14, t_lag) and accepted(rx, 15, t_lag + CYCLE_S)
