"""RigClockGuard (pure): RIG_CLOCK judged against the gateway's monotonic clock, on fixed steps."""

from __future__ import annotations

import pytest

from gateway.clockguard import ClockFault, RigClockGuard
from gateway.config import RigClockConfig
from gateway.contract.rigclock import RIG_CLOCK_WRAP_S, wrap_time_s

CFG = RigClockConfig()
SILENT_S = CFG.silent_after_s
STEP_S = 0.02


def healthy(guard: RigClockGuard, t0: float, mono0: float, n: int, speed: float = 1.0) -> tuple[float, float]:
    """``n`` frames of a clock that runs at ``speed``; returns (rig time, mono) of the last one."""
    t, mono = t0, mono0
    for _ in range(n):
        t += STEP_S
        mono += STEP_S / speed
        reading = guard.on_frame(wrap_time_s(t), speed, mono)
        assert reading.trusted
    return t, mono


def test_a_healthy_clock_raises_nothing_even_with_late_frames_in_bursts() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 100.0, 50, speed=4.0)
    mono += 0.2  # the gateway stalled 200 ms wall: 40 frames queued, then handled in a burst
    for _ in range(40):
        t += STEP_S
        mono += 0.0001
        g.on_frame(t, 4.0, mono)
    healthy(g, t, mono, 50, speed=4.0)
    assert g.faults(mono + 0.1) == []


def test_a_clock_falling_behind_its_speed_is_not_a_jump() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 500, speed=10.0)  # declares 10x ...
    t, mono = healthy(g, t, mono, 500, speed=6.0)  # ... runs at 6x on a loaded machine
    healthy(g, t, mono, 500, speed=10.0)  # and catches up its pace again
    assert g.faults(mono) == []


def test_frozen_time_is_a_fault_after_frozen_after_s_and_untrusted() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 10)
    readings = []
    for i in range(1, 11):
        readings.append(g.on_frame(t, 1.0, mono + i * STEP_S))  # frames keep coming, time stands still
    frozen_at = next(i for i, r in enumerate(readings, 1) if not r.trusted)
    assert frozen_at * STEP_S == pytest.approx(CFG.frozen_after_s)
    assert g.faults(mono + 0.2) == [ClockFault.FROZEN]
    # It counts on: the fault clears recover_s after the clock is good again, not before.
    t2, mono2 = healthy(g, t, mono + 0.2, 5)
    assert g.trusted and g.faults(mono2) == [ClockFault.FROZEN]
    _, mono3 = healthy(g, t2, mono2, int(CFG.recover_s / STEP_S) + 2)
    assert g.faults(mono3) == []


def test_a_repeated_frame_alone_is_not_frozen() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 10)
    assert g.on_frame(t, 1.0, mono + 0.01).trusted
    healthy(g, t, mono + 0.01, 10)
    assert g.faults(mono + 0.3) == []


@pytest.mark.parametrize("back_s", [0.01, 1.0, 5.0, 1000.0])
def test_any_step_back_is_a_jump(back_s: float) -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 1000.0, 0.0, 10)
    reading = g.on_frame(t - back_s, 1.0, mono + STEP_S)
    assert reading.jumped_back_s == pytest.approx(back_s) and reading.trusted
    assert g.faults(mono + STEP_S) == [ClockFault.JUMP]
    _, mono2 = healthy(g, t - back_s, mono + STEP_S, int(CFG.recover_s / STEP_S) + 2)
    assert g.faults(mono2) == []  # a clock that counts on from there recovers


@pytest.mark.parametrize(("ahead_s", "jump"), [(5.0, True), (1.0, True), (0.3, False)])
def test_a_forward_jump_beyond_the_tolerance_is_a_jump(ahead_s: float, jump: bool) -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 50)
    g.on_frame(t + STEP_S + ahead_s, 1.0, mono + STEP_S)
    assert (ClockFault.JUMP in g.faults(mono + STEP_S)) is jump


def test_wall_time_gaps_allow_the_rig_time_that_passed() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 50)
    assert g.faults(mono + 1.0) == [ClockFault.SILENT]
    g.on_frame(t + 2.0, 1.0, mono + 2.0)  # 2 s of silence, then the clock is where it should be
    assert g.faults(mono + 2.0) == [ClockFault.SILENT]  # silent, but no jump
    g2 = RigClockGuard(CFG)
    t, mono = healthy(g2, 0.0, 0.0, 50)
    g2.on_frame(t + 0.8, 1.0, mono + 0.8)  # nobody asked during the silence: the frame after it tells
    assert g2.faults(mono + 0.8) == [ClockFault.SILENT]
    g = g2
    g.on_frame(t + 6.0, 1.0, mono + 2.02)  # ... but not 4 s further in 20 ms
    assert ClockFault.JUMP in g.faults(mono + 2.02)


@pytest.mark.parametrize(("speed", "bad"), [(0.0, True), (0.05, True), (1.0, False), (655.35, True),
                                            (float("nan"), True), (4.0, False)])
def test_declared_speed_out_of_bounds_is_a_speed_fault(speed: float, bad: bool) -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 5)
    g.on_frame(t + STEP_S, speed, mono + STEP_S)
    assert (g.faults(mono + STEP_S) == [ClockFault.SPEED]) is bad
    assert g.faults(mono + STEP_S) in ([], [ClockFault.SPEED])


