"""INTERLOCKS supervised like the drive status frames, reset needs a fresh released e-stop, LOADCELL overload.

Pure and fixed-step: the control core on the spring plant of ``tests/core_plant.py``.
"""

from __future__ import annotations

from core_plant import STEP_S, CorePlant

from gateway.commands import CommandKind, RejectReason
from gateway.config import GatewayConfig

CFG = GatewayConfig()
STATUS_TIMEOUT_S = CFG.timeouts.status_timeout_s


def lowering(plant: CorePlant, steps: int, v_m_s: float = 0.001) -> None:
    """A live controller: a fresh lowering command every 5 steps (100 ms)."""
    for i in range(steps):
        if i % 5 == 0:
            plant.velocity(v_m_s)
        plant.step()


def test_interlock_silence_safe_stops_and_the_hoist_stays_still() -> None:
    plant = CorePlant(seed=1, rock_top_m=1.2)  # off bottom: a lowering hoist in the air
    lowering(plant, 50)
    assert plant.state == "ACTIVE" and plant.vel_m_s > 0.0009
    plant.silent.add("INTERLOCKS")  # the rig I/O node died; the drives still report
    t_cut = plant.t_s
    for _ in range(20):
        if plant.state == "SAFE_STOP":
            break
        plant.velocity(0.001)  # the controller keeps commanding down
        plant.step()
    assert plant.state == "SAFE_STOP", plant.core.decision
    assert plant.t_s - t_cut <= STATUS_TIMEOUT_S + 2 * STEP_S
    assert "status_timeout:INTERLOCKS" in plant.core.decision.reasons
    pos_stop = plant.pos_m
    for i in range(250):  # 5 s: commands rejected, hoist still, no lift-off with the e-stop unknown
        if i % 5 == 0:
            assert plant.velocity(0.001).reason is RejectReason.NOT_READY
        plant.step()
        assert abs(plant.vel_m_s) < 1e-6 or plant.t_s - t_cut < STATUS_TIMEOUT_S + CFG.safe_stop.halt_s
    assert abs(plant.pos_m - pos_stop) < 2e-5  # < 0.02 mm (the hoist's velocity lag when it stopped)
    assert plant.state == "SAFE_STOP" and "status_timeout:INTERLOCKS" in plant.core.decision.reasons
    plant.silent.clear()  # the node is back: the safe stop finishes, then IDLE
    plant.step(40)
    assert plant.state == "IDLE"


def test_interlocks_never_seen_is_a_safe_stop() -> None:
    plant = CorePlant(seed=2, rock_top_m=1.2)
    plant.silent.add("INTERLOCKS")
    plant.step(10)
    assert plant.state == "SAFE_STOP" and "status_timeout:INTERLOCKS" in plant.core.decision.reasons
    assert plant.velocity(0.001).reason is RejectReason.NOT_READY


def test_reset_needs_a_fresh_interlocks_frame_with_the_estop_released() -> None:
    plant = CorePlant(seed=3, rock_top_m=1.2)
    plant.step(10)
    plant.command(CommandKind.ESTOP, active=True)
    plant.step(2)
    assert plant.state == "ESTOP"
    plant.silent.add("INTERLOCKS")
    plant.step(10)
    plant.command(CommandKind.RESET)
    assert plant.state == "ESTOP"  # e-stop input unknown: the reset is refused
    assert plant.core.health.resets_refused["interlocks_unknown"] == 1
    plant.silent.clear()
    plant.estop = True  # fresh frame, but the e-stop button is pressed
    plant.step(2)
    plant.command(CommandKind.RESET)
    assert plant.state == "ESTOP" and plant.core.health.resets_refused["estop_pressed"] == 1
    plant.estop = False
    plant.step(2)
    plant.command(CommandKind.RESET)
    assert plant.state == "IDLE"


def test_loadcell_overload_safe_stops_with_its_reason() -> None:
    plant = CorePlant(seed=4, rock_top_m=1.2)
    lowering(plant, 20)
    assert plant.state == "ACTIVE"
    plant.overload = True
    plant.step(1)
    assert plant.state == "SAFE_STOP" and "loadcell:overload" in plant.core.decision.reasons
    plant.step(200)
    assert plant.state == "SAFE_STOP"  # a persistent condition: no IDLE while the cell is overloaded
    plant.overload = False
    plant.step(40)
    assert plant.state == "IDLE"
