"""Full-scale rig (Articles 1-2): bit law fitted to the reported points, string compliance, autodriller, noise."""

from __future__ import annotations

import numpy as np
import pytest

from simrig.fullscale import (
    ARTICLE1_LAW,
    ARTICLE1_NOISE,
    ARTICLE2_LAW,
    ARTICLE2_NOISE,
    G_M_S2,
    FullScaleConfig,
    FullScaleRig,
    SensorNoise,
    with_noise,
)


@pytest.mark.parametrize(
    ("wob_kg", "rop_m_h"), [(2000.0, 23.0), (4300.0, 41.0), (4700.0, 43.0)]
)
def test_article1_law_reported_points(wob_kg: float, rop_m_h: float) -> None:
    assert ARTICLE1_LAW.rop_m_h(wob_kg, 150.0) == pytest.approx(rop_m_h, abs=0.3)


def test_article1_j_optimum_and_slope() -> None:
    """Optimum of J = ROP - 0.005*WOB at 4700 kg: there ROP rises 5 m/h per 1000 kg."""
    assert ARTICLE1_LAW.j_optimum_kg(150.0, 0.005) == pytest.approx(4700.0, abs=15.0)
    slope = (ARTICLE1_LAW.rop_m_h(4710.0, 150.0) - ARTICLE1_LAW.rop_m_h(4690.0, 150.0)) / 20.0
    assert slope == pytest.approx(0.005, rel=0.02)


@pytest.mark.parametrize(
    ("wob_kg", "rop_m_h"), [(7000.0, 30.0), (10000.0, 54.0), (12000.0, 64.5), (15000.0, 69.0), (8900.0, 46.0)]
)
def test_article2_law_reported_points(wob_kg: float, rop_m_h: float) -> None:
    assert ARTICLE2_LAW.rop_m_h(wob_kg, 100.0) == pytest.approx(rop_m_h, abs=1.5)


def test_article2_founder_point_is_the_j_optimum() -> None:
    assert ARTICLE2_LAW.j_optimum_kg(100.0, 0.0035) == pytest.approx(12000.0, abs=15.0)


def test_article2_torque_gate_lands_near_8900_kg() -> None:
    """Sim 3: the predictive gate (A = 500 kg, SF = 3) stops at T_avg + 1500*dT/dWOB = 6000 N·m near 8900 kg."""
    law = ARTICLE2_LAW
    stop_kg = (6000.0 - law.torque_off_bottom_nm) / law.torque_per_kg_nm - 1500.0
    assert stop_kg == pytest.approx(8900.0, abs=100.0)


def test_rop_scales_with_rpm_like_depth_of_cut() -> None:
    for wob in (3000.0, 5000.0):  # below and above the founder threshold
        assert ARTICLE1_LAW.rop_m_h(wob, 75.0) == pytest.approx(ARTICLE1_LAW.rop_m_h(wob, 150.0) / 2.0, rel=1e-12)
    assert ARTICLE1_LAW.rop_m_h(5000.0, 0.0) == 0.0


def test_founder_layer_flattens_the_curve() -> None:
    law = ARTICLE2_LAW
    lin = law.efficient_rop_m_h(15000.0, 100.0)
    assert law.rop_m_h(15000.0, 100.0) < lin - 15.0
    assert law.rop_m_h(9000.0, 100.0) == law.efficient_rop_m_h(9000.0, 100.0)  # below the threshold


def _drill(rig: FullScaleRig, wob_sp: float, rpm: float, seconds: float, dt: float = 0.1) -> list:
    return [rig.step(wob_sp, rpm, dt) for _ in range(int(round(seconds / dt)))]


