"""RIG_CLOCK ``time`` wraps modulo its 32-bit range on the simrig and unwraps exactly on the other side."""

from __future__ import annotations

import can
import pytest

from gateway.contract.codec import RigCodec
from gateway.contract.rigclock import RIG_CLOCK_WRAP_S, ClockUnwrapper, wrap_time_s
from simrig.node import SimRigNode
from simrig.plant import LabRig

CODEC = RigCodec()


def test_wrap_point_is_one_count_past_the_dbc_maximum() -> None:
    lo, hi = CODEC.signal_range("RIG_CLOCK", "time")
    signal = CODEC.message("RIG_CLOCK").get_signal_by_name("time")
    assert (lo, signal.length, signal.scale) == (0, 32, 0.001)
    assert abs(RIG_CLOCK_WRAP_S - (hi + signal.scale)) < 1e-9


def test_wrap_time_is_modulo_the_range_in_whole_milliseconds() -> None:
    assert wrap_time_s(1.234) == 1.234
    assert wrap_time_s(RIG_CLOCK_WRAP_S - 0.001) == pytest.approx(4294967.295)
    assert wrap_time_s(RIG_CLOCK_WRAP_S) == 0.0
    assert wrap_time_s(RIG_CLOCK_WRAP_S + 0.0204) == pytest.approx(0.02)
    assert wrap_time_s(RIG_CLOCK_WRAP_S - 0.0004) == 0.0  # rounds to the wrap count, never to 2^32


def test_unwrapper_continues_across_wraps_and_sees_restarts() -> None:
    u = ClockUnwrapper()
    wire = [4294967.25, 4294967.27, 4294967.29, 0.014, 0.034]
    out = [u.unwrap(w) for w in wire]
    assert out[:3] == pytest.approx(wire[:3])
    assert out[3] == pytest.approx(RIG_CLOCK_WRAP_S + 0.014, abs=1e-9)
    assert out[4] - out[3] == pytest.approx(0.02, abs=1e-9)
    assert u.unwrap(0.01) == pytest.approx(RIG_CLOCK_WRAP_S + 0.01, abs=1e-9)  # a step back stays back
    assert u.unwrap(4294967.2) == pytest.approx(4294967.2, abs=1e-9)  # back across the wrap point
    u.reset()
    assert u.unwrap(12.0) == 12.0
    assert u.unwrap(0.0) == 0.0  # a restart 12 s back is a step back, not a wrap


def test_simrig_sends_wrapped_time_through_the_wrap_point(can_channel: str) -> None:
    rig = LabRig(rng=0)
    rig.t_s = RIG_CLOCK_WRAP_S - 0.1  # 100 ms before the wrap
    with can.Bus(interface="virtual", channel=can_channel) as node_bus, \
            can.Bus(interface="virtual", channel=can_channel) as listener:
        node = SimRigNode(node_bus, rig)
        for _ in range(10):
            node.step()
        clock = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            frame = CODEC.decode_message(msg)  # in the DBC range: no saturation, no range error
            if frame.name == "RIG_CLOCK":
                clock.append(frame.signals["time"])
    assert clock[:4] == pytest.approx([4294967.216, 4294967.236, 4294967.256, 4294967.276], abs=1e-6)
    assert clock[4:] == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08, 0.1], abs=1e-6)
    u = ClockUnwrapper()
    unwrapped = [u.unwrap(t) for t in clock]
    steps = [b - a for a, b in zip(unwrapped, unwrapped[1:], strict=False)]
    assert steps == pytest.approx([0.02] * 9, abs=1e-6)
