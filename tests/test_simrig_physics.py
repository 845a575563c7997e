"""simrig physics: bit-rock law, founder layer, formations and the LabRig plant (fixed steps, no I/O)."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.contract.errors import ConfigError
from simrig.bitrock import CM_MIN_TO_M_S, CONCRETE_A, CONCRETE_B, M_S_TO_CM_MIN
from simrig.demo import WobHold, drill_off
from simrig.drive import DriveState, HoistFault, TopdriveFault
from simrig.formations import by_name, concrete_a, concrete_b, layered
from simrig.founder import founder_rop, founder_rop_m_s
from simrig.plant import LabRig, LabRigConfig

DT = 0.02


def run(rig: LabRig, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        rig.step(DT)


def drilling_rig(formation=None, rng: np.random.Generator | int = 7, **overrides: float) -> LabRig:
    cfg = LabRigConfig(formation=formation if formation is not None else concrete_a(), **overrides)
    rig = LabRig(cfg, rng=rng)
    rig.enable_hoist(True)
    rig.enable_topdrive(True)
    rig.set_rpm(200.0)
    return rig


# --- bit-rock law ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("rock", "wob_kg", "rop_cm_min"),
    [(CONCRETE_A, 15.0, 3.0), (CONCRETE_A, 28.0, 7.0), (CONCRETE_A, 40.0, 13.0),
     (CONCRETE_B, 28.0, 2.0), (CONCRETE_B, 42.0, 4.0), (CONCRETE_A, 0.0, 0.0), (CONCRETE_B, -5.0, 0.0)],
)
def test_bitrock_matches_the_lab_points_at_200_rpm(rock, wob_kg: float, rop_cm_min: float) -> None:
    assert rock.rop_cm_min(wob_kg, 200.0) == pytest.approx(rop_cm_min, abs=1e-9)
    assert rock.rop_m_s(wob_kg, 200.0) == pytest.approx(rop_cm_min * CM_MIN_TO_M_S)


def test_bitrock_phases_kink_and_rpm_scaling() -> None:
    assert CONCRETE_A.kink_wob_kg == pytest.approx(70.0 / 3.0)
    assert CONCRETE_B.kink_wob_kg == 34.0
    # B is weakly responsive in phase I, steeper in phase II
    assert CONCRETE_B.rop_cm_min(20.0, 200) - CONCRETE_B.rop_cm_min(10.0, 200) < 1.0
    assert CONCRETE_B.rop_cm_min(44.0, 200) - CONCRETE_B.rop_cm_min(36.0, 200) > 1.5
    assert CONCRETE_A.rop_cm_min(30.0, 300.0) == pytest.approx(1.5 * CONCRETE_A.rop_cm_min(30.0, 200.0))
    assert CONCRETE_A.rop_cm_min(30.0, 0.0) == 0.0
    assert CONCRETE_A.rop_cm_min(30.0, -200.0) == 0.0
    assert CONCRETE_A.wob_for_rop_kg(7.0, 200.0) == pytest.approx(28.0)
    assert CONCRETE_B.wob_for_rop_kg(1.0, 200.0) == pytest.approx(14.0)


def test_torque_is_7_2_nm_at_50_kg_and_proportional_to_wob() -> None:
    for rock in (CONCRETE_A, CONCRETE_B):
        assert rock.torque_nm(50.0, 200.0) == pytest.approx(7.2)
        assert rock.torque_nm(25.0, 200.0) - rock.friction_nm == pytest.approx((7.2 - rock.friction_nm) / 2)
        assert rock.torque_nm(0.0, 200.0) == pytest.approx(rock.friction_nm)
        assert rock.torque_nm(20.0, -100.0) == pytest.approx(-rock.torque_nm(20.0, 100.0))


# --- founder layer ---------------------------------------------------------------------------
def test_founder_eq17_in_cm_per_min() -> None:
    assert founder_rop(5.0) == 5.0
    assert founder_rop(7.0) == 7.0
    assert founder_rop(13.0) == pytest.approx(13.0 - 0.35 * 6.0**1.5)  # ≈ 7.86: "approximately 8 cm/min"
    assert founder_rop(13.0) == pytest.approx(7.857, abs=1e-3)
    assert founder_rop(100.0) == 0.0  # clipped, never negative
    peak = max(founder_rop(7.0 + i / 100) for i in range(1000))
    assert peak == pytest.approx(8.21, abs=0.01)


def test_founder_m_s_converts_units_before_the_power() -> None:
    rop_m_s = 13.0 * CM_MIN_TO_M_S
    assert founder_rop_m_s(rop_m_s) * M_S_TO_CM_MIN == pytest.approx(founder_rop(13.0))
    # applying the formula to m/s directly would leave the ROP essentially unchanged
    assert founder_rop_m_s(rop_m_s) < 0.65 * rop_m_s


# --- formations ------------------------------------------------------------------------------
def test_formation_presets() -> None:
    ab = layered()
    assert ab.height_m == pytest.approx(0.6)
    assert ab.boundaries_m == pytest.approx((0.2, 0.6))
    assert ab.layer_at(0.0).rock is CONCRETE_A
    assert ab.layer_at(0.199).rock is CONCRETE_A
    assert ab.layer_at(0.2).rock is CONCRETE_B
    assert ab.layer_at(0.601) is None
    assert concrete_a().layer_at(0.5).rock is CONCRETE_A and concrete_b().layer_at(0.5).rock is CONCRETE_B
    assert by_name("ab").name == "AB" and by_name("A").layers[0].founder
    assert not any(layer.founder for layer in ab.with_founder(False).layers)
    with pytest.raises(ConfigError, match='Unknown formation "C"'):
        by_name("C")


# --- plant -----------------------------------------------------------------------------------
def test_off_bottom_above_the_rock() -> None:
    rig = drilling_rig()
    run(rig, 1.0)
    s = rig.state
    assert not s.on_bottom and s.wob_kg == 0.0 and s.rop_m_s == 0.0
    assert s.bit_depth_m == pytest.approx(-0.05)
    assert s.torque_true_nm == pytest.approx(CONCRETE_A.friction_nm)


def test_wob_builds_at_k_times_block_velocity_without_rotation() -> None:
    rig = drilling_rig()
    rig.set_rpm(0.0)
    rig.set_hoist_velocity(0.002)
    wob = []
    for _ in range(round(30.0 / DT)):
        rig.step(DT)
        wob.append(rig.state.wob_kg)
    first = next(i for i, w in enumerate(wob) if w > 0.0)
    slope_kg_s = (wob[first + 100] - wob[first]) / (100 * DT)
    assert first * DT == pytest.approx(0.05 / 0.002, abs=0.2)  # 5 cm above the rock at 2 mm/s
    assert slope_kg_s == pytest.approx(rig.config.stiffness_kg_m * 0.002, rel=1e-6)


@pytest.mark.parametrize(("formation", "founder", "v_cm_min", "wob_kg"),
                         [("A", False, 7.0, 28.0), ("A", False, 3.0, 15.0), ("B", False, 4.0, 42.0),
                          ("A", True, 8.0, None)])
def test_constant_speed_drill_on_settles_where_rop_equals_block_speed(formation, founder, v_cm_min, wob_kg) -> None:
    cfg = {"initial_block_pos_m": 0.85}
    rig = drilling_rig(by_name(formation).with_founder(founder), **cfg)
    rig.set_hoist_velocity(v_cm_min * CM_MIN_TO_M_S)
    run(rig, 40.0)
    ts, pos, wob = [], [], []
    for _ in range(round(20.0 / DT)):
        rig.step(DT)
        s = rig.state
        ts.append(s.t_s)
        pos.append(s.block_pos_m)
        wob.append(s.hookload_kg - rig.config.tare_kg)
    rop_cm_min = np.polyfit(ts, pos, 1)[0] * M_S_TO_CM_MIN
    assert rop_cm_min == pytest.approx(v_cm_min, abs=0.05)
    if wob_kg is None:  # founder: the rig drills v only where Eq. 17 of the raw ROP gives v
        lo, hi = 7.0, 10.6
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if founder_rop(mid) < v_cm_min else (lo, mid)
        wob_kg = CONCRETE_A.wob_for_rop_kg(lo, 200.0)
        assert wob_kg > CONCRETE_A.wob_for_rop_kg(v_cm_min, 200.0) + 1.5
    expected = wob_kg
    assert statistics.fmean(wob) == pytest.approx(expected, abs=0.5)


def test_drill_off_reproduces_concrete_a_and_b_curves_and_the_founder_layer() -> None:
    a = drill_off(concrete_a().with_founder(False), wob_steps_kg=(15.0, 28.0, 40.0))
    a_f = drill_off(concrete_a(), wob_steps_kg=(15.0, 28.0, 35.0, 40.0))
    b = drill_off(concrete_b(), wob_steps_kg=(28.0, 42.0))
    assert [p.rop_cm_min for p in a] == pytest.approx([3.0, 7.0, 13.0], abs=0.3)
    assert [p.wob_kg for p in a] == pytest.approx([15.0, 28.0, 40.0], abs=0.5)
    assert [p.rop_cm_min for p in a_f] == pytest.approx([3.0, 7.0, founder_rop(10.5), founder_rop(13.0)], abs=0.3)
    assert a_f[-1].rop_raw_cm_min == pytest.approx(13.0, abs=0.4)  # the rock would give 13, the rig drills ≈ 8
    assert [p.rop_cm_min for p in b] == pytest.approx([2.0, 4.0], abs=0.2)
    assert [p.torque_nm for p in a] == pytest.approx([CONCRETE_A.torque_nm(w, 200) for w in (15, 28, 40)], abs=0.1)
    assert not any(p.stall for p in a + a_f + b)


def test_founder_removes_the_equilibrium_above_8_2_cm_min() -> None:
    results = {}
    for founder in (False, True):
        rig = drilling_rig(concrete_a().with_founder(founder), initial_block_pos_m=0.85)
        rig.set_hoist_velocity(10.0 * CM_MIN_TO_M_S)
        run(rig, 30.0)
        results[founder] = rig.state
    assert results[False].wob_kg == pytest.approx(CONCRETE_A.wob_for_rop_kg(10.0, 200), abs=0.2)  # ≈ 34 kg
    assert not results[False].stall
    assert results[True].stall  # the bit cannot drill 10 cm/min: WOB climbs until the top drive stalls


def test_stall_above_7_2_nm_latches_until_reset() -> None:
    below = drill_off(concrete_a().with_founder(False), wob_steps_kg=(40.0, 48.0))
    above = drill_off(concrete_a().with_founder(False), wob_steps_kg=(40.0, 52.0))
    assert not below[-1].stall and below[-1].torque_nm == pytest.approx(6.92, abs=0.1)
    assert above[-1].stall

    rig = drilling_rig(initial_block_pos_m=0.85)
    rig.set_rpm(0.0)
    rig.set_hoist_velocity(0.001)
    for _ in range(round(200.0 / DT)):  # load the bit at standstill: no torque, no stall
        if rig.state.wob_kg >= 60.0:
            break
        rig.step(DT)
    assert rig.state.wob_kg >= 60.0
    rig.set_hoist_velocity(0.0)
    run(rig, 1.0)
    assert not rig.state.stall and rig.state.torque_true_nm == 0.0
    rig.set_rpm(200.0)  # 60 kg needs 8.4 N·m to turn: more than the motor has
    peak_rpm = 0.0
    for _ in range(round(1.0 / DT)):
        rig.step(DT)
        peak_rpm = max(peak_rpm, rig.state.rpm_true)
    s = rig.state
    assert s.stall and s.topdrive_state is DriveState.FAULT and s.topdrive_fault & TopdriveFault.STALL
    assert s.rpm_true < 1.0 and peak_rpm < 200.0
    rig.set_hoist_velocity(-0.01)  # pull off bottom; the fault stays latched
    run(rig, 2.0)
    assert rig.state.wob_kg == 0.0 and rig.state.stall
    rig.reset_topdrive()
    run(rig, 2.0)
    assert not rig.state.stall and rig.state.rpm_true == pytest.approx(200.0, abs=1.0)


def test_load_cell_reads_wob_plus_tare_with_fig6_noise() -> None:
    for tare_kg in (30.0, 42.5):
        rig = LabRig(LabRigConfig(tare_kg=tare_kg), rng=3)
        readings = []
        for _ in range(2000):
            rig.step(DT)
            readings.append(rig.state.hookload_kg)
        assert statistics.fmean(readings) == pytest.approx(tare_kg, abs=0.25)
        assert statistics.stdev(readings) == pytest.approx(3.0, rel=0.1)
        assert rig.state.wob_kg == 0.0


def test_hoist_velocity_loop_and_speed_limit() -> None:
    rig = drilling_rig(initial_block_pos_m=0.2)
    rig.set_hoist_velocity(0.01)
    rig.step(DT)
    assert rig.state.hoist_vel_m_s == pytest.approx(0.01 * (1 - math.exp(-DT / 0.05)))
    run(rig, 0.3)
    assert rig.state.hoist_vel_m_s == pytest.approx(0.01, rel=5e-3)
    rig.set_hoist_velocity(1.0)
    run(rig, 0.5)
    assert rig.state.hoist_vel_m_s == pytest.approx(0.06, rel=1e-3)
    rig.enable_hoist(False)  # quick stop: velocity 0 at once
    rig.step(DT)
    assert rig.state.hoist_vel_m_s == 0.0 and rig.state.hoist_state is DriveState.DISABLED


def test_travel_limits_stop_the_hoist_and_allow_moving_away() -> None:
    rig = drilling_rig(initial_block_pos_m=0.03)
    rig.set_hoist_velocity(-0.02)
    run(rig, 3.0)
    s = rig.state
    assert s.block_pos_true_m == 0.0 and s.upper_limit and s.hoist_vel_m_s == 0.0
    assert s.hoist_fault & HoistFault.UPPER_LIMIT and s.hoist_state is DriveState.ENABLED
    rig.set_hoist_velocity(0.02)
    run(rig, 1.0)
    assert rig.state.block_pos_true_m > 0.0 and not rig.state.upper_limit

    rig = drilling_rig(initial_block_pos_m=1.45, rock_top_m=2.0)  # rock out of reach
    rig.set_hoist_velocity(0.02)
    run(rig, 5.0)
    s = rig.state
    assert s.block_pos_true_m == pytest.approx(1.5) and s.lower_limit and s.hoist_fault & HoistFault.LOWER_LIMIT


def test_hoist_overload_latches_and_allows_pulling_up_after_reset() -> None:
    rig = drilling_rig(initial_block_pos_m=0.85)
    rig.set_rpm(0.0)
    rig.set_hoist_velocity(0.01)
    run(rig, 2.0)
    s = rig.state
    assert s.hoist_fault & HoistFault.OVERLOAD and s.hoist_state is DriveState.FAULT
    assert s.hoist_vel_m_s == 0.0 and s.wob_kg == pytest.approx(120.0, abs=5.0)
    rig.reset_hoist()
    rig.set_hoist_velocity(-0.01)
    run(rig, 1.0)
    assert rig.state.hoist_state is DriveState.ENABLED and rig.state.wob_kg == 0.0


def test_target_depth_when_the_bit_leaves_the_bottom_of_the_block() -> None:
    rig = drilling_rig(initial_block_pos_m=1.44, pilot_depth_m=0.59)
    rig.set_hoist_velocity(7.0 * CM_MIN_TO_M_S)
    flags = []
    for _ in range(round(30.0 / DT)):
        rig.step(DT)
        flags.append(rig.state.target_depth)
    s = rig.state
    assert not flags[0] and flags[-1]
    assert s.hole_depth_m == pytest.approx(0.6) and s.wob_kg == 0.0 and not s.on_bottom and s.layer == ""
    assert s.bit_depth_m > 0.6


def test_layered_formation_rop_drops_in_concrete_b() -> None:
    rig = drilling_rig(layered(), initial_block_pos_m=0.85 + 0.17, pilot_depth_m=0.17)
    hold = WobHold()
    seen = []
    for _ in range(round(90.0 / DT)):
        s = rig.state
        rig.set_hoist_velocity(hold.step(s.hookload_kg - rig.config.tare_kg, 28.0, DT))
        rig.step(DT)
        seen.append((rig.state.layer, rig.state.rop_m_s * M_S_TO_CM_MIN))
    assert seen[500][0] == "A" and seen[-1][0] == "B"
    rop_a = statistics.fmean(r for layer, r in seen[500:700] if layer == "A")
    rop_b = statistics.fmean(r for _, r in seen[-1000:])
    assert rop_a == pytest.approx(7.0, abs=0.5) and rop_b == pytest.approx(2.0, abs=0.3)


def test_estop_stops_both_axes_and_needs_release_and_reset() -> None:
    rig = drilling_rig(initial_block_pos_m=0.2)
    rig.set_hoist_velocity(0.01)
    run(rig, 3.0)
    rig.set_estop(True)
    rig.step(DT)
    s = rig.state
    assert s.estop and s.hoist_vel_m_s == 0.0
    assert s.hoist_state is DriveState.ESTOP and s.topdrive_state is DriveState.ESTOP
    run(rig, 0.06)
    assert rig.state.rpm_true == 0.0
    rig.reset_faults()  # pressed: reset does not clear it
    rig.set_estop(False)
    run(rig, 1.0)
    assert rig.state.hoist_state is DriveState.ESTOP and rig.state.hoist_vel_m_s == 0.0
    rig.reset_faults()
    run(rig, 1.0)
    s = rig.state
    assert s.hoist_state is DriveState.ENABLED and s.topdrive_state is DriveState.ENABLED
    assert s.hoist_vel_m_s == pytest.approx(0.01) and s.rpm_true > 100.0


def test_pump_flow_and_pressure() -> None:
    rig = LabRig(rng=1)
    rig.set_flow(10.0)
    rig.enable_pump(True)
    run(rig, 5.0)
    assert rig.state.flow_lpm == pytest.approx(10.0, abs=0.3)
    assert rig.state.pressure_bar == pytest.approx(2.0, abs=0.1)


def test_same_seed_same_run_other_seed_other_noise() -> None:
    def trace(rng) -> list[tuple[float, float, float]]:
        rig = drilling_rig(rng=rng)
        rig.set_hoist_velocity(0.002)
        out = []
        for _ in range(2000):
            rig.step(DT)
            s = rig.state
            out.append((s.hookload_kg, s.block_pos_m, s.torque_nm))
        return out

    assert trace(11) == trace(11)
    assert trace(11) == trace(np.random.default_rng(11))
    assert trace(11) != trace(12)


def test_seeded_constructor_is_deterministic() -> None:
    a, b = LabRig(rng=5), LabRig(rng=np.random.default_rng(5))
    run(a, 2.0)
    run(b, 2.0)
    assert a.state == b.state


def test_bad_config_and_dt_rejected() -> None:
    with pytest.raises(ConfigError, match="stiffness_kg_m"):
        LabRigConfig(stiffness_kg_m=0.0)
    with pytest.raises(ConfigError, match="initial_block_pos_m"):
        LabRigConfig(initial_block_pos_m=2.0)
    with pytest.raises(ConfigError, match="pilot_depth_m"):
        LabRigConfig(pilot_depth_m=0.6)
    with pytest.raises(ConfigError, match="dt_s"):
        LabRig().step(0.0)
    rig = LabRig()
    for setter in (rig.set_hoist_velocity, rig.set_rpm, rig.set_flow):
        with pytest.raises(ConfigError, match="must be finite"):
            setter(float("nan"))
    run(rig, 0.1)
    assert rig.state.hoist_vel_m_s == 0.0 and math.isfinite(rig.state.block_pos_m)


_ACTIONS = st.one_of(
    st.tuples(st.just("v"), st.floats(-0.2, 0.2)),
    st.tuples(st.just("rpm"), st.floats(-1500.0, 1500.0)),
    st.tuples(st.just("flow"), st.floats(-5.0, 50.0)),
    st.tuples(st.sampled_from(["hoist", "topdrive", "pump", "estop"]), st.booleans()),
    st.tuples(st.sampled_from(["reset_hoist", "reset_topdrive", "timeout"]), st.none()),
    st.tuples(st.just("steps"), st.integers(1, 250)),
)


@settings(max_examples=60, deadline=None)
@given(actions=st.lists(_ACTIONS, min_size=1, max_size=40), formation=st.sampled_from(["A", "B", "AB"]))
def test_any_input_sequence_keeps_the_plant_physical(actions, formation: str) -> None:
    rig = LabRig(LabRigConfig(formation=by_name(formation), initial_block_pos_m=0.83), rng=0)
    prev_hole = rig.state.hole_depth_m
    for kind, value in actions:
        if kind == "v":
            rig.set_hoist_velocity(value)
        elif kind == "rpm":
            rig.set_rpm(value)
        elif kind == "flow":
            rig.set_flow(value)
        elif kind in ("hoist", "topdrive", "pump"):
            getattr(rig, f"enable_{kind}")(value)
        elif kind == "estop":
            rig.set_estop(value)
        elif kind == "timeout":
            rig.trip_comm_timeout(hoist=True, topdrive=True)
        elif kind.startswith("reset"):
            getattr(rig, kind)()
        else:
            for _ in range(value):
                rig.step(DT)
                s = rig.state
                assert 0.0 <= s.block_pos_true_m <= rig.config.travel_m
                assert s.wob_kg >= 0.0 and math.isfinite(s.hookload_kg) and math.isfinite(s.torque_nm)
                assert prev_hole <= s.hole_depth_m <= rig.config.formation.height_m
                assert abs(s.hoist_vel_m_s) <= rig.config.hoist_max_m_s + 1e-12
                assert abs(s.rpm_true) <= rig.config.max_rpm + 1e-9
                assert s.rop_m_s >= 0.0 and s.flow_lpm >= 0.0
                if s.hoist_state is not DriveState.ENABLED:
                    assert s.hoist_vel_m_s == 0.0  # only an enabled, fault-free hoist moves
                if s.estop:
                    assert s.hoist_state is DriveState.ESTOP and s.topdrive_state is DriveState.ESTOP
                prev_hole = s.hole_depth_m
