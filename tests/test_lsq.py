"""O(1) sliding-window least squares against the naive numpy solve, including ill-conditioned windows."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.lsq import SlidingMoments, naive_lstsq


def _check_against_naive(data: np.ndarray, window: int, y_col: int, x_cols: tuple[int, ...], rtol: float) -> int:
    moments = SlidingMoments(data.shape[1], window)
    checked = 0
    for n, row in enumerate(data, start=1):
        moments.push(row)
        if n >= window:
            block = data[n - window : n]
            expected = naive_lstsq(block[:, list(x_cols)], block[:, y_col])
            got = moments.slopes(y_col, x_cols)
            assert got is not None
            np.testing.assert_allclose(got, expected, rtol=rtol, atol=0.0)
            assert moments.mean(y_col) == pytest.approx(block[:, y_col].mean(), rel=1e-12)
            checked += 1
    return checked


def test_random_data_matches_numpy_lstsq() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(600, 2))
    y = 3.0 * x[:, 0] - 2.0 * x[:, 1] + rng.normal(scale=0.1, size=600)
    data = np.column_stack([x, y])
    assert _check_against_naive(data, 50, 2, (0, 1), rtol=1e-9) == 551
    assert _check_against_naive(data, 50, 2, (0,), rtol=1e-9) == 551


def test_ill_conditioned_wob_rpm_window_matches_numpy() -> None:
    """WOB = 13000 +- 200 kg, RPM = 90 +- 2 rpm square waves with slow drift, J ~ 180 MPa: the Article 3 case."""
    rng = np.random.default_rng(11)
    n = np.arange(1500)
    wob = 13000.0 + 0.5 * n + 200.0 * np.where((n % 120) < 60, 1.0, -1.0) + rng.normal(scale=5.0, size=n.size)
    rpm = 90.0 + 0.001 * n + 2.0 * np.where((n % 60) < 30, 1.0, -1.0) + rng.normal(scale=0.05, size=n.size)
    j = 180.0 + 0.001 * (wob - 13000.0) - 0.05 * (rpm - 90.0) + rng.normal(scale=0.01, size=n.size)
    torque = 0.6 * wob + rng.normal(scale=30.0, size=n.size)
    data = np.column_stack([wob, rpm, torque, j])
    assert _check_against_naive(data, 120, 3, (0, 1), rtol=1e-8) == 1381
    assert _check_against_naive(data, 120, 2, (0,), rtol=1e-8) == 1381


def test_long_run_does_not_accumulate_rounding() -> None:
    """After 200 windows of large-offset data, the running solution still equals the fresh solve."""
    rng = np.random.default_rng(3)
    moments = SlidingMoments(2, 100)
    rows = np.column_stack([1e6 + rng.normal(scale=1.0, size=20000), np.zeros(20000)])
    rows[:, 1] = 2.5 * rows[:, 0] + rng.normal(scale=0.01, size=20000)
    for row in rows:
        moments.push(row)
    expected = naive_lstsq(rows[-100:, 0], rows[-100:, 1])
    got = moments.slopes(1, (0,))
    assert got is not None
    assert got[0] == pytest.approx(expected[0], rel=1e-7)


def test_constant_regressor_is_degenerate() -> None:
    moments = SlidingMoments(2, 10)
    for k in range(10):
        moments.push((5.0, float(k)))
    assert moments.slopes(1, (0,)) is None


def test_collinear_regressors_are_degenerate() -> None:
    moments = SlidingMoments(3, 20)
    for k in range(20):
        moments.push((float(k), 2.0 * k + 1.0, float(k * k)))
    assert moments.slopes(2, (0, 1)) is None


def test_prefilled_window_counts_zeros_in_mean_like_the_reference() -> None:
    moments = SlidingMoments(1, 120, prefill_zeros=True)
    for _ in range(30):
        moments.push((1200.0,))
    assert moments.full
    assert moments.mean(0) == pytest.approx(300.0)


def test_growing_window_mean_and_values_order() -> None:
    moments = SlidingMoments(1, 4)
    for v in (1.0, 2.0, 3.0):
        moments.push((v,))
    assert moments.count == 3 and moments.mean(0) == pytest.approx(2.0)
    for v in (4.0, 5.0):
        moments.push((v,))
    assert moments.values()[:, 0].tolist() == [2.0, 3.0, 4.0, 5.0]


def test_bad_shapes_are_rejected() -> None:
    with pytest.raises(ValueError, match="window"):
        SlidingMoments(2, 1)
    moments = SlidingMoments(2, 4)
    with pytest.raises(ValueError, match="2 values"):
        moments.push((1.0,))


@settings(max_examples=60, deadline=None)
@given(
    offset=st.floats(-1e5, 1e5),
    scale=st.floats(1e-2, 1e3),
    slope=st.floats(-10.0, 10.0),
    window=st.integers(3, 40),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_sliding_fit_equals_numpy(offset: float, scale: float, slope: float, window: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = offset + scale * rng.normal(size=3 * window)
    y = slope * x + rng.normal(size=3 * window)
    moments = SlidingMoments(2, window)
    for row in zip(x, y, strict=True):
        moments.push(row)
    got = moments.slopes(1, (0,))
    assert got is not None
    # Exact rational reference: numpy's uncentred lstsq itself loses ~1e-7 relative when the
    # offset dwarfs the spread (e.g. x = -98600 +- 0.02), so it cannot judge those cases.
    xs = [Fraction(v) for v in x[-window:]]
    ys = [Fraction(v) for v in y[-window:]]
    mx, my = sum(xs) / window, sum(ys) / window
    exact = sum((a - mx) * (b - my) for a, b in zip(xs, ys, strict=True)) / sum((a - mx) ** 2 for a in xs)
    assert got[0] == pytest.approx(float(exact), rel=1e-7, abs=1e-9)
