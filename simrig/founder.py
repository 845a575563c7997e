"""The simulated-founder layer of Article 2 (Eq. 17): ROP flattens out above 7 cm/min.

The lab rig cannot reach real bit foundering (its top drive stalls first), so the thesis
emulates it:

    ROP_sim = ROP                                   for ROP <= ROP_threshold
    ROP_sim = ROP - c · (ROP - ROP_threshold)^d     for ROP >  ROP_threshold

with ROP in **cm/min**, ROP_threshold = 7 cm/min, c = 0.35, d = 1.5. The exponent makes the
formula unit-dependent, so :func:`founder_rop` works in cm/min and :func:`founder_rop_m_s`
converts. ROP_sim peaks at ≈ 8.2 cm/min (raw ≈ 10.6 cm/min) and falls beyond; it is clipped at
0 (the formula turns negative above ≈ 23.5 cm/min raw, which only very high RPM reaches).
"""

from __future__ import annotations

from simrig.bitrock import CM_MIN_TO_M_S, M_S_TO_CM_MIN

#: Founder threshold of Article 2, cm/min.
THRESHOLD_CM_MIN = 7.0
#: Eq. 17 coefficient c (cm/min)^(1-d).
C = 0.35
#: Eq. 17 exponent d.
D = 1.5


def founder_rop(rop: float, threshold: float = THRESHOLD_CM_MIN, c: float = C, d: float = D) -> float:
    """Eq. 17 with every ROP in cm/min: the foundered ROP (≥ 0) for a raw ROP ``rop``."""
    if rop <= threshold:
        return rop
    return max(0.0, rop - c * (rop - threshold) ** d)


def founder_rop_m_s(rop_m_s: float, threshold_cm_min: float = THRESHOLD_CM_MIN, c: float = C, d: float = D) -> float:
    """Eq. 17 for a ROP in m/s (converted to cm/min and back)."""
    return founder_rop(rop_m_s * M_S_TO_CM_MIN, threshold_cm_min, c, d) * CM_MIN_TO_M_S
