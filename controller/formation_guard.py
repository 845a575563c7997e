"""Formation-change guard (thesis §5.2 / Article 3 Sim 5): a residual test on the least-squares fit.

When the bit enters another rock, the objective steps while the inputs stay on their dither: the
sliding window then holds samples of two formations and its gradient mixes them (Article 3 Sim 5
steps ~150 kg the wrong way at the change). The guard predicts each new sample's objective from
the current fit, ``J_hat = mean(J) + g . (x - mean(x))`` over the window *before* the sample is
added, and watches the residual ``r = J - J_hat``:

* its normal size is a running mean of ``|r|`` (time constant one window), learnt after a
  warm-up of one window of fits;
* a change is declared when ``consecutive`` residuals in a row have the same sign and each
  exceeds both ``k_sigma`` times that scale and ``rel_floor`` of ``|mean J|`` (so neither tiny
  model error on a noise-free plant nor one noisy sample can trigger it).

While residuals are suspect (beyond the threshold, not yet ``consecutive``) the seeker holds its
base: a mixed-formation gradient never moves it. On a change the seeker drops its window (stale
formation), keeps exciting, and does not adapt until the window has refilled with one full period
of the new rock; the guard re-learns its scale after that. Pure: counts samples, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from controller.lsq import SlidingMoments
from gateway.contract.errors import ConfigError


@dataclass(frozen=True)
class GuardConfig:
    """Thresholds of the residual test (dimensionless)."""

    k_sigma: float = 8.0
    rel_floor: float = 0.02
    consecutive: int = 3

    def __post_init__(self) -> None:
        if not (self.k_sigma > 0 and self.rel_floor >= 0 and self.consecutive >= 1):
            raise ConfigError(f"formation guard needs k_sigma > 0, rel_floor >= 0, consecutive >= 1: {self}")


def prediction_residual(window: SlidingMoments, y_col: int, x_cols: Sequence[int], slopes: Sequence[float],
                        row: Sequence[float]) -> float:
    """``y - (mean(y) + sum(g_k*(x_k - mean(x_k))))`` of a new ``row`` against the window's fit."""
    predicted = window.mean(y_col)
    for col, g in zip(x_cols, slopes, strict=True):
        predicted += g * (row[col] - window.mean(col))
    return row[y_col] - predicted


class FormationGuard:
    """``update(residual, objective_mean) -> bool`` (True: the drilling response stepped)."""

    def __init__(self, config: GuardConfig, window_samples: int) -> None:
        self.config = config
        self.window_samples = window_samples
        self.detections = 0
        self.reset()

    @property
    def suspect(self) -> bool:
        """The last residual was beyond the threshold (a change may be starting): do not adapt on it."""
        return self._run > 0

    def reset(self) -> None:
        """Forget the learnt scale (after a detection the new rock's fit has another residual size)."""
        self._scale = 0.0
        self._seen = 0
        self._run = 0
        self._run_sign = 0

    def update(self, residual: float, objective_mean: float) -> bool:
        c = self.config
        if not math.isfinite(residual):
            return False
        a = 1.0 / self.window_samples
        warm = self._seen >= self.window_samples
        threshold = max(c.k_sigma * self._scale, c.rel_floor * abs(objective_mean))
        sign = 1 if residual > 0 else -1
        if warm and abs(residual) > threshold:
            self._run = self._run + 1 if sign == self._run_sign else 1
            self._run_sign = sign
            if self._run >= c.consecutive:
                self.detections += 1
                self.reset()
                return True
            return False  # a suspect sample does not teach the scale
        self._run = 0
        self._run_sign = 0
        self._seen += 1
        self._scale += (abs(residual) - self._scale) * (a if warm else 1.0 / self._seen)
        return False