def test_silence_after_a_clock_was_seen_and_never_before() -> None:
    g = RigClockGuard(CFG)
    assert g.faults(1000.0) == []  # a rig without RIG_CLOCK: bus time, not a fault
    _, mono = healthy(g, 0.0, 0.0, 5)
    assert g.faults(mono + SILENT_S) == []
    assert g.faults(mono + SILENT_S + 0.001) == [ClockFault.SILENT]


def test_own_time_speed_is_bounded_whatever_the_clock_declares() -> None:
    g = RigClockGuard(CFG)
    for declared, eff in ((4.0, 4.0), (0.0, 1.0), (0.2, 1.0), (1e6, CFG.max_speed), (float("inf"), 1.0)):
        g.on_frame(1.0, declared, 0.0)
        assert g.speed_eff == eff
        assert g.rig_seconds(0.5) == 0.5 * eff


def test_own_age_maps_rig_time_to_when_the_gateway_first_saw_it() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 10.0, 50.0, 10, speed=2.0)  # rig 10.02 .. 10.2 at mono 50.01 .. 50.1
    assert g.own_at(10.1) == pytest.approx(50.05)
    assert g.own_age_s(10.1, 50.3, 0.25) == pytest.approx((50.3 - 50.05) * 2.0)
    assert g.own_age_s(t + 0.05, mono, 0.25) == pytest.approx(-0.05)  # ahead of the newest frame: extrapolated
    assert RigClockGuard(CFG).own_age_s(1.0, 0.0, 0.25) is None  # no clock seen: no bound
    for i in range(1, 20):  # the clock freezes at t: its own age keeps growing
        g.on_frame(t, 2.0, mono + i * 0.01)
    assert g.own_age_s(t, mono + 0.21, 0.25) == pytest.approx(0.21 * 2.0)
    assert g.own_at(9.0) == pytest.approx(50.01 - (10.02 - 9.0) / 2.0)  # older than the history


def test_wrapped_time_is_unwrapped_without_a_fault() -> None:
    g = RigClockGuard(CFG)
    t0 = RIG_CLOCK_WRAP_S - 0.1
    readings = []
    t, mono = t0, 0.0
    for _ in range(10):
        t += STEP_S
        mono += STEP_S
        readings.append(g.on_frame(wrap_time_s(t), 1.0, mono))
    assert [r.time_s for r in readings] == pytest.approx([t0 + STEP_S * (i + 1) for i in range(10)], abs=1e-6)
    assert g.faults(mono) == []


def test_time_the_gateway_holds_the_rig_is_not_own_time() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 0.0, 0.0, 10)
    g.set_held(True, mono)
    assert g.faults(mono + 2.0) == []  # a lock-step rig waits for us: its silence is ours
    g.set_held(False, mono + 2.0)
    assert g.own_s(mono + 2.1) == pytest.approx(mono + 0.1)
    g.on_frame(t + STEP_S, 1.0, mono + 2.0 + STEP_S)
    assert g.faults(mono + 2.0 + STEP_S) == []
    assert g.own_age_s(t, mono + 2.1, 0.05) == pytest.approx(0.05)  # 0.1 s own: under the floor, capped


def test_reset_forgets_the_time_line_for_a_new_epoch() -> None:
    g = RigClockGuard(CFG)
    t, mono = healthy(g, 500.0, 0.0, 10)
    g.reset()
    reading = g.on_frame(0.02, 1.0, mono + 1.0)  # a restarted rig after a link outage
    assert reading.jumped_back_s == 0.0 and g.faults(mono + 1.0) == []


def test_own_time_timeouts_never_trip_sooner_than_the_wall_floor() -> None:
    g = RigClockGuard(CFG)
    g.on_frame(1.0, 4.0, 0.0)  # at 4x a 0.1 s rig limit is 25 ms of wall time ...
    floor = CFG.min_own_timeout_s
    assert g.own_age_rig_s(0.03, 0.1) == 0.1  # ... but 30 ms of scheduling jitter does not exceed it
    assert g.own_age_rig_s(floor - 1e-3, 0.1) == 0.1
    assert g.own_age_rig_s(floor + 1e-3, 0.1) == pytest.approx((floor + 1e-3) * 4.0)
    assert g.own_age_rig_s(0.01, 0.5) == pytest.approx(0.04)  # below the limit: the plain age
    g.on_frame(1.02, 1.0, 0.02)
    assert g.own_age_rig_s(0.47, 0.46) == pytest.approx(0.47)  # at speed 1 the floor is below the limits


def test_a_lockstep_rig_may_declare_any_finite_speed_above_the_bound() -> None:
    g = RigClockGuard(CFG)
    g.on_frame(1.0, 327.67, 0.0, lockstep=True)  # --speed max: the DBC maximum, paced by the gateway
    assert g.faults(0.0) == [] and g.speed_eff == CFG.max_speed
    g.on_frame(1.02, 0.0, 0.001, lockstep=True)
    assert g.faults(0.001) == [ClockFault.SPEED]  # 0 is still no speed


def test_lockstep_rig_time_rules_no_own_time_timeouts_no_silence() -> None:
    g = RigClockGuard(CFG)
    g.on_frame(1.0, 327.67, 0.0, lockstep=True)
    assert g.own_age_rig_s(5.0, 0.46) == 0.46  # however long a participant took: never over the limit
    assert g.faults(10.0) == []  # no rig_clock:silent: the lock-step gate judges a silent rig
    g.on_frame(1.02, 1.0, 10.0, lockstep=False)  # the rig left lock-step
    assert g.own_age_rig_s(0.5, 0.46) == 0.5
