"""The autodriller: PI(D) on filtered WOB -> hoist velocity, with anti-windup and torque back-off.

Thesis Eq. (2.1): ``v = Kp e + Ki integral(e) + Kd de/dt`` with ``e = WOB_sp - WOB``. Pure code:
:meth:`Autodriller.step` takes the filtered measurements and ``dt_s``; no clock, no I/O. The
output is a hoist velocity in m/s, positive = down (DBC convention): more WOB wanted -> lower.

* Output limits ``[-max_up_m_s, +max_down_m_s]``; the integral is clamped to the same range and
  frozen while the output saturates in the direction of the error (conditional integration),
  so a long saturation does not wind up.
* The derivative acts on the measurement, not the error, so setpoint steps do not kick.
* Torque limit: while the filtered torque exceeds ``max_torque_nm`` the effective WOB setpoint
  is reduced, PI-wise (as the thesis' reactive constraint handling): ``torque_backoff_kg_per_nm``
  per N.m of excess plus an integral growing at ``torque_backoff_ki_kg_per_nm_s`` per N.m of
  excess, released at ``torque_release_kg_s`` once below the limit. The integral makes the limit
  hold in steady state (torque settles at the limit, not above it).
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.config import AutodrillerConfig, Limits
from gateway.contract.laws import LowPass, WobPiLaw

__all__ = ["Autodriller", "AutodrillerComponents", "LowPass"]


@dataclass(frozen=True, slots=True)
class AutodrillerComponents:
    """The terms of the last step, for introspection and telemetry."""

    setpoint_kg: float
    error_kg: float
    p_m_s: float
    i_m_s: float
    d_m_s: float
    output_m_s: float
    torque_backoff_kg: float
    saturated: bool


class Autodriller:
    """Stateful PI(D) WOB controller; call :meth:`step` once per rig cycle."""

    def __init__(self, cfg: AutodrillerConfig, limits: Limits) -> None:
        self.cfg = cfg
        self.limits = limits
        self.law = WobPiLaw(cfg)
        self._backoff_i_kg = 0.0
        self.components = AutodrillerComponents(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)

    def reset(self, output_m_s: float = 0.0) -> None:
        """Restart bumplessly from ``output_m_s`` (e.g. the velocity in use when WOB mode starts)."""
        self.law.reset(output_m_s)
        self._backoff_i_kg = 0.0

    def effective_setpoint(self, wob_sp_kg: float, torque_filt_nm: float) -> tuple[float, float]:
        """(setpoint after the torque back-off and the WOB limit, back-off in kg); no state change."""
        excess_nm = max(0.0, torque_filt_nm - self.limits.max_torque_nm)
        backoff_kg = excess_nm * self.cfg.torque_backoff_kg_per_nm + self._backoff_i_kg
        sp = min(self.limits.max_wob_kg, max(0.0, wob_sp_kg - backoff_kg))
        return sp, backoff_kg

    def _update_backoff(self, wob_sp_kg: float, torque_filt_nm: float, dt_s: float) -> None:
        """Integral part of the torque back-off: grows while over the limit, released slowly below it."""
        cfg = self.cfg
        excess_nm = torque_filt_nm - self.limits.max_torque_nm
        if excess_nm > 0:
            self._backoff_i_kg += cfg.torque_backoff_ki_kg_per_nm_s * excess_nm * dt_s
        else:
            self._backoff_i_kg -= cfg.torque_release_kg_s * dt_s
        self._backoff_i_kg = min(max(0.0, wob_sp_kg), max(0.0, self._backoff_i_kg))

    def step(self, wob_sp_kg: float, wob_filt_kg: float, torque_filt_nm: float, dt_s: float) -> float:
        """One control step; returns the hoist velocity setpoint in m/s (positive = down)."""
        self._update_backoff(wob_sp_kg, torque_filt_nm, dt_s)
        sp, backoff_kg = self.effective_setpoint(wob_sp_kg, torque_filt_nm)
        t = self.law.step(sp, wob_filt_kg, dt_s)
        self.components = AutodrillerComponents(
            sp, t.error_kg, t.p_m_s, t.i_m_s, t.d_m_s, t.output_m_s, backoff_kg, t.saturated
        )
        return t.output_m_s
