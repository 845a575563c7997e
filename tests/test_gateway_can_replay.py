"""CAN replay: a burst of consecutive recorded rig frames injected on the bus is not taken as the live stream.

The simulated rig and the gateway on one virtual bus (``tests/gateway_rig.py``, stepped); a third
node records LOADCELL frames and later injects them back to back, behind the live counter (a
recent recording) or just ahead of it (a recording 256 frames old, whose counters come next).
"""

from __future__ import annotations

from collections.abc import Iterator

import can
import pytest
from gateway_rig import RigHarness

from gateway.contract.codec import DecodedFrame, RigCodec

CODEC = RigCodec()
LOADCELL_ID = CODEC.frame_id("LOADCELL")


@pytest.fixture
def rig() -> Iterator[RigHarness]:
    harness = RigHarness(seed=9)
    yield harness
    harness.close()


class Tap:
    """A third node on the rig's bus: records LOADCELL frames, injects them again."""

    def __init__(self, rig: RigHarness) -> None:
        self.bus = can.Bus(interface="virtual", channel=rig.node_bus.channel_info.split()[-1])
        self.frames: list[can.Message] = []

    def drain(self) -> None:
        while (msg := self.bus.recv(0.0)) is not None:
            if msg.arbitration_id == LOADCELL_ID:
                self.frames.append(msg)

    def record(self, rig: RigHarness, steps: int) -> list[can.Message]:
        start = len(self.frames)
        for _ in range(steps):
            rig.step(1)
            self.drain()
        return self.frames[start:]

    def inject(self, burst: list[can.Message]) -> None:
        for msg in burst:
            self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False))


def ingested_loadcells(rig: RigHarness) -> list[DecodedFrame]:
    """Spy: every LOADCELL frame that reaches the control core from now on."""
    seen: list[DecodedFrame] = []
    core = rig.gateway.core
    ingest = core.ingest

    def spy(frame: DecodedFrame, now_mono_s: float):  # type: ignore[no-untyped-def]
        if frame.name == "LOADCELL":
            seen.append(frame)
        return ingest(frame, now_mono_s)

    core.ingest = spy  # type: ignore[method-assign]
    return seen


def replayed(seen: list[DecodedFrame], burst: list[can.Message]) -> int:
    recorded = {bytes(m.data) for m in burst}
    return sum(CODEC.encode("LOADCELL", f.signals, f.counter) in recorded for f in seen)


def test_a_recent_burst_behind_the_live_counter_is_rejected(rig: RigHarness) -> None:
    tap = Tap(rig)
    try:
        burst = tap.record(rig, 10)[:8]  # 8 consecutive recorded frames
        assert [CODEC.decode_message(m).counter for m in burst] == \
            [(CODEC.decode_message(burst[0]).counter + i) % 256 for i in range(8)]
        tap.record(rig, 20)
        errors0 = rig.latest_state()["counters"]["counter_errors"]
        seen = ingested_loadcells(rig)
        tap.inject(burst)
        tap.record(rig, 10)
        assert replayed(seen, burst) == 0, "recorded frames were taken as the live stream"
        assert rig.gateway.rx.resyncs == 0
        assert rig.latest_state()["counters"]["counter_errors"] - errors0 == len(burst)
        assert len(seen) == 10 and rig.state == "IDLE"  # the live stream went on: one frame per step
    finally:
        tap.bus.shutdown()


def test_an_old_burst_just_ahead_of_the_live_counter_gets_at_most_one_frame_in(rig: RigHarness) -> None:
    tap = Tap(rig)
    try:
        burst = tap.record(rig, 8)[:6]
        first = CODEC.decode_message(burst[0]).counter
        tap.record(rig, 2)
        live = CODEC.decode_message(tap.frames[-1]).counter
        tap.record(rig, (first - 1 - live) % 256)  # ~5 s later: the live counter is just before the burst's
        assert CODEC.decode_message(tap.frames[-1]).counter == (first - 1) % 256
        seen = ingested_loadcells(rig)
        tap.inject(burst)
        tap.record(rig, 10)
        assert replayed(seen, burst) <= 1, f"{replayed(seen, burst)} recorded frames were taken as live"
        assert rig.latest_state()["counters"]["counter_too_fast"] >= len(burst) - 1
        assert len(seen) >= 9 and rig.state == "IDLE"
    finally:
        tap.bus.shutdown()
