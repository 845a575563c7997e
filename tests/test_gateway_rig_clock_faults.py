"""A rig clock that lies cannot keep the hoist moving: the control core on fixed steps, no sleeping.

The core sits on :class:`tests.core_plant.CorePlant` (a spring plant stepped by hand) whose
RIG_CLOCK the test breaks; the gateway's monotonic clock advances 20 ms per step (a real rig at
speed 1), and :class:`~gateway.rigclock.RigClockSource` runs the fallback timer as the bridge
does. A client keeps commanding 2 mm/s down, stamped with the newest rig time it has seen, until
it stops. Each test asserts the state, the reason and that the hoist stopped within the
watchdog (+ one cycle) of the last command the gateway accepted.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from gateway.config import GatewayConfig
from gateway.contract.payloads import HoistMode
from gateway.contract.rigclock import RIG_CLOCK_WRAP_S, wrap_time_s
from gateway.control import CycleResult
from gateway.rigclock import RigClockSource
from tests.core_plant import STEP_S, CorePlant

CFG = GatewayConfig()
WATCHDOG_S = CFG.timeouts.watchdog_s
DOWN_M_S = 0.002


class ClockPlant(CorePlant):
    """CorePlant whose RIG_CLOCK reports ``clock(t)`` / ``speed`` and whose timer runs as the bridge's."""

    def __init__(self, rock_top_m: float = 1.3, **kw: object) -> None:
        super().__init__(rock_top_m=rock_top_m, **kw)  # default far off bottom: only the hoist's motion matters
        self.clock: Callable[[float], float] = lambda t: t
        self.declared_speed = 1.0
        self.source = RigClockSource(self.core.cfg.link)
        self.sending = True
        self.down_m_s = DOWN_M_S
        self.accepted_mono: list[float] = []
        self.moving_mono: list[float] = []
        self.velocities: list[float] = []
        self.states: list[tuple[float, str, tuple[str, ...]]] = []

    def frames(self) -> dict[str, dict[str, float]]:
        f = super().frames()
        f["RIG_CLOCK"] = {"time": wrap_time_s(max(0.0, self.clock(self.t_s))), "speed": self.declared_speed}
        return f

    def feed(self, names):  # type: ignore[no-untyped-def]
        out: list[CycleResult] = super().feed(names)
        if "RIG_CLOCK" not in self.silent:
            self.source.on_clock_frame(self.mono_s, self.core.clock_guard.trusted)
        step_s = self.source.timer_step(self.mono_s, self.core.clock_guard.speed_eff)
        if step_s is not None and self.core.rig_time_s is not None:
            self.core.advance_time(self.core.rig_time_s + step_s)
            out.append(self.core.cycle(self.mono_s))
        return out

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / STEP_S)):
            if self.sending and self.velocity(self.down_m_s).accepted:
                self.accepted_mono.append(self.mono_s)
            self.step()
            self.velocities.append(self.vel_m_s)
            if abs(self.vel_m_s) > 1e-6:
                self.moving_mono.append(self.mono_s)
            d = self.core.decision
            self.states.append((self.mono_s, str(d.state), d.reasons))

    def first(self, reason: str) -> float:
        """Mono time of the first cycle that showed ``reason`` in SAFE_STOP."""
        return next(m for m, st, reasons in self.states if st == "SAFE_STOP" and reason in reasons)

    def check_stopped_in_time(self, t_fault_mono: float, detect_s: float) -> None:
        """Stopped within the watchdog + one cycle of the last accepted command, and soon after the fault."""
        last_accepted = self.accepted_mono[-1]
        last_moving = self.moving_mono[-1]
        assert last_moving <= last_accepted + WATCHDOG_S + STEP_S + 1e-9, (last_moving, last_accepted)
        assert last_moving <= t_fault_mono + detect_s + STEP_S + 1e-9, (last_moving, t_fault_mono)


def healthy_plant() -> ClockPlant:
    plant = ClockPlant(seed=1)
    plant.clock = lambda t: t + 100.0  # far from 0, so a jump back is not clipped at 0
    plant.run(1.0)
    assert plant.state == "ACTIVE" and plant.moving_mono[-1] == plant.mono_s
    return plant


def freeze_at(plant: ClockPlant, frozen_t: float) -> None:
    plant.clock = lambda t: min(t, frozen_t) + 100.0


