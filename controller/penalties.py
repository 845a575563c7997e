"""Extra penalty terms of Article 3 Eq. (13) beyond the ROP limit: a torque margin and a vibration proxy.

Eq. (13) modifies the objective multiplicatively, ``J = MSE*(1 + rho*max(0, ROP - ROP_lim)/ROP_lim)``;
the same form penalises

* **torque margin**: ``1 + rho_T*max(0, T - T_margin)/T_margin`` - steer away before the hard
  torque limit, smoothly, instead of only by the predictive/reactive constraint;
* **vibration proxy**: the torque oscillation amplitude (standard deviation of the torque over a
  short window, :class:`TorqueOscillation`; stick-slip shows as torque oscillation at the surface):
  ``1 + rho_v*max(0, sigma_T - sigma_lim)/sigma_lim``.

A factor >= 1 multiplies a minimised objective (MSE) and divides a maximised one (ROP/MSE). An
infinite margin or limit switches the term off (factor 1). Pure.
"""

from __future__ import annotations

import math

from controller.estimators import MovingAverage


def excess_factor(value: float, threshold: float, rho: float) -> float:
    """``1 + rho*max(0, value - threshold)/threshold``; 1 when ``threshold`` is infinite."""
    if math.isinf(threshold):
        return 1.0
    return 1.0 + rho * max(0.0, value - threshold) / threshold


class TorqueOscillation:
    """Standard deviation of the last ``n`` torque samples in O(1) (the vibration proxy)."""

    def __init__(self, n: int) -> None:
        self._mean = MovingAverage(max(2, n))
        self._mean_sq = MovingAverage(max(2, n))

    def push(self, torque_nm: float) -> float:
        self._mean.push(torque_nm)
        self._mean_sq.push(torque_nm * torque_nm)
        return self.std_nm

    @property
    def std_nm(self) -> float:
        m = self._mean.value
        if math.isnan(m):
            return 0.0
        return math.sqrt(max(0.0, self._mean_sq.value - m * m))
