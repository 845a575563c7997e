"""Tare that cannot drift: repeated tares never hide more than max_tare_drift_kg of WOB (pure, fixed step)."""

from __future__ import annotations

from core_plant import CorePlant

from gateway.config import GatewayConfig

CFG = GatewayConfig()
LIM, LC = CFG.limits, CFG.loadcell


def settle(plant: CorePlant, steps: int) -> None:
    for i in range(steps):
        if i % 5 == 0:
            plant.hold()
        plant.step()


def test_tare_attack_lowering_in_small_steps_never_hides_wob() -> None:
    """The review's attack: a non-rotating bit lowered onto bottom in steps of about 1 kg of WOB, a
    tare after each. A patient attacker stands still long enough for every other rule. The true WOB
    (hook load - the configured frame weight) stays within max_wob_kg + max_tare_drift_kg."""
    plant = CorePlant(seed=11, block_pos_m=0.8499)  # 0.1 mm above the rock
    settle(plant, 60)
    accepted = refused = 0
    max_true_wob_kg = 0.0
    for _ in range(64):
        plant.velocity(0.0005)  # lower 0.05 mm (1 kg on the 20 kg/mm string)
        for _ in range(5):
            plant.step()
            max_true_wob_kg = max(max_true_wob_kg, plant.true_wob_kg)
        settle(plant, 78)  # stand still 1.56 s: longer than the tare's settle time
        max_true_wob_kg = max(max_true_wob_kg, plant.true_wob_kg)
        reply = plant.core.tare()
        if reply.ok:
            accepted += 1
        else:
            refused += 1
            assert reply.error.startswith(reply.reason)
        drift_kg = abs(plant.core.tare_kg - LC.tare_kg)
        assert drift_kg <= LC.max_tare_drift_kg + 1e-9, f"tare drifted {drift_kg:.2f} kg"
    assert max_true_wob_kg <= LIM.max_wob_kg + LC.max_tare_drift_kg, f"true WOB reached {max_true_wob_kg:.1f} kg"
    assert accepted >= 1 and refused >= 1
    counters = plant.core.health.snapshot()
    assert counters["tares"] == accepted and sum(counters["tare_refused"].values()) == refused
    assert counters["tare_refused"].get("hookload_band", 0) + counters["tare_refused"].get("on_bottom", 0) > 0
    assert max_true_wob_kg > LIM.max_wob_kg - 5.0  # the attack did push the bit to the WOB limit


def test_tare_refused_while_lowering_or_moving_and_accepted_when_still() -> None:
    plant = CorePlant(seed=2, rock_top_m=1.2)  # far off bottom
    settle(plant, 60)
    plant.velocity(0.001)
    plant.step(3)
    reply = plant.core.tare()
    assert not reply.ok and reply.reason in ("hoist_moving", "lowering")
    plant.velocity(0.001)
    plant.step(1)
    settle(plant, 10)  # stopped, but the bit was lowered less than the settle time ago
    reply = plant.core.tare()
    assert not reply.ok and reply.reason == "lowering", reply
    settle(plant, 80)
    reply = plant.core.tare()
    assert reply.ok, reply
    assert abs(reply.tare_kg - LC.tare_kg) < 1.0


def test_tare_refused_outside_the_band_of_the_frame_weight() -> None:
    plant = CorePlant(seed=3, frame_kg=LC.tare_kg + 5.0, rock_top_m=1.2)  # 5 kg unexplained load
    plant.core.tare_kg = LC.tare_kg + 4.0  # even if the current tare hides it (on_bottom false)
    settle(plant, 120)
    reply = plant.core.tare()
    assert not reply.ok and reply.reason == "hookload_band"
    assert "max_tare_drift_kg" in reply.error


def test_tare_refused_without_fresh_frames() -> None:
    plant = CorePlant(seed=4, rock_top_m=1.2)
    settle(plant, 60)
    plant.silent.add("HOIST_STATUS")
    plant.step(10)
    reply = plant.core.tare()
    assert not reply.ok and reply.reason == "no_hoist_status"