def test_frozen_clock_with_the_controller_gone_stops_within_the_watchdog() -> None:
    """Issue #9 finding 2: the clock freezes and the last command was just sent; the hoist must stop."""
    plant = healthy_plant()
    t_fault = plant.mono_s
    freeze_at(plant, plant.t_s)
    plant.sending = False
    plant.run(3.0)
    assert plant.state == "SAFE_STOP" and "rig_clock:frozen" in plant.core.decision.reasons
    assert plant.first("rig_clock:frozen") - t_fault <= CFG.rig_clock.frozen_after_s + 2 * STEP_S
    plant.check_stopped_in_time(t_fault, CFG.rig_clock.frozen_after_s + STEP_S)
    assert plant.core.decision.phase in ("SPIN_DOWN", "DONE")  # the timer ran the safe stop on (no lift)


def test_frozen_clock_with_a_client_still_sending_stamped_with_the_frozen_time() -> None:
    plant = healthy_plant()
    t_fault = plant.mono_s
    freeze_at(plant, plant.t_s)
    plant.run(3.0)  # the client keeps sending, stamped with the newest (frozen) rig time
    assert plant.state == "SAFE_STOP" and "rig_clock:frozen" in plant.core.decision.reasons
    assert plant.accepted_mono[-1] - t_fault <= CFG.timeouts.command_ttl_s + STEP_S  # stale by our clock
    plant.check_stopped_in_time(t_fault, CFG.rig_clock.frozen_after_s + STEP_S)
    rejected = plant.core.health.commands_rejected
    assert rejected["not_ready"] + rejected["stale"] >= 100


def test_slow_clock_cannot_stretch_the_watchdog() -> None:
    """A clock at 10 % of its declared speed is neither frozen nor a jump: the own-time watchdog stops it."""
    plant = healthy_plant()
    t0, t_fault = plant.t_s, plant.mono_s
    plant.clock = lambda t: t0 + 0.1 * (t - t0) + 100.0
    plant.sending = False
    plant.run(2.0)
    assert plant.state in ("SAFE_STOP", "IDLE")
    reasons = {r for _, st, rs in plant.states if st == "SAFE_STOP" for r in rs}
    assert "watchdog" in reasons and not any(r.startswith("rig_clock") for r in reasons)
    assert plant.first("watchdog") - t_fault <= WATCHDOG_S
    plant.check_stopped_in_time(t_fault, WATCHDOG_S)


def test_slow_clock_cannot_stretch_the_status_timeout() -> None:
    plant = healthy_plant()
    t0, t_fault = plant.t_s, plant.mono_s
    plant.clock = lambda t: t0 + 0.1 * (t - t0) + 100.0
    plant.silent.add("HOIST_STATUS")  # the hoist's status stops; rig time barely moves
    plant.run(1.0)
    bound_s = max(CFG.timeouts.status_timeout_s, CFG.rig_clock.min_own_timeout_s) + 2 * STEP_S
    assert plant.first("status_timeout:HOIST_STATUS") - t_fault <= bound_s
    plant.check_stopped_in_time(t_fault, bound_s)


@pytest.mark.parametrize("jump_s", [-5.0, -0.2, 5.0, 1000.0])
def test_clock_jumps_are_a_fault_and_a_safe_stop_then_recover(jump_s: float) -> None:
    plant = healthy_plant()
    t_fault = plant.mono_s
    plant.clock = lambda t: t + 100.0 + jump_s
    plant.run(0.2)
    assert plant.first("rig_clock:jump") - t_fault <= 2 * STEP_S
    plant.check_stopped_in_time(t_fault, STEP_S)
    plant.run(3.0)  # the clock counts on from its new value: the fault clears, the client drives again
    assert plant.state == "ACTIVE" and plant.moving_mono[-1] == plant.mono_s


@pytest.mark.parametrize("speed", [0.0, 0.01, 650.0])
def test_implausible_speed_is_a_fault(speed: float) -> None:
    plant = healthy_plant()
    t_fault = plant.mono_s
    plant.declared_speed = speed
    plant.run(1.0)
    assert plant.state == "SAFE_STOP" and "rig_clock:speed" in plant.core.decision.reasons
    assert plant.first("rig_clock:speed") - t_fault <= 2 * STEP_S
    plant.check_stopped_in_time(t_fault, STEP_S)


def test_silent_clock_with_speed_zero_still_times_out() -> None:
    """The clock declares speed 0 and then dies: extrapolation at the bounded speed keeps time going."""
    plant = healthy_plant()
    plant.declared_speed = 0.0
    plant.run(0.04)
    t_fault = plant.mono_s
    plant.silent.add("RIG_CLOCK")
    plant.run(2.0)
    reasons = set(plant.core.decision.reasons)
    assert plant.state == "SAFE_STOP" and {"rig_clock:silent", "rig_clock:speed"} <= reasons
    assert plant.first("rig_clock:silent") - t_fault <= CFG.rig_clock.silent_after_s + 2 * STEP_S
    plant.check_stopped_in_time(t_fault - 0.04, STEP_S)
    assert plant.core.rig_time_s > plant.t_s + 100.0 - 0.5  # rig time kept running on the timer


