"""Article 3 extended model: Detournay numbers of models.md, the penalty's exact form, the dynamic plant."""

from __future__ import annotations

import math

import pytest

from simrig.extended import (
    BIT_AREA_MM2,
    BIT_RADIUS_MM,
    FORMATION_A,
    FORMATION_B,
    G_M_S2,
    DysfunctionZone,
    ExtendedRig,
    ExtendedRigConfig,
    FormationSwitch,
    TorqueStep,
    ZoneSide,
    bit_response,
    smoothstep,
)


def test_bit_geometry() -> None:
    assert abs(BIT_RADIUS_MM - 155.575) < 1e-9
    assert abs(BIT_AREA_MM2 - 76037.79) < 0.01


@pytest.mark.parametrize(
    ("formation", "w_star_n_mm", "w_star_kg"),
    [(FORMATION_A, 168.0, 2664.0), (FORMATION_B, 140.0, 2220.0)],
)
def test_transition_wob(formation, w_star_n_mm: float, w_star_kg: float) -> None:
    rock = formation.rock
    assert rock.w_star_n_mm == pytest.approx(w_star_n_mm, rel=1e-12)
    assert rock.w_star_n_mm * BIT_RADIUS_MM / G_M_S2 == pytest.approx(w_star_kg, abs=1.0)


def test_table2_constants_formation_a() -> None:
    c1, c2, c3, c4 = FORMATION_A.rock.table2_constants()
    assert c1 == pytest.approx(1.4014e-6, rel=1e-4)
    assert c2 == pytest.approx(4.905e-6, rel=1e-4)
    assert c3 == pytest.approx(3.0531, rel=1e-4)
    assert c4 == pytest.approx(7.0071, rel=1e-4)


def test_table2_constants_formation_b_match_thesis_rounding() -> None:
    c1, c2, c3, c4 = FORMATION_B.rock.table2_constants()
    assert round(c1 * 1e6, 1) == 1.7
    assert round(c2 * 1e6, 1) == 5.9
    assert round(c3, 2) == 3.05
    assert round(c4, 2) == 7.01


@pytest.mark.parametrize("formation", [FORMATION_A, FORMATION_B])
def test_table2_law_equals_detournay_response(formation) -> None:
    """Eq. (1)-(2) of Article 3 with c1..c4 give the same ROP and torque as the scaled law."""
    c1, c2, c3, c4 = formation.rock.table2_constants()
    r_m = BIT_RADIUS_MM / 1000.0
    wob_star = formation.rock.w_star_n_mm * BIT_RADIUS_MM / G_M_S2
    for wob, rpm in [(1500.0, 60.0), (9000.0, 90.0)]:  # phase I and phase II, outside all zones
        out = bit_response(formation, wob, rpm)
        assert out.penalty == 0.0
        if wob <= wob_star:
            rop, torque = c1 * wob * rpm / r_m, c3 * r_m * wob
        else:
            rop = c2 * (wob - wob_star) * rpm / r_m + c1 * wob_star * rpm / r_m
            torque = c4 * r_m * (wob - wob_star) + c3 * r_m * wob_star
        assert out.rop_m_h == pytest.approx(rop, rel=1e-9)
        assert out.torque_nm == pytest.approx(torque, rel=1e-9)


def test_law_is_continuous_at_transition() -> None:
    rock = FORMATION_A.rock
    w = rock.w_star_n_mm
    assert rock.depth_of_cut_mm(w - 1e-9) == pytest.approx(rock.depth_of_cut_mm(w), abs=1e-9)
    assert rock.scaled_torque_n_mm(w - 1e-9) == pytest.approx(rock.scaled_torque_n_mm(w), abs=1e-6)


def test_thesis_backward_whirl_example() -> None:
    """Article 3 §2.2: at 150 rpm and 11,500 kg in A, ROP drops from ~45 to ~36 m/h."""
    out = bit_response(FORMATION_A, 11500.0, 150.0)
    rop_d = out.rop_m_h / (1.0 - out.penalty)
    assert rop_d == pytest.approx(45.0, abs=1.0)
    assert out.rop_m_h == pytest.approx(36.0, abs=0.5)


def test_thesis_sim1_start_point() -> None:
    """Article 3 Sim 1 starts at ~11.5 m/h and ~184 MPa (8000 kg, 60 rpm)."""
    out = bit_response(FORMATION_A, 8000.0, 60.0)
    assert out.rop_m_h == pytest.approx(11.5, abs=0.1)
    assert out.mse_mpa == pytest.approx(184.0, abs=0.5)


@pytest.mark.parametrize(
    ("formation", "wob_kg", "rpm", "mse_mpa"),
    [(FORMATION_A, 12900.0, 89.5, 180.0), (FORMATION_B, 12000.0, 109.0, 149.0)],
)
def test_mse_minimum_location(formation, wob_kg: float, rpm: float, mse_mpa: float) -> None:
    """A coarse grid search puts the MSE minimum where Article 3 says it is."""
    best = min(
        (bit_response(formation, w, r).mse_mpa, w, r)
        for w in range(10000, 16001, 100)
        for r in [x * 0.5 for x in range(140, 261)]
    )
    assert best[0] == pytest.approx(mse_mpa, abs=1.0)
    assert best[1] == pytest.approx(wob_kg, abs=200.0)
    assert best[2] == pytest.approx(rpm, abs=1.5)


