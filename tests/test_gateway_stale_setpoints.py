"""No old command acts later: an IDLE-stored top-drive setpoint ages out; nothing sent before a stop is
replayed after it, even within its TTL (pure, fixed step, the spring plant of ``tests/core_plant.py``)."""

from __future__ import annotations

from core_plant import STEP_S, CorePlant

from gateway.commands import CommandKind, RejectReason
from gateway.config import GatewayConfig
from gateway.contract.payloads import HoistCommand, HoistMode, TopdriveCommand

CFG = GatewayConfig()
TTL_S = CFG.timeouts.command_ttl_s


def test_a_topdrive_setpoint_stored_in_idle_ages_out() -> None:
    plant = CorePlant(seed=1, rock_top_m=1.2)
    plant.step(10)
    assert plant.state == "IDLE"
    assert plant.command(CommandKind.TOPDRIVE, rpm=200.0).accepted  # stored, top drive held at 0
    plant.step(round(2 * TTL_S / STEP_S))  # nobody starts the hoist for twice the TTL
    assert plant.hold().accepted and plant.state == "ACTIVE"
    for i in range(50):
        if i % 5 == 0:
            plant.hold()
        plant.step()
    assert plant.core.rpm_out == 0.0, "an aged top-drive setpoint from IDLE was applied"
    assert plant.core.health.commands_expired["topdrive"] == 1
    # a fresh one is applied (the rule does not just block the top drive)
    assert plant.command(CommandKind.TOPDRIVE, rpm=200.0).accepted
    for i in range(50):
        if i % 5 == 0:
            plant.hold()
        plant.step()
    assert plant.core.rpm_out > 50.0


def test_a_command_sent_before_an_estop_is_not_replayed_after_the_reset() -> None:
    plant = CorePlant(seed=2, rock_top_m=1.2)
    plant.step(10)
    t = plant.core.rig_time_s
    captured = HoistCommand(HoistMode.VELOCITY, 7, t, velocity_m_s=0.002).to_payload()  # a recorded command
    captured_td = TopdriveCommand(150.0, 7, t).to_payload()
    assert plant.core.on_command(CommandKind.HOIST, captured, plant.mono_s).accepted and plant.state == "ACTIVE"
    plant.step(1)
    plant.command(CommandKind.ESTOP, active=True)
    plant.step(1)
    plant.command(CommandKind.RESET)
    assert plant.state == "IDLE"
    assert plant.core.rig_time_s - t < TTL_S  # still inside its TTL: age alone does not reject it
    replay = plant.core.on_command(CommandKind.HOIST, captured, plant.mono_s)
    assert replay.reason is RejectReason.STALE and "before the stop" in replay.message
    assert plant.core.on_command(CommandKind.TOPDRIVE, captured_td, plant.mono_s).reason is RejectReason.STALE
    assert plant.state == "IDLE"
    plant.step(5)
    assert abs(plant.vel_m_s) < 1e-9 and plant.core.rpm_target == 0.0
    assert plant.velocity(0.001).accepted and plant.state == "ACTIVE"  # a fresh command still works
