"""Constraint logic unit cases: a-priori limits, predictive gate (Eq. 11/16), reactive PI with both reset modes."""

from __future__ import annotations

import math

import pytest

from controller.constraints import AprioriLimits, PredictiveGate, ReactivePI, ReactiveReset


def test_apriori_rejects_increase_near_upper_limit_only() -> None:
    limits = AprioriLimits(wob_max_kg=50.0, margin_wob_kg=1.0)
    # 46.5 + 2.5 + 1 = 50 >= 50: no increase, decreases allowed
    assert limits.allow_wob(46.5, 2.5, 0.01) == 0.0
    assert limits.allow_wob(46.5, 2.5, -0.01) == -0.01
    assert limits.allow_wob(40.0, 2.5, 0.01) == 0.01
    # a step that would overshoot is clipped to the margin: 46.4 + 2.5 + 1 + 0.1 = 50
    assert limits.allow_wob(46.4, 2.5, 0.5) == pytest.approx(0.1)


def test_apriori_rejects_decrease_near_lower_limit_and_clamps() -> None:
    limits = AprioriLimits(wob_min_kg=5.0, rpm_min=40.0, rpm_max=180.0)
    assert limits.allow_wob(7.0, 2.5, -0.1) == 0.0
    assert limits.clamp_wob(-3.0) == 5.0
    assert limits.clamp_rpm(200.0) == 180.0
    assert limits.allow_rpm(179.0, 2.0, 0.5) == 0.0


def test_apriori_rejects_inverted_limits() -> None:
    with pytest.raises(ValueError, match="min <= max"):
        AprioriLimits(wob_min_kg=10.0, wob_max_kg=5.0)


def test_predictive_gate_projection_and_direction() -> None:
    gate = PredictiveGate(torque_limit_nm=4.5, amplitude_kg=2.5, safety_factor=3.0)
    # T_avg + A*alpha*SF = 3.6 + 2.5*0.12*3 = 4.5 -> at the limit (>=)
    assert gate.projected_torque_nm(3.6, 0.12) == pytest.approx(4.5)
    assert gate.blocks(3.61, 0.12, wob_increase=True)
    assert not gate.blocks(3.61, 0.12, wob_increase=False)  # backing off is always allowed
    assert not gate.blocks(3.0, 0.12, wob_increase=True)


def test_predictive_gate_reference_blocks_both_directions_strictly() -> None:
    gate = PredictiveGate(10000.0, 200.0, 2.0, only_increases=False, strict=True)
    assert not gate.blocks(9200.0, 2.0)  # 9200 + 800 = 10000, not > 10000
    assert gate.blocks(9200.1, 2.0, wob_increase=False)


def test_predictive_gate_off_without_limit() -> None:
    assert not PredictiveGate(math.inf, 200.0, 2.0).blocks(1e9, 1e9)


def test_reactive_pi_resets_integral_after_recovery() -> None:
    pi = ReactivePI(torque_limit_nm=100.0, kp_kg_per_nm=0.5, ki_kg_per_nm_s=0.25)
    assert pi.update(110.0, 1.0) == pytest.approx(0.5 * 10 + 0.25 * 10 * 1.0)
    assert pi.update(104.0, 1.0) == pytest.approx(0.5 * 4 + 0.25 * 14 * 1.0)
    assert pi.active and pi.psi_nm == 14.0
    assert pi.update(99.0, 1.0) == 0.0
    assert not pi.active and pi.psi_nm == 0.0
    assert pi.update(102.0, 1.0) == pytest.approx(0.5 * 2 + 0.25 * 2)
    assert pi.activations == 2


def test_reactive_pi_never_reset_keeps_all_past_violations() -> None:
    pi = ReactivePI(100.0, 0.05, 0.001, ReactiveReset.NEVER, reference_arithmetic=True)
    pi.update(110.0, 1.0)
    assert pi.update(90.0, 1.0) == 0.0
    assert pi.psi_nm == 10.0
    assert pi.update(105.0, 1.0) == pytest.approx(0.05 * 5 + 0.001 * 15)


def test_reactive_pi_integral_scales_with_dt() -> None:
    pi = ReactivePI(4.5, 0.004, 0.01)
    assert pi.update(5.0, 0.02) == pytest.approx(0.004 * 0.5 + 0.01 * 0.5 * 0.02)


def test_reactive_pi_limit_boundary_text_vs_reference() -> None:
    assert ReactivePI(100.0, 1.0, 0.0).update(100.0, 1.0) == 0.0  # e = 0 but active (>=)
    assert ReactivePI(100.0, 1.0, 0.0).update(100.0, 1.0) == 0.0
    text = ReactivePI(100.0, 1.0, 0.0)
    text.update(100.0, 1.0)
    ref = ReactivePI(100.0, 1.0, 0.0, reference_arithmetic=True)
    ref.update(100.0, 1.0)
    assert text.active and not ref.active