def test_wob_is_the_string_stretch_over_its_compliance() -> None:
    rig = FullScaleRig(FullScaleConfig(noise=SensorNoise()), np.random.default_rng(0))
    _drill(rig, 8000.0, 100.0, 200.0)
    s = rig.state
    assert rig.true_wob_kg() == pytest.approx((s.x_block_m - s.x_bit_m) / rig.config.compliance_m_per_n / G_M_S2)
    assert (s.x_block_m - s.x_bit_m) == pytest.approx(8000.0 * G_M_S2 * 3.3e-6, rel=0.02)  # ≈ 0.26 m of stretch


def test_autodriller_reaches_the_setpoint_through_noisy_wob() -> None:
    rig = FullScaleRig(FullScaleConfig(), np.random.default_rng(1))  # Article 2 noise: 1000 kg std on WOB
    samples = _drill(rig, 9000.0, 100.0, 400.0)
    true = np.array([m.wob_true_kg for m in samples[-1500:]])
    assert true.mean() == pytest.approx(9000.0, abs=100.0)
    assert true.std() < 200.0  # the PI loop filters most of the 1000 kg measurement noise
    rop = np.array([m.rop_true_m_h for m in samples[-1500:]])
    assert rop.mean() == pytest.approx(ARTICLE2_LAW.rop_m_h(9000.0, 100.0), abs=2.0)


def test_block_follows_bit_plus_stretch_change() -> None:
    """ROP from block motion is biased while the WOB changes (Article 2 §4.3): block speed > ROP on a WOB rise."""
    rig = FullScaleRig(FullScaleConfig(noise=SensorNoise()), np.random.default_rng(0))
    _drill(rig, 6000.0, 100.0, 300.0)
    x0, b0 = rig.state.x_block_m, rig.state.x_bit_m
    _drill(rig, 7000.0, 100.0, 60.0)
    assert (rig.state.x_block_m - x0) > (rig.state.x_bit_m - b0)


@pytest.mark.parametrize(("noise", "n_wob", "n_t", "n_h"), [(ARTICLE1_NOISE, 0.0, 167.0, 0.01),
                                                          (ARTICLE2_NOISE, 1000.0, 333.0, 0.01)])
def test_sensor_noise_levels_of_table_2(noise: SensorNoise, n_wob: float, n_t: float, n_h: float) -> None:
    cfg = with_noise(FullScaleConfig(law=ARTICLE2_LAW), noise)
    rig = FullScaleRig(cfg, np.random.default_rng(7))
    ms = _drill(rig, 8000.0, 100.0, 600.0)[-3000:]
    err_t = np.array([m.torque_nm - m.torque_true_nm for m in ms])
    err_w = np.array([m.wob_kg - m.wob_true_kg for m in ms])
    assert err_t.std() == pytest.approx(n_t, rel=0.08)
    assert err_w.std() == pytest.approx(n_wob, rel=0.08, abs=1e-9)
    pos = np.array([m.block_pos_m for m in ms])
    assert np.diff(pos).std() / np.sqrt(2) == pytest.approx(n_h, rel=0.1)


def test_seeded_rng_makes_runs_repeatable() -> None:
    a = _drill(FullScaleRig(FullScaleConfig(), np.random.default_rng(3)), 5000.0, 100.0, 20.0)
    b = _drill(FullScaleRig(FullScaleConfig(), np.random.default_rng(3)), 5000.0, 100.0, 20.0)
    c = _drill(FullScaleRig(FullScaleConfig(), np.random.default_rng(4)), 5000.0, 100.0, 20.0)
    assert a == b and a != c


def test_bit_never_runs_ahead_of_a_slack_string() -> None:
    rig = FullScaleRig(FullScaleConfig(noise=SensorNoise()), np.random.default_rng(0))
    _drill(rig, 8000.0, 100.0, 200.0)
    ms = _drill(rig, 0.0, 100.0, 300.0)  # lift off: WOB setpoint 0
    assert ms[-1].wob_true_kg == 0.0
    assert ms[-1].rop_true_m_h == 0.0
    assert ms[-1].bit_depth_m == ms[-1000].bit_depth_m  # the bit stopped once the string went slack
