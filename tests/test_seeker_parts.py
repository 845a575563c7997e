"""Injected building blocks (controller.seeker_parts): a seeker uses the parts it is given, by default the product's."""

from __future__ import annotations

from dataclasses import replace

import pytest

from controller.constraints import PredictiveGate
from controller.es import Sample, WobRpmSeeker, WobRpmSeekerConfig
from controller.reproduce.reference_seeker import REFERENCE_PARTS, reference_article3_seeker
from controller.seeker_parts import PRODUCT_PARTS
from gateway.contract.errors import ConfigError

SAMPLE = Sample(wob=8000.0, rpm=60.0, torque=10000.0, rop=12.0)


def test_product_parts_are_the_default() -> None:
    assert WobRpmSeeker(WobRpmSeekerConfig(wob0_kg=8000.0, rpm0=60.0)).parts is PRODUCT_PARTS
    assert WobRpmSeeker.article3().parts is PRODUCT_PARTS
    assert reference_article3_seeker().parts is REFERENCE_PARTS


def test_injected_window_is_the_start_window() -> None:
    """The reference window starts with 120 zeros: one observed torque counts 1/120 in T_avg."""
    product = WobRpmSeeker.article3()
    injected = WobRpmSeeker.article3(parts=REFERENCE_PARTS)
    product.observe(SAMPLE, 1.0)
    injected.observe(SAMPLE, 1.0)
    assert product.state.t_avg == 10000.0
    assert injected.state.t_avg == pytest.approx(10000.0 / 120)


def test_injected_reactive_pi_decides_the_limit_boundary() -> None:
    """Torque exactly at the limit: the text's PI is violated (>=), the reference's is not (>)."""
    product = WobRpmSeeker.article3(torque_limit_nm=10000.0)
    injected = WobRpmSeeker.article3(torque_limit_nm=10000.0, parts=REFERENCE_PARTS)
    product.step(SAMPLE, 1.0)
    injected.step(SAMPLE, 1.0)
    assert product.state.reactive_active
    assert not injected.state.reactive_active


def test_injected_rop_limit_rule_is_the_objective() -> None:
    """Eq. 13 at ROP above the limit: the same number by both rules at rho = 0.1, but through the injected one."""
    calls: list[tuple[float, ...]] = []

    def rule(mse: float, rop: float, lim: float, rho: float) -> float:
        calls.append((mse, rop, lim, rho))
        return 1.0

    seeker = WobRpmSeeker.article3(rop_limit_m_h=10.0, parts=replace(PRODUCT_PARTS, rop_limit=rule))
    assert seeker.objective(SAMPLE) == 1.0
    assert calls and calls[0][1:] == (12.0, 10.0, 0.1)
    text = WobRpmSeeker.article3(rop_limit_m_h=10.0).objective(SAMPLE)
    ref = reference_article3_seeker(rop_limit_m_h=10.0).objective(SAMPLE)
    assert ref == pytest.approx(text, rel=1e-12) and text > WobRpmSeeker.article3().objective(SAMPLE)


def test_reference_seeker_refuses_a_rho_its_arithmetic_cannot_apply() -> None:
    with pytest.raises(ConfigError, match="rho"):
        reference_article3_seeker(rho=0.2)


def test_injected_gate_is_built_from_the_tuning_and_reference_gate_is_strict() -> None:
    built: list[tuple[float, float, float, bool]] = []

    def gate(limit_nm: float, amplitude_kg: float, sf: float, only_increases: bool) -> PredictiveGate:
        built.append((limit_nm, amplitude_kg, sf, only_increases))
        return PRODUCT_PARTS.gate(limit_nm, amplitude_kg, sf, only_increases)

    WobRpmSeeker.article3(torque_limit_nm=10000.0, parts=replace(PRODUCT_PARTS, gate=gate))
    assert built == [(10000.0, 200.0, 2.0, False)]  # Eq. 16: both directions
    # Projected torque exactly at the limit: 9000 + 200*2.5*2 = 10000 N*m.
    assert PRODUCT_PARTS.gate(*built[0]).blocks(9000.0, 2.5)
    assert not REFERENCE_PARTS.gate(*built[0]).blocks(9000.0, 2.5)