def test_stopped_clock_with_a_client_still_sending() -> None:
    plant = healthy_plant()
    t_fault = plant.mono_s
    plant.silent.add("RIG_CLOCK")
    plant.run(2.0)
    assert "rig_clock:silent" in plant.core.decision.reasons
    # The client's stamps follow the extrapolated rig time, so its commands stay fresh: the
    # silence itself stops the hoist.
    plant.check_stopped_in_time(t_fault, CFG.rig_clock.silent_after_s + STEP_S)


def test_a_clock_that_wraps_is_not_a_fault() -> None:
    plant = ClockPlant(seed=1)
    plant.clock = lambda t: t + RIG_CLOCK_WRAP_S - 1.0  # wraps 1 s into the run
    plant.run(3.0)
    assert all(st == "ACTIVE" for _, st, _ in plant.states[5:]), {s for _, s, _ in plant.states}
    assert plant.core.rig_time_s == pytest.approx(RIG_CLOCK_WRAP_S + 2.0, abs=1e-6)
    assert plant.moving_mono[-1] == plant.mono_s


def test_healthy_clock_at_speed_4_is_never_a_fault() -> None:
    plant = ClockPlant(seed=1)
    plant.declared_speed = 4.0
    plant.clock = lambda t: 4.0 * t  # the rig at 4x: four times the rig time per gateway second
    plant.run(3.0)
    reasons = {r for _, _, rs in plant.states for r in rs}
    assert plant.state == "ACTIVE" and not reasons, reasons


def test_own_time_stale_command_is_rejected_with_a_reason() -> None:
    plant = healthy_plant()
    freeze_at(plant, plant.t_s)
    plant.sending = False
    plant.mono_s += CFG.timeouts.command_ttl_s + 0.05  # the gateway's clock moves on; rig time does not
    verdict = plant.command(plant_kind(), mode=HoistMode.VELOCITY, velocity_m_s=DOWN_M_S)
    assert not verdict.accepted and str(verdict.reason) == "stale" and "own clock" in verdict.message


def plant_kind():  # type: ignore[no-untyped-def]
    from gateway.commands import CommandKind

    return CommandKind.HOIST


@pytest.mark.parametrize("clock_fault", [False, True])
def test_no_lift_off_on_a_clock_that_is_not_trusted(clock_fault: bool) -> None:
    """On bottom, a watchdog stop lifts the bit; a clock fault only holds (the lift's timing is in doubt)."""
    plant = ClockPlant(seed=1, rock_top_m=0.7995, noise_kg=0.5)  # the bit 0.5 mm into the rock: ~10 kg
    plant.down_m_s = 0.0
    plant.run(2.0)
    assert plant.state == "ACTIVE" and plant.core.wob_filter.value > 5.0
    if clock_fault:
        plant.clock = lambda t: t + 5.0
    plant.sending = False
    n = len(plant.velocities)
    plant.run(2.0)
    lifted = min(plant.velocities[n:]) < -1e-4
    reasons = {r for _, st, rs in plant.states[n:] for r in rs}
    assert ("rig_clock:jump" in reasons) is clock_fault
    assert lifted is not clock_fault


def test_a_rig_asking_for_lock_step_cannot_stretch_the_watchdog_on_a_rig_gateway() -> None:
    """RIG_CLOCK ``lockstep`` = 1 with a slow clock: the default config does not honour lock-step,
    so the own-time watchdog still stops the hoist (only ``[lockstep] allowed`` trusts the rig's pace)."""
    plant = healthy_plant()
    frames = plant.frames

    def lockstep_frames() -> dict[str, dict[str, float]]:
        f = frames()
        f["RIG_CLOCK"] = {**f["RIG_CLOCK"], "lockstep": 1.0}
        return f

    plant.frames = lockstep_frames  # type: ignore[method-assign]
    t0, t_fault = plant.t_s, plant.mono_s
    plant.clock = lambda t: t0 + 0.1 * (t - t0) + 100.0
    plant.sending = False
    plant.run(2.0)
    assert not plant.core.cfg.lockstep.allowed
    assert plant.first("watchdog") - t_fault <= WATCHDOG_S
    plant.check_stopped_in_time(t_fault, WATCHDOG_S)
