"""Article 3 Appendix A: with P_wob = 2*P_rpm the least-squares WOB gradient is undisturbed by the RPM dither."""

from __future__ import annotations

import numpy as np
import pytest

from controller.excitation import reference_square
from controller.lsq import SlidingMoments, naive_lstsq

ALPHA, BETA = 1.3e-4, 50.0  # local model z = beta + alpha*x*y (Eq. A1)
X_BAR, Y_BAR, A_X, A_Y = 13000.0, 90.0, 200.0, 2.0
P_X = 120


def _signals(p_y: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    i = np.arange(n)
    x = X_BAR + A_X * np.array([reference_square(k, 0, P_X) for k in i], dtype=float)
    y = Y_BAR + A_Y * np.array([reference_square(k, 0, p_y) for k in i], dtype=float)
    return x, y, BETA + ALPHA * x * y


@pytest.mark.parametrize("offset", [0, 1, 17, 30, 59, 60, 95])
def test_single_variable_fit_gives_alpha_y_bar_for_any_window_position(offset: int) -> None:
    x, _, z = _signals(P_X // 2, 400)
    window = slice(offset, offset + P_X)
    a = naive_lstsq(x[window], z[window])[0]
    assert a == pytest.approx(ALPHA * Y_BAR, rel=1e-9)  # Eq. (A6): a = alpha*y_bar


def test_equal_periods_bias_the_wob_gradient() -> None:
    """Counter-example: RPM in phase with WOB at the same period makes the fit absorb dz/dy."""
    x, _, z = _signals(P_X, 400)
    a = naive_lstsq(x[:P_X], z[:P_X])[0]
    assert a == pytest.approx(ALPHA * (Y_BAR + X_BAR * A_Y / A_X), rel=1e-9)
    assert abs(a - ALPHA * Y_BAR) > 0.5 * ALPHA * Y_BAR


def test_three_parameter_fit_recovers_both_partials_with_sliding_window() -> None:
    x, y, z = _signals(P_X // 2, 600)
    moments = SlidingMoments(3, P_X)
    for n, row in enumerate(zip(x, y, z, strict=True), start=1):
        moments.push(row)
        if n >= P_X:
            slopes = moments.slopes(2, (0, 1))
            assert slopes is not None
            assert slopes[0] == pytest.approx(ALPHA * Y_BAR, rel=1e-8)
            assert slopes[1] == pytest.approx(ALPHA * X_BAR, rel=1e-8)


def test_three_parameter_fit_is_degenerate_when_dithers_coincide() -> None:
    x, y, z = _signals(P_X, 300)
    moments = SlidingMoments(3, P_X)
    for row in zip(x, y, z, strict=True):
        moments.push(row)
    assert moments.slopes(2, (0, 1)) is None
