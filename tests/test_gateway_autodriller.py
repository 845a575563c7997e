"""Autodriller (pure PI(D) on filtered WOB): sign, limits, anti-windup, torque back-off, closed loop."""

from __future__ import annotations

import pytest

from gateway.autodriller import Autodriller, LowPass
from gateway.config import AutodrillerConfig, Limits

CFG = AutodrillerConfig()
LIMITS = Limits()
DT = 0.02


def test_lowpass_step_response_and_first_sample() -> None:
    f = LowPass(tau_s=0.5)
    assert f.step(10.0, DT) == 10.0  # starts at the first sample, no ramp from zero
    f.reset(0.0)
    for _ in range(int(0.5 / DT)):
        f.step(1.0, DT)
    assert f.value == pytest.approx(1 - 0.3679, abs=0.02)  # one time constant


def test_more_wob_wanted_means_lowering() -> None:
    ad = Autodriller(CFG, LIMITS)
    assert ad.step(20.0, 10.0, 0.0, DT) > 0.0
    ad.reset()
    assert ad.step(20.0, 30.0, 0.0, DT) < 0.0


def test_output_limited_and_no_windup() -> None:
    ad = Autodriller(CFG, LIMITS)
    for _ in range(5000):  # 100 s far below the setpoint: saturated down
        out = ad.step(40.0, 0.0, 0.0, DT)
    assert out == CFG.max_down_m_s and ad.components.saturated
    assert ad.components.i_m_s <= CFG.max_down_m_s
    # error reverses: the output must leave saturation at once, not after unwinding 100 s of integral
    out = ad.step(40.0, 60.0, 0.0, DT)
    assert out < CFG.max_down_m_s


def test_torque_limit_backs_off_setpoint() -> None:
    ad = Autodriller(CFG, LIMITS)
    sp, backoff = ad.effective_setpoint(30.0, LIMITS.max_torque_nm + 1.0)
    assert backoff == pytest.approx(CFG.torque_backoff_kg_per_nm)
    assert sp == pytest.approx(30.0 - CFG.torque_backoff_kg_per_nm)
    assert ad.effective_setpoint(30.0, LIMITS.max_torque_nm - 1.0) == (30.0, 0.0)
    assert ad.effective_setpoint(500.0, 0.0)[0] == LIMITS.max_wob_kg


def test_derivative_on_measurement_does_not_kick_on_setpoint_steps() -> None:
    ad = Autodriller(AutodrillerConfig(kd_m_per_kg=1e-4), LIMITS)
    ad.step(10.0, 10.0, 0.0, DT)
    ad.step(30.0, 10.0, 0.0, DT)
    assert ad.components.d_m_s == 0.0
    ad.step(30.0, 11.0, 0.0, DT)
    assert ad.components.d_m_s < 0.0


def test_bumpless_reset() -> None:
    ad = Autodriller(CFG, LIMITS)
    ad.reset(0.001)
    assert ad.step(20.0, 20.0, 0.0, DT) == pytest.approx(0.001)


@pytest.mark.parametrize("rop_per_kg", [1.0e-5, 3.3e-5, 8.0e-5])  # m/s per kg: soft to hard rock
def test_closed_loop_on_a_spring_and_bit_tracks_setpoint(rop_per_kg: float) -> None:
    """dWOB/dt = k (v - ROP(WOB)): the lab rig's string (k = 20 kg/mm) on a linear bit."""
    ad = Autodriller(CFG, LIMITS)
    k = 2.0e4
    wob = 0.0
    for _ in range(int(40 / DT)):
        v = ad.step(20.0, wob, 0.0, DT)
        wob = max(0.0, wob + k * (v - rop_per_kg * wob) * DT)
    assert wob == pytest.approx(20.0, abs=0.2)


def test_torque_limit_holds_in_closed_loop_with_the_integral_backoff() -> None:
    """Bit torque 0.14 N.m/kg + 0.2 N.m friction (the lab rig), limit 4 N.m: WOB settles near 27 kg."""
    limits = Limits(max_torque_nm=4.0)
    ad = Autodriller(CFG, limits)
    torque_f = LowPass(0.5)
    k, wob = 2.0e4, 0.0
    for _ in range(int(120 / DT)):
        torque = 0.14 * wob + 0.2
        v = ad.step(40.0, wob, torque_f.step(torque, DT), DT)
        wob = max(0.0, wob + k * (v - 3.3e-5 * wob) * DT)
    assert 0.14 * wob + 0.2 == pytest.approx(4.0, abs=0.1)
    assert ad.components.torque_backoff_kg == pytest.approx(40.0 - wob, abs=1.0)
