"""The thesis' simulated-founder layer as the rig software applied it (Article 2 Eq. 17), for the controller.

On the real lab rig the founder layer was a piece of the control program: the bit drilled at the
raw ROP and only the optimiser saw ``ROP_sim = ROP - c*(ROP - ROP_th)^d`` above ``ROP_th`` (ROP
in cm/min; 7 cm/min, c = 0.35, d = 1.5). With ``[program] founder_layer = true`` (``controller run
--founder-layer``, ``simrig bench --founder measured``) the drilling program gives the seeker the
Kalman ROP passed through this layer; ``simrig`` can instead apply the same formula physically
(``--founder physical``: the bit itself drills slower). Pure.
"""

from __future__ import annotations

from gateway.contract.units import CM_MIN_PER_M_H

#: Founder threshold of Article 2, cm/min.
THRESHOLD_CM_MIN = 7.0
#: Eq. 17 coefficient c, (cm/min)^(1-d).
C = 0.35
#: Eq. 17 exponent d.
D = 1.5


def founder_layer_m_h(rop_m_h: float, threshold_cm_min: float = THRESHOLD_CM_MIN, c: float = C,
                      d: float = D) -> float:
    """Eq. 17 on a ROP in m/h (evaluated in cm/min, where its constants are defined); never below 0."""
    rop = rop_m_h * CM_MIN_PER_M_H
    if rop <= threshold_cm_min:
        return rop_m_h
    return max(0.0, rop - c * (rop - threshold_cm_min) ** d) / CM_MIN_PER_M_H