def test_penalty_distance_uses_line_value_at_current_rpm() -> None:
    """The reference form: Wn' = b + a·Rn (not the foot of the perpendicular)."""
    zone = DysfunctionZone("backward whirl", -1.1, 1.135, 1.0, ZoneSide.ABOVE)
    wn, rn = 0.575, 0.75
    line = 1.135 - 1.1 * rn
    rn_foot = (wn + rn / -1.1 - 1.135) / (-1.1 + 1.0 / -1.1)
    assert zone.distance(wn, rn) == pytest.approx(math.hypot(wn - line, rn - rn_foot), rel=1e-12)
    perpendicular = abs(wn - line) / math.sqrt(1 + 1.1**2)
    assert zone.distance(wn, rn) != pytest.approx(perpendicular, rel=1e-3)


def test_penalty_inactive_side_is_zero() -> None:
    fw = FORMATION_A.zones[1]
    assert fw.side is ZoneSide.BELOW
    assert fw.distance(0.5, 0.5) == 0.0  # above the forward-whirl line
    assert fw.distance(0.05, 0.9) > 0.0


def test_zone_weights_combine_inside_one_smoothstep() -> None:
    """Two active zones: R = S(c1·L1 + c2·L2), not S(c1·L1) + S(c2·L2)."""
    wob, rpm = 16000.0, 100.0  # backward whirl and stick-slip overlap (Article 3 §2.2)
    wn, rn = wob / 20000.0, rpm / 200.0
    bw, _, ss = FORMATION_A.zones
    l_bw, l_ss = bw.distance(wn, rn), ss.distance(wn, rn)
    assert l_bw > 0 and l_ss > 0
    assert FORMATION_A.penalty(wob, rpm) == pytest.approx(smoothstep(1.0 * l_bw + 0.5 * l_ss))


@pytest.mark.parametrize(("x", "expected"), [(-1.0, 0.0), (0.0, 0.0), (0.5, 0.5), (1.0, 1.0), (3.0, 1.0)])
def test_smoothstep(x: float, expected: float) -> None:
    assert smoothstep(x) == pytest.approx(expected)


def test_torque_is_never_penalised() -> None:
    deep = bit_response(FORMATION_A, 13000.0, 160.0)
    assert deep.penalty > 0.3
    c1, c2, c3, c4 = FORMATION_A.rock.table2_constants()
    wob_star = FORMATION_A.rock.w_star_n_mm * BIT_RADIUS_MM / G_M_S2
    r_m = BIT_RADIUS_MM / 1000.0
    assert deep.torque_nm == pytest.approx(c4 * r_m * (13000.0 - wob_star) + c3 * r_m * wob_star)


def test_mse_includes_extra_torque() -> None:
    base = bit_response(FORMATION_A, 10000.0, 100.0)
    stepped = bit_response(FORMATION_A, 10000.0, 100.0, extra_torque_nm=1000.0)
    assert stepped.torque_nm == pytest.approx(base.torque_nm + 1000.0)
    assert stepped.rop_m_h == base.rop_m_h
    extra_mse = 1000.0 * 100.0 * 2 * math.pi / 60.0 * 3600.0 / (base.rop_m_h * BIT_AREA_MM2)
    assert stepped.mse_mpa == pytest.approx(base.mse_mpa + extra_mse)


def test_zero_wob_gives_infinite_mse_not_an_exception() -> None:
    out = bit_response(FORMATION_A, 0.0, 60.0)
    assert out.rop_m_h == 0.0
    assert math.isinf(out.mse_mpa)


def test_actuators_are_first_order_from_zero() -> None:
    rig = ExtendedRig()
    s = rig.step(8000.0, 60.0)
    assert (s.step_index, s.wob_kg, s.rpm) == (1, 2000.0, 20.0)
    s = rig.step(8000.0, 60.0)
    assert s.wob_kg == pytest.approx(2000.0 + 6000.0 / 4.0)
    assert s.rpm == pytest.approx(20.0 + 40.0 / 3.0)


def test_depth_integrates_rop() -> None:
    rig = ExtendedRig()
    total = 0.0
    for _ in range(50):
        s = rig.step(8000.0, 60.0)
        total += s.rop_m_h / 3600.0
    assert s.depth_m == pytest.approx(total)


def test_torque_step_from_given_index() -> None:
    rig = ExtendedRig(ExtendedRigConfig(torque_step=TorqueStep(from_step=3, torque_nm=1000.0)))
    torques = [rig.step(8000.0, 100.0).torque_nm for _ in range(4)]
    plain = ExtendedRig()
    ref = [plain.step(8000.0, 100.0).torque_nm for _ in range(4)]
    assert torques[:2] == ref[:2]
    assert torques[2] == pytest.approx(ref[2] + 1000.0)
    assert torques[3] == pytest.approx(ref[3] + 1000.0)


def test_formation_switches_on_previous_depth_once() -> None:
    cfg = ExtendedRigConfig(
        switches=(FormationSwitch(0.01, FORMATION_B), FormationSwitch(0.02, FORMATION_A)),
    )
    rig = ExtendedRig(cfg)
    seen = []
    for _ in range(200):
        before = rig.state.depth_m
        s = rig.step(13000.0, 90.0)
        seen.append((before, s.formation.name))
    first_b = next(k for k, (_, f) in enumerate(seen) if f == "B")
    assert seen[first_b][0] > 0.01 and seen[first_b - 1][0] <= 0.01
    back_to_a = next(k for k, (_, f) in enumerate(seen) if k > first_b and f == "A")
    assert seen[back_to_a][0] > 0.02
    assert all(f == "A" for _, f in seen[back_to_a:])  # each switch fires only once


def test_reset_restores_start() -> None:
    rig = ExtendedRig(ExtendedRigConfig(switches=(FormationSwitch(0.0, FORMATION_B),)))
    for _ in range(5):
        rig.step(9000.0, 80.0)
    rig.reset()
    assert (rig.state.wob_kg, rig.state.rpm, rig.state.depth_m, rig.state.formation) == (0.0, 0.0, 0.0, FORMATION_A)
