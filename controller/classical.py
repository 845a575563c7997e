"""Classical filter-based extremum seeking (thesis Section 3.1, Fig. 3.1): dither, HPF, demod, LPF, integrator.

``u = u_bar + A*sin(2*pi*t/P)`` (Eq. 3.1); the measured objective is high-passed (Eq. 3.3),
multiplied by the dither's sine (Eq. 3.4), low-passed (Eq. 3.5) and scaled by ``2/A`` into a
gradient estimate, which the integrator ``du_bar/dt = +-gamma*grad`` (Eq. 3.6) follows. The
filter time constants default to the recommendation quoted in Section 3.1.4: HPF = P, LPF = 3P.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.estimators import LowPassFilter
from controller.excitation import SineWave
from gateway.contract.errors import ConfigError


@dataclass(frozen=True)
class ClassicalEsConfig:
    """Tuning: amplitude (input unit), period s, gain gamma (input^2 per J-unit per s), filter constants s."""

    u0: float
    amplitude: float
    period_s: float
    gain: float
    hpf_tau_s: float | None = None
    lpf_tau_s: float | None = None
    #: True to climb J (e.g. ROP - mu*WOB), False to descend (e.g. MSE).
    maximise: bool = True

    def __post_init__(self) -> None:
        if not (self.period_s > 0.0 and self.amplitude != 0.0):
            raise ConfigError(f"classical ES needs period > 0 and amplitude != 0, but got {self}")


class ClassicalEs:
    """Stateful ``step(objective, dt) -> u`` (no clock): the thesis' Fig. 3.1 loop, one sample per call."""

    def __init__(self, config: ClassicalEsConfig) -> None:
        self.config = config
        self._dither = SineWave(config.amplitude, config.period_s)
        self._hpf_tau = config.period_s if config.hpf_tau_s is None else config.hpf_tau_s
        self._lpf = LowPassFilter(3.0 * config.period_s if config.lpf_tau_s is None else config.lpf_tau_s, 0.0)
        self.u_bar = float(config.u0)
        self.gradient = 0.0
        self._tau_s = 0.0
        self._last_unit = 0.0  # dither phase of the input that produced the measured J
        self._hp_x: float | None = None
        self._hp_y = 0.0

    def _high_pass(self, x: float, dt: float) -> float:
        if self._hp_x is None:
            self._hp_x = x
            return 0.0
        alpha = self._hpf_tau / (self._hpf_tau + dt)
        self._hp_y = alpha * (self._hp_y + x - self._hp_x)
        self._hp_x = x
        return self._hp_y

    def step(self, objective: float, dt: float) -> float:
        """Feed the objective measured for the previous command; returns the next input ``u``."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"Expected classical ES dt to be a finite value > 0 s, but got {dt!r}.")
        phi = self._high_pass(objective, dt)
        xi = phi * self._last_unit
        chi = self._lpf.update(xi, dt)
        self.gradient = chi * 2.0 / self.config.amplitude
        sign = 1.0 if self.config.maximise else -1.0
        self.u_bar += sign * self.config.gain * self.gradient * dt
        self._tau_s += dt
        self._last_unit = self._dither.unit(self._tau_s)
        return self.u_bar + self.config.amplitude * self._last_unit
