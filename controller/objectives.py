"""Objective functions J of the thesis: ROP - mu*WOB, Teale's MSE, the ROP-limit modified MSE and ROP/MSE.

Units: WOB kg, RPM rev/min, torque N*m, ROP m/h, MSE MPa, bit diameter in inches. All functions
are pure; an undefined value (ROP <= 0 in an MSE) is returned as ``math.inf`` so callers can test
``math.isfinite`` instead of catching.
"""

from __future__ import annotations

import math

#: Gravitational acceleration used by the thesis and the reference implementation, m/s^2.
G_M_S2 = 9.81
#: Millimetres per inch.
MM_PER_IN = 25.4


def bit_area_mm2(bit_diameter_in: float) -> float:
    """Bit face area ``pi*r^2`` in mm^2 (12 1/4 in: 76037.79 mm^2)."""
    r_mm = bit_diameter_in * MM_PER_IN / 2.0
    return math.pi * r_mm * r_mm


def rop_minus_mu_wob(rop: float, wob_kg: float, mu: float) -> float:
    """Article 1/2 Eq. (2): ``J = ROP - mu*WOB`` (maximised), in the unit of ``rop``; ``mu`` in rop-unit/kg."""
    return rop - mu * wob_kg


def mse_mpa(wob_kg: float, rpm: float, torque_nm: float, rop_m_h: float, bit_area: float) -> float:
    """Teale's MSE, Article 3 Eq. (6), in MPa: ``WOB*g/A + T*omega*3600/(ROP*A)`` with ``A`` in mm^2.

    This is the reference implementation's arithmetic (omega = RPM*2*pi/60); Eq. (6)'s
    ``120*RPM*T/(r^2*ROP)`` is the same quantity in other units. ``inf`` when ROP <= 0.
    """
    if not rop_m_h > 0.0:
        return math.inf
    omega_rad_s = rpm * 2.0 * math.pi / 60.0
    return wob_kg * G_M_S2 / bit_area + torque_nm * omega_rad_s * 3600.0 / (rop_m_h * bit_area)


def rop_limit_mse(mse: float, rop_m_h: float, rop_limit_m_h: float, rho: float) -> float:
    """Article 3 Eq. (13) / thesis Eq. (3.10): ``J = MSE*(1 + rho*max(0, ROP - ROP_lim)/ROP_lim)`` (minimised)."""
    if math.isinf(rop_limit_m_h):
        return mse
    return mse * (1.0 + rho * max(0.0, rop_m_h - rop_limit_m_h) / rop_limit_m_h)


def reference_rop_limit_mse(mse: float, rop_m_h: float, rop_limit_m_h: float) -> float:
    """Eq. (13) with the reference implementation's arithmetic: ``MSE*(1 + (max(ROP,lim)-lim)/(lim*10))``.

    Numerically rho = 0.1, but the operations are in the reference order so published runs
    reproduce bit for bit. An infinite limit (no constraint) returns ``mse``, exactly what any
    large finite limit gives.
    """
    if math.isinf(rop_limit_m_h):
        return mse
    return mse * (1.0 + (max(rop_m_h, rop_limit_m_h) - rop_limit_m_h) / (rop_limit_m_h * 10.0))


def rop_over_mse(rop_m_h: float, mse: float) -> float:
    """Thesis Section 5.2 objective ``ROP/MSE`` in (m/h)/MPa (maximised); 0 when the MSE is undefined."""
    if not math.isfinite(mse) or not mse > 0.0:
        return 0.0
    return rop_m_h / mse
