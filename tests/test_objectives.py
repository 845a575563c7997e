"""Objective functions against hand-computed values (Teale MSE, ROP-limit objective, ROP - mu*WOB, ROP/MSE)."""

from __future__ import annotations

import math

import pytest

from controller.objectives import (
    bit_area_mm2,
    mse_mpa,
    reference_rop_limit_mse,
    rop_limit_mse,
    rop_minus_mu_wob,
    rop_over_mse,
)

AREA = bit_area_mm2(12.25)


def test_bit_area_of_12_25_in_bit() -> None:
    assert bit_area_mm2(12.25) == pytest.approx(76037.79, abs=0.01)


def test_mse_hand_computed() -> None:
    # 10 t, 100 rpm, 10 kN*m, 30 m/h: 98100 N / A + T*omega*3600/(ROP*A)
    thrust = 10000 * 9.81 / 76037.79
    rotary = 10000 * (100 * 2 * math.pi / 60) * 3600 / (30 * 76037.79)
    assert mse_mpa(10000, 100, 10000, 30, AREA) == pytest.approx(thrust + rotary, rel=1e-7)
    assert thrust + rotary == pytest.approx(166.555, abs=1e-3)


def test_mse_equals_teale_eq6_in_si_units() -> None:
    """Eq. (6): g*WOB/(pi r^2) + 120*RPM*T/(r^2*ROP) with r in m and ROP in m/h gives Pa."""
    r_m = 12.25 * 0.0254 / 2
    eq6_pa = 9.81 * 9000 / (math.pi * r_m**2) + 120 * 90 * 8000 / (r_m**2 * 25.0)
    assert mse_mpa(9000, 90, 8000, 25.0, AREA) == pytest.approx(eq6_pa / 1e6, rel=1e-9)


def test_mse_undefined_without_rop() -> None:
    assert mse_mpa(1000, 60, 500, 0.0, AREA) == math.inf


def test_rop_limit_objective_below_and_above_limit() -> None:
    assert rop_limit_mse(150.0, 19.0, 20.0, 0.1) == 150.0
    # 25 m/h is 25 % above 20: J = MSE*(1 + 0.1*0.25)
    assert rop_limit_mse(150.0, 25.0, 20.0, 0.1) == pytest.approx(150.0 * 1.025)
    assert rop_limit_mse(150.0, 1e6, math.inf, 0.1) == 150.0


def test_reference_arithmetic_equals_rho_0_1() -> None:
    for rop in (5.0, 20.0, 21.3, 40.0):
        assert reference_rop_limit_mse(170.0, rop, 20.0) == pytest.approx(
            rop_limit_mse(170.0, rop, 20.0, 0.1), rel=1e-15
        )
    assert reference_rop_limit_mse(170.0, 30.0, math.inf) == 170.0


def test_rop_minus_mu_wob_lab_units() -> None:
    # 7 cm/min at 28 kg with mu = 0.1 cm/min/kg
    assert rop_minus_mu_wob(7.0, 28.0, 0.1) == pytest.approx(4.2)


def test_rop_over_mse() -> None:
    assert rop_over_mse(30.0, 150.0) == pytest.approx(0.2)
    assert rop_over_mse(30.0, math.inf) == 0.0
