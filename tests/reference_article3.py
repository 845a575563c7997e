"""Test oracle: a straight transcription of the models.md Section 1 reference procedure (plant + ES), for tests only.

This is the *test's* reference, written independently of ``controller`` and ``simrig``: the
Detournay law, the dysfunction penalty with the reference distance, first-order actuators, and
the ES loop exactly in the order models.md lists (numpy ``lstsq`` on 120-sample zero-initialised
buffers). Tests compare :class:`controller.es.WobRpmSeeker` in reference mode against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.81
R_MM = 12.25 * 25.4 / 2.0
AREA_MM2 = math.pi * R_MM**2

# zone: (a, b, c, active_when_above)
ZONES_A = [(-1.1, 1.135, 1.0, True), (0.5, -0.1, 1.0, False), (1.2, 0.1, 0.5, True)]
ZONES_B = [(-1.1, 1.2, 1.3, True), (0.5, -0.1, 1.3, False), (0.9, 0.1, 0.8, True)]


@dataclass(frozen=True)
class Rock:
    ucs: float
    zones: list[tuple[float, float, float, bool]]


ROCK_A = Rock(60.0, ZONES_A)
ROCK_B = Rock(50.0, ZONES_B)


def plant(wob: float, rpm: float, rock: Rock) -> tuple[float, float]:
    """ROP (m/h) and torque (N*m) of the extended model at applied WOB/RPM."""
    eta, zeta, kappa, mu, gam, l_mm = 0.35, 0.7, 5.0, 0.3, 1.0, 2.0
    sigma = rock.ucs
    eps = sigma / eta
    e0 = (1 - mu * gam * zeta) * eps
    s_star = zeta * eps + kappa * sigma
    e_star = eps + mu * gam * sigma * kappa
    wf_star = sigma * l_mm
    w_star = wf_star * (e_star - e0) / (e_star - eps)
    d_star = w_star / s_star
    t_star = w_star * e_star / s_star
    w = wob * G / R_MM
    if w < w_star:
        d = w / s_star
        t = w * e_star / s_star
    else:
        d = d_star + (w - w_star) / (zeta * eps)
        t = t_star + (w - w_star) / zeta
    wn, rn = wob / 20000.0, rpm / 200.0
    x = 0.0
    for a, b, c, above in rock.zones:
        line = b + a * rn
        active = wn > line if above else wn < line
        if active:
            rn_p = (wn + rn / a - b) / (a + 1 / a)
            wn_p = b + a * rn
            x += c * math.sqrt((wn - wn_p) ** 2 + (rn - rn_p) ** 2)
    if x <= 0:
        pen = 0.0
    elif x < 1:
        pen = 3 * x**2 - 2 * x**3
    else:
        pen = 1.0
    d = d * (1 - pen)
    rop = d * rpm / 60 * 3.6
    torque = t * R_MM**2 / 2 / 1000
    return rop, torque


def sq(i: int, t0: int, p: int) -> int:
    return 1 if (i - t0) % p < p / 2 else -1


def run(
    wob_sp0: float,
    rpm_sp0: float,
    n: int,
    *,
    rop_lim: float = 1e9,
    t_lim: float = 1e12,
    step_i: int | None = None,
    step_nm: float = 0.0,
) -> dict[str, np.ndarray]:
    """The reference loop i = 1..n; returns per-step arrays (applied WOB/RPM, T, ROP, setpoints, bases, grads)."""
    rock = ROCK_A
    wob = rpm = 0.0
    wob_sp, rpm_sp = wob_sp0, rpm_sp0
    wob_0, rpm_0 = wob_sp0, rpm_sp0
    bw, br, bt, bj = (np.zeros(120) for _ in range(4))
    g_wob = g_rpm = g_t = 0.0
    adapt_wob = adapt_rpm = 0.0
    e_sum = 0.0
    keys = ("wob", "rpm", "torque", "rop", "wob_sp", "rpm_sp", "wob0", "rpm0", "g_wob", "g_rpm")
    out: dict[str, list[float]] = {k: [] for k in keys}
    for i in range(1, n + 1):
        wob += (wob_sp - wob) / 4
        rpm += (rpm_sp - rpm) / 3
        rop, torque = plant(wob, rpm, rock)
        if step_i is not None and i >= step_i:
            torque += step_nm
        omega = rpm * 2 * math.pi / 60
        mse = wob * G / AREA_MM2 + torque * omega * 3600 / (rop * AREA_MM2)
        j = mse * (1 + (max(rop, rop_lim) - rop_lim) / (rop_lim * 10))
        for buf, v in ((bw, wob), (br, rpm), (bt, torque), (bj, j)):
            buf[:-1] = buf[1:]
            buf[-1] = v
        t_avg = bt.mean()
        if i > 60:
            if i > 180:
                design = np.column_stack([np.ones(120), bw, br])
                coef = np.linalg.lstsq(design, bj, rcond=None)[0]
                g_wob, g_rpm = coef[1], coef[2]
                g_t = np.linalg.lstsq(np.column_stack([np.ones(120), bw]), bt, rcond=None)[0][1]
                adapt_wob = _sat(g_wob - 0.001, 0.002) * 2.5
                adapt_rpm = _sat(g_rpm - 0.05, 0.1) * 0.02
            if t_avg + 200 * g_t * 2 > t_lim:
                adapt_wob = 0.0
            if torque > t_lim:
                adapt_wob = adapt_rpm = 0.0
                e = torque - t_lim
                e_sum += e
                lam = 0.05 * e + 0.001 * e_sum
            else:
                lam = 0.0
            wob_0 -= adapt_wob + lam
            wob_sp = wob_0 + 200 * sq(i, 60, 120)
            rpm_0 -= adapt_rpm
            rpm_sp = rpm_0 + 2 * sq(i, 60, 60)
        values = (wob, rpm, torque, rop, wob_sp, rpm_sp, wob_0, rpm_0, g_wob, g_rpm)
        for k, v in zip(keys, values, strict=True):
            out[k].append(v)
    return {k: np.asarray(v) for k, v in out.items()}


def _sat(s: float, b: float) -> float:
    return math.copysign(1.0, s) if abs(s) >= b else s / b
