"""Signal estimators: Kalman ROP from position (Article 1 Eq. 15-18), bit position (Article 2 Eq. 16), O(1) filters.

All take ``dt`` explicitly and keep no clock.
"""

from __future__ import annotations

import math
from collections import deque

from controller.objectives import G_M_S2

#: Seconds per hour (m/s -> m/h).
S_PER_H = 3600.0


def bit_position_m(h_block_m: float, wob_kg: float, compliance_m_per_n: float, string_length_m: float = 0.0) -> float:
    """Article 2 Eq. (16): ``h_bit = h_block + C_a*g*WOB - L`` (m); use a low-passed WOB when it is noisy.

    ``L`` (string length at zero WOB) is a constant that vanishes when differentiating for ROP.
    """
    return h_block_m + compliance_m_per_n * G_M_S2 * wob_kg - string_length_m


class RopKalmanFilter:
    """Constant-velocity Kalman filter estimating ROP from a noisy position (Article 1 Eq. 15-18).

    State ``x = [h, ROP]`` with ``h`` in m and ROP in m/s internally, ``h(t+dt) = h(t) - dt*ROP(t)``
    (the block/bit moves *down* while drilling), ``Q = [[dt^4/4, -dt^3/2], [-dt^3/2, dt^2]]*sigma_p^2``,
    ``R = sigma_m^2``. :meth:`update` returns the ROP estimate in m/h.
    """

    #: Initial ROP variance, (m/s)^2: large, so the first samples are trusted (thesis: spikes at stand start).
    INITIAL_ROP_VAR = 1e-4

    def __init__(self, sigma_p_m_s2: float, sigma_m_m: float, rop0_m_h: float = 0.0) -> None:
        if not sigma_p_m_s2 > 0.0 or not sigma_m_m > 0.0:
            raise ValueError(f"Kalman noise std devs must be > 0, but got {sigma_p_m_s2!r}, {sigma_m_m!r}")
        self.sigma_p = sigma_p_m_s2
        self.sigma_m = sigma_m_m
        self._rop0_m_s = rop0_m_h / S_PER_H
        self._initialised = False
        self.h_m = 0.0
        self.rop_m_s = self._rop0_m_s
        self.p = [[0.0, 0.0], [0.0, 0.0]]

    def reset(self) -> None:
        self._initialised = False
        self.rop_m_s = self._rop0_m_s

    @property
    def rop_m_h(self) -> float:
        return self.rop_m_s * S_PER_H

    def update(self, position_m: float, dt_s: float) -> float:
        """Predict over ``dt_s`` then correct with the measured position; returns ROP in m/h."""
        if not self._initialised:
            self.h_m = position_m
            self.rop_m_s = self._rop0_m_s
            self.p = [[self.sigma_m**2, 0.0], [0.0, self.INITIAL_ROP_VAR]]
            self._initialised = True
            return self.rop_m_h
        dt = dt_s
        q = self.sigma_p**2
        # Predict: x = F x, P = F P F^T + Q with F = [[1, -dt], [0, 1]].
        h = self.h_m - dt * self.rop_m_s
        v = self.rop_m_s
        p00, p01, p11 = self.p[0][0], self.p[0][1], self.p[1][1]
        pp00 = p00 - 2.0 * dt * p01 + dt * dt * p11 + q * dt**4 / 4.0
        # Q = G G^T sigma_p^2 with G = [-dt^2/2, dt]: a downward-moving position makes the
        # off-diagonal negative (Eq. 17 prints it positive, which belongs to an upward-positive h).
        pp01 = p01 - dt * p11 - q * dt**3 / 2.0
        pp11 = p11 + q * dt * dt
        # Correct with y = h + v, R = sigma_m^2.
        s = pp00 + self.sigma_m**2
        k0 = pp00 / s
        k1 = pp01 / s
        innov = position_m - h
        self.h_m = h + k0 * innov
        self.rop_m_s = v + k1 * innov
        self.p = [[(1.0 - k0) * pp00, (1.0 - k0) * pp01], [(1.0 - k0) * pp01, pp11 - k1 * pp01]]
        return self.rop_m_h


class MovingAverage:
    """Mean of the last ``n`` values in O(1), re-summed every ``n`` pushes so rounding cannot drift."""

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"moving average length must be >= 1, but got {n}")
        self._values: deque[float] = deque(maxlen=n)
        self._sum = 0.0
        self._pushes = 0

    def push(self, value: float) -> float:
        if len(self._values) == self._values.maxlen:
            self._sum -= self._values[0]
        self._values.append(value)
        self._sum += value
        self._pushes += 1
        if self._pushes >= len(self._values):
            self._sum = math.fsum(self._values)
            self._pushes = 0
        return self.value

    @property
    def value(self) -> float:
        return self._sum / len(self._values) if self._values else math.nan


class LowPassFilter:
    """First-order low-pass ``y += dt/(tau+dt)*(x - y)`` (backward Euler), time constant ``tau_s``."""

    def __init__(self, tau_s: float, initial: float | None = None) -> None:
        if not tau_s >= 0.0:
            raise ValueError(f"low-pass time constant must be >= 0 s, but got {tau_s!r}")
        self.tau_s = tau_s
        self.value: float | None = initial

    def update(self, x: float, dt_s: float) -> float:
        if self.value is None:
            self.value = x
        else:
            self.value += dt_s / (self.tau_s + dt_s) * (x - self.value)
        return self.value
