"""Constraint handling (thesis Section 3.2.3): a-priori limits, predictive gate (Eq. 11/16), reactive PI (Eq. 12-20).

* :class:`AprioriLimits` - limits known in advance (buckling WOB, vibration RPM): adaptation that
  would take ``base + A + margin`` past a limit is rejected, and setpoints are clamped.
* :class:`PredictiveGate` - stops WOB adaptation when ``T_avg + A*dT/dWOB*SF`` reaches ``T_limit``.
* :class:`ReactivePI` - a PI penalty ``lambda = Kp*e + Ki*Psi*dt`` on the torque excess ``e``; the
  integral ``Psi`` is reset after recovery (thesis text, Article 2 Eq. 14 / Article 3 Eq. 19) or
  never (the reference implementation and Article 1 Eq. 13), see :class:`ReactiveReset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


@dataclass(frozen=True)
class AprioriLimits:
    """Hard input limits known before drilling (thesis Section 3.2.3), with a safety margin.

    ``margin_wob_kg`` / ``margin_rpm`` are the "SafetyFactor" of the logic criterion
    ``if WOB_0 + A + SafetyFactor >= WOB_limit: disallow dWOB > 0``.
    """

    wob_min_kg: float = 0.0
    wob_max_kg: float = math.inf
    rpm_min: float = 0.0
    rpm_max: float = math.inf
    margin_wob_kg: float = 0.0
    margin_rpm: float = 0.0

    def __post_init__(self) -> None:
        if not self.wob_min_kg <= self.wob_max_kg or not self.rpm_min <= self.rpm_max:
            raise ValueError(f"a-priori limits must have min <= max, but got {self}")

    @staticmethod
    def _allow(base: float, amplitude: float, delta: float, lo: float, hi: float, margin: float) -> float:
        # Clip rather than only reject, so the last allowed step cannot overshoot the margin.
        if delta > 0.0:
            return min(delta, max(0.0, hi - amplitude - margin - base))
        if delta < 0.0:
            return max(delta, min(0.0, lo + amplitude + margin - base))
        return delta

    def allow_wob(self, wob0_kg: float, amplitude_kg: float, delta_kg: float) -> float:
        """``delta_kg`` clipped so that ``WOB_0 +- A +- margin`` stays inside the limits (0 once there)."""
        return self._allow(wob0_kg, amplitude_kg, delta_kg, self.wob_min_kg, self.wob_max_kg, self.margin_wob_kg)

    def allow_rpm(self, rpm0: float, amplitude: float, delta: float) -> float:
        """``delta`` clipped so that ``RPM_0 +- A +- margin`` stays inside the limits (0 once there)."""
        return self._allow(rpm0, amplitude, delta, self.rpm_min, self.rpm_max, self.margin_rpm)

    def clamp_wob(self, wob_kg: float) -> float:
        return min(max(wob_kg, self.wob_min_kg), self.wob_max_kg)

    def clamp_rpm(self, rpm: float) -> float:
        return min(max(rpm, self.rpm_min), self.rpm_max)


@dataclass(frozen=True)
class PredictiveGate:
    """Predictive torque constraint, Article 1 Eq. (11), Article 2 Eq. (11), Article 3 Eq. (16).

    ``blocks`` is True when the projected torque ``T_avg + A*dT/dWOB*SF`` reaches the limit. With
    ``only_increases`` (Article 2 Eq. 11, thesis Eq. 3.11) the gate only blocks adaptation that
    would *increase* the WOB, so the seeker can still back off; ``strict`` uses ``>`` as the
    reference implementation does instead of the text's ``>=``.
    """

    torque_limit_nm: float
    amplitude_kg: float
    safety_factor: float
    only_increases: bool = True
    strict: bool = False

    def projected_torque_nm(self, t_avg_nm: float, dt_dwob_nm_per_kg: float) -> float:
        return t_avg_nm + self.amplitude_kg * dt_dwob_nm_per_kg * self.safety_factor

    def blocks(self, t_avg_nm: float, dt_dwob_nm_per_kg: float, wob_increase: bool = True) -> bool:
        """True when WOB adaptation (in the direction given) must be stopped."""
        if math.isinf(self.torque_limit_nm):
            return False
        projected = self.projected_torque_nm(t_avg_nm, dt_dwob_nm_per_kg)
        near = projected > self.torque_limit_nm if self.strict else projected >= self.torque_limit_nm
        return near and (wob_increase or not self.only_increases)


class ReactiveReset(Enum):
    """When the reactive PI forgets past violations (the integral ``Psi``)."""

    #: Thesis text (Article 2 Eq. 14, Article 3 Eq. 19): reset to 0 as soon as the torque is back below the limit.
    AFTER_RECOVERY = "after_recovery"
    #: Reference implementation and Article 1 Eq. (13): the sum of all past violations is kept forever.
    NEVER = "never"


class ReactivePI:
    """Reactive torque constraint: ``e = max(0, T - T_limit)``, ``lambda = Kp*e + Ki*Psi*dt``, ``Psi = sum(e)``.

    ``lambda`` (kg) is the WOB reduction the seeker applies this step (Eq. 15/20). While violated
    (``active``) the seekers also freeze WOB adaptation. ``reference_arithmetic`` evaluates
    ``Kp*e + Ki*Psi`` without the ``dt`` factor, in the reference order (identical at dt = 1 s).
    """

    def __init__(
        self,
        torque_limit_nm: float,
        kp_kg_per_nm: float,
        ki_kg_per_nm_s: float,
        reset: ReactiveReset = ReactiveReset.AFTER_RECOVERY,
        *,
        reference_arithmetic: bool = False,
    ) -> None:
        self.torque_limit_nm = torque_limit_nm
        self.kp_kg_per_nm = kp_kg_per_nm
        self.ki_kg_per_nm_s = ki_kg_per_nm_s
        self.reset_mode = reset
        self._reference = reference_arithmetic
        self.error_nm = 0.0
        self.psi_nm = 0.0
        self.penalty_kg = 0.0
        self.active = False
        self.activations = 0

    def reset(self) -> None:
        """Forget everything (new stand, new run)."""
        self.error_nm = self.psi_nm = self.penalty_kg = 0.0
        self.active = False

    def update(self, torque_nm: float, dt_s: float) -> float:
        """Feed the (filtered) torque of this step; returns the penalty ``lambda`` in kg."""
        violated = torque_nm > self.torque_limit_nm if self._reference else torque_nm >= self.torque_limit_nm
        if violated:
            if not self.active:
                self.activations += 1
            self.active = True
            self.error_nm = torque_nm - self.torque_limit_nm
            self.psi_nm += self.error_nm
            if self._reference:
                self.penalty_kg = self.kp_kg_per_nm * self.error_nm + self.ki_kg_per_nm_s * self.psi_nm
            else:
                self.penalty_kg = self.kp_kg_per_nm * self.error_nm + self.ki_kg_per_nm_s * self.psi_nm * dt_s
        else:
            self.active = False
            self.error_nm = 0.0
            self.penalty_kg = 0.0
            if self.reset_mode is ReactiveReset.AFTER_RECOVERY:
                self.psi_nm = 0.0
        return self.penalty_kg
