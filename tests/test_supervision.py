"""The controller's gateway supervision (controller.supervision): pure, hand-stepped timestamps."""

from __future__ import annotations

import pytest

from controller.program_types import Phase
from controller.supervision import (
    NO_MEASUREMENTS,
    NOTHING,
    STATE_STALE,
    TOKEN_GONE,
    Action,
    GatewaySupervisor,
    Verdict,
)

DRILLING = Phase.OPTIMIZE


def ready_supervisor(now_s: float = 10.0, **kw: float) -> GatewaySupervisor:
    sup = GatewaySupervisor(state_timeout_s=2.0, meas_timeout_s=1.0, **kw)  # type: ignore[arg-type]
    assert sup.token(True, Phase.WAIT_GATEWAY) == NOTHING
    assert sup.gateway_state(True, "", now_s, Phase.WAIT_GATEWAY) == NOTHING
    sup.measurement(now_s)
    return sup


def test_start_needs_token_healthy_state_and_measurements() -> None:
    sup = GatewaySupervisor(state_timeout_s=2.0, meas_timeout_s=1.0)
    assert sup.tick(0.0, Phase.WAIT_GATEWAY, False) == NOTHING
    sup.token(True, Phase.WAIT_GATEWAY)
    assert sup.tick(0.1, Phase.WAIT_GATEWAY, False) == NOTHING  # no state yet
    sup.gateway_state(True, "", 0.2, Phase.WAIT_GATEWAY)
    assert sup.tick(0.3, Phase.WAIT_GATEWAY, False) == NOTHING  # no measurement yet
    sup.measurement(0.4)
    assert sup.tick(0.5, Phase.WAIT_START, False) == NOTHING  # never starts a program nobody started
    assert sup.tick(0.5, Phase.WAIT_GATEWAY, False).action is Action.START


def test_measurements_must_be_fresh_to_start() -> None:
    sup = ready_supervisor(now_s=10.0)
    assert sup.tick(11.0, Phase.WAIT_GATEWAY, False).action is Action.START  # exactly meas_timeout_s old
    assert sup.tick(11.01, Phase.WAIT_GATEWAY, False) == NOTHING


@pytest.mark.parametrize("phase", [Phase.TARE, Phase.TAG_BOTTOM, Phase.RAMP_RPM, DRILLING, Phase.PULL_OFF,
                                   Phase.STOP_ROTATION])
def test_every_loss_halts_a_commanding_program(phase: Phase) -> None:
    sup = ready_supervisor()
    assert sup.token(False, phase) == Verdict(Action.HALT, TOKEN_GONE)
    sup = ready_supervisor()
    verdict = sup.gateway_state(False, "gateway state SAFE_STOP", 10.5, phase)
    assert verdict.action is Action.HALT and verdict.reason == "gateway state SAFE_STOP"
    sup = ready_supervisor()
    sup.measurement(12.0)
    assert sup.tick(12.0, phase, False) == NOTHING  # state exactly 2.0 s old: still fresh
    verdict = sup.tick(12.01, phase, False)
    assert verdict.action is Action.HALT and verdict.reason == STATE_STALE and not sup.healthy
    sup = ready_supervisor()
    assert sup.tick(11.0, phase, False) == NOTHING
    verdict = sup.tick(11.01, phase, False)
    assert verdict.action is Action.HALT and verdict.reason == NO_MEASUREMENTS


@pytest.mark.parametrize("phase", [Phase.WAIT_START, Phase.WAIT_GATEWAY, Phase.HALTED, Phase.DONE])
def test_losses_in_silent_phases_halt_nothing(phase: Phase) -> None:
    sup = ready_supervisor()
    assert sup.token(False, phase) == NOTHING
    assert sup.gateway_state(False, "gateway state ESTOP", 10.5, phase) == NOTHING
    assert sup.tick(30.0, phase, False) == NOTHING  # stale state and no meas for 20 s


def test_resumes_after_a_loss_at_most_max_resumes_times() -> None:
    sup = ready_supervisor(max_resumes=2)
    assert sup.tick(10.1, Phase.WAIT_GATEWAY, False).action is Action.START
    now = 10.2
    for n in (1, 2):
        assert sup.gateway_state(False, "gateway state ESTOP", now, DRILLING).action is Action.HALT
        assert sup.tick(now + 0.1, Phase.HALTED, False) == NOTHING  # still unhealthy
        sup.gateway_state(True, "", now + 0.2, Phase.HALTED)
        sup.measurement(now + 0.2)
        verdict = sup.tick(now + 0.3, Phase.HALTED, False)
        assert verdict.action is Action.RESUME and sup.resumes == n
        assert sup.tick(now + 0.4, Phase.HALTED, False) == NOTHING  # one resume per loss
        now += 1.0
    sup.gateway_state(False, "gateway state ESTOP", now, DRILLING)
    sup.gateway_state(True, "", now + 0.2, Phase.HALTED)
    sup.measurement(now + 0.2)
    assert sup.tick(now + 0.3, Phase.HALTED, False) == NOTHING and sup.resumes == 2
    assert sup.gave_up(Phase.HALTED) and not sup.gave_up(Phase.DONE)


def test_no_resume_while_stopping_or_without_a_loss() -> None:
    sup = ready_supervisor()
    assert sup.tick(10.1, Phase.WAIT_GATEWAY, False).action is Action.START
    # Halted by the program itself (a stall, an e-stop in meas) with the gateway healthy: no resume.
    assert sup.tick(10.2, Phase.HALTED, False) == NOTHING
    sup.token(False, DRILLING)
    sup.token(True, Phase.HALTED)
    assert sup.tick(10.3, Phase.HALTED, True) == NOTHING  # a stop was requested
    assert sup.tick(10.4, Phase.HALTED, False).action is Action.RESUME
