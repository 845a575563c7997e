"""Estimators: Kalman ROP on synthetic ramps, compliance-corrected bit position, moving average, low-pass."""

from __future__ import annotations

import numpy as np
import pytest

from controller.estimators import LowPassFilter, MovingAverage, RopKalmanFilter, bit_position_m


def test_kalman_locks_onto_noise_free_ramp() -> None:
    kf = RopKalmanFilter(sigma_p_m_s2=3e-5, sigma_m_m=1e-2)
    rop_m_h = 30.0
    est = 0.0
    for k in range(600):
        est = kf.update(2500.0 - rop_m_h / 3600.0 * k, 1.0)
    assert est == pytest.approx(rop_m_h, rel=1e-4)


def test_kalman_filters_position_noise() -> None:
    rng = np.random.default_rng(5)
    kf = RopKalmanFilter(sigma_p_m_s2=3e-5, sigma_m_m=1e-2)
    rop_m_h = 43.0
    ests = []
    raw = []
    prev = None
    for k in range(1200):
        y = 2500.0 - rop_m_h / 3600.0 * k + rng.normal(scale=0.01)
        ests.append(kf.update(y, 1.0))
        if prev is not None:
            raw.append((prev - y) * 3600.0)
        prev = y
    tail = np.asarray(ests[600:])
    assert abs(tail.mean() - rop_m_h) < 1.0
    # the filter is far quieter than differentiating the position
    assert tail.std() < 0.1 * np.std(raw[600:])


def test_kalman_follows_rop_step() -> None:
    kf = RopKalmanFilter(sigma_p_m_s2=3e-4, sigma_m_m=1e-3)
    h = 100.0
    for _ in range(300):
        h -= 20.0 / 3600.0
        kf.update(h, 1.0)
    for _ in range(600):
        h -= 40.0 / 3600.0
        est = kf.update(h, 1.0)
    assert est == pytest.approx(40.0, rel=1e-2)


def test_kalman_rejects_bad_noise() -> None:
    with pytest.raises(ValueError, match="std"):
        RopKalmanFilter(0.0, 1e-2)


def test_bit_position_compliance() -> None:
    # 1e-7 m/N compliance, 10 t: string shortened 9.81 mm
    assert bit_position_m(2500.0, 10000.0, 1e-7, 0.0) == pytest.approx(2500.00981)
    assert bit_position_m(2500.0, 0.0, 1e-7, 900.0) == pytest.approx(1600.0)


def test_bit_position_removes_elasticity_from_rop() -> None:
    """A WOB step shortens the string; the bit, not the block, moves at the true ROP."""
    ca = 2e-7
    true_bit = [1000.0 - 0.01 * k for k in range(10)]
    wob = [5000.0] * 5 + [8000.0] * 5
    block = [b - ca * 9.81 * w for b, w in zip(true_bit, wob, strict=True)]
    bit = [bit_position_m(h, w, ca) for h, w in zip(block, wob, strict=True)]
    assert np.allclose(np.diff(bit), -0.01)
    assert not np.allclose(np.diff(block), -0.01)


def test_moving_average() -> None:
    avg = MovingAverage(3)
    assert [avg.push(v) for v in (3.0, 6.0, 9.0, 12.0)] == pytest.approx([3.0, 4.5, 6.0, 9.0])


def test_low_pass_time_constant() -> None:
    lpf = LowPassFilter(tau_s=1.0)
    lpf.update(0.0, 0.01)
    for _ in range(100):
        y = lpf.update(1.0, 0.01)
    assert y == pytest.approx(1.0 - np.exp(-1.0), abs=0.01)
