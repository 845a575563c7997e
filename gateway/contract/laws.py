"""Pure laws the gateway applies that a simulator of the rig must reproduce exactly.

- :class:`LowPass` — the first-order filter of the WOB and torque readings;
- :class:`WobPiLaw` — the core of the autodriller (thesis Eq. 2.1): PI(D) on the filtered WOB
  error to a hoist velocity in m/s (positive = down), output clamped to
  ``[-max_up_m_s, +max_down_m_s]``, conditional integration (no wind-up), derivative on the
  measurement (no setpoint kick).

The gateway's :class:`gateway.autodriller.Autodriller` adds the WOB limit and the torque back-off
on top of :class:`WobPiLaw`; the simrig's offline lab rig uses the law as it is. No clock, no I/O:
every step takes ``dt_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class LowPass:
    """First-order low-pass filter ``y += (x - y) * dt / (tau + dt)`` (exact for steps).

    The first sample (or the first after :meth:`reset`, or after a non-finite state) is taken as
    it is, so the filter never starts from an arbitrary zero.
    """

    def __init__(self, tau_s: float, initial: float | None = None) -> None:
        self.tau_s = tau_s
        self.value: float | None = initial

    def reset(self, value: float | None = None) -> None:
        self.value = value

    def step(self, x: float, dt_s: float) -> float:
        if self.value is None or not math.isfinite(self.value):
            self.value = x
        elif dt_s > 0:
            self.value += (x - self.value) * dt_s / (self.tau_s + dt_s)
        return self.value


class WobPiGains(Protocol):
    """What :class:`WobPiLaw` reads from its configuration (gateway or simulator config)."""

    @property
    def kp_m_s_per_kg(self) -> float: ...
    @property
    def ki_m_s2_per_kg(self) -> float: ...
    @property
    def kd_m_per_kg(self) -> float: ...
    @property
    def max_down_m_s(self) -> float: ...
    @property
    def max_up_m_s(self) -> float: ...


@dataclass(frozen=True, slots=True)
class WobPiTerms:
    """The terms of one :meth:`WobPiLaw.step` (m/s), for telemetry and introspection."""

    error_kg: float
    p_m_s: float
    i_m_s: float
    d_m_s: float
    output_m_s: float
    saturated: bool


class WobPiLaw:
    """Stateful PI(D) from a WOB error (kg) to a hoist velocity (m/s, positive = down)."""

    def __init__(self, gains: WobPiGains) -> None:
        self.gains = gains
        self._integral_m_s = 0.0
        self._last_wob_kg: float | None = None

    def reset(self, output_m_s: float = 0.0) -> None:
        """Restart bumplessly from ``output_m_s`` (the velocity in use when WOB mode starts)."""
        self._integral_m_s = self.clamp(output_m_s)
        self._last_wob_kg = None

    def clamp(self, v_m_s: float) -> float:
        """``v_m_s`` limited to ``[-max_up_m_s, +max_down_m_s]``."""
        return min(self.gains.max_down_m_s, max(-self.gains.max_up_m_s, v_m_s))

    def step(self, wob_sp_kg: float, wob_filt_kg: float, dt_s: float) -> WobPiTerms:
        """One step toward ``wob_sp_kg``; the hoist velocity is ``.output_m_s``."""
        g = self.gains
        error = wob_sp_kg - wob_filt_kg
        p = g.kp_m_s_per_kg * error
        d = 0.0
        if self._last_wob_kg is not None and dt_s > 0 and g.kd_m_per_kg:
            d = -g.kd_m_per_kg * (wob_filt_kg - self._last_wob_kg) / dt_s
        self._last_wob_kg = wob_filt_kg
        candidate_i = self.clamp(self._integral_m_s + g.ki_m_s2_per_kg * error * dt_s)
        raw = p + candidate_i + d
        out = self.clamp(raw)
        saturated = out != raw
        # Conditional integration: integrate only if that does not push further into saturation.
        if not saturated or (raw > out and error < 0) or (raw < out and error > 0):
            self._integral_m_s = candidate_i
        return WobPiTerms(error, p, self._integral_m_s, d, out, saturated)
