"""The lab plant's static objective and its optimum, from the model (for ``t95_s`` / ``optimum_wob0_kg``).

The bench judges a run against the plant it drilled: the objective the controller optimised,
evaluated on the *model* (no noise, steady state) at the controller's base WOB0 / RPM0:

* ``rop_mu_wob`` (the WOB seeker, Article 2): ``J = ROP_sim - mu*WOB`` in cm/min, maximised;
* ``mse`` (the WOB+RPM seeker, Article 3): Teale's MSE in MPa, minimised;
* ``rop_over_mse``: ``ROP/MSE`` in (m/h)/MPa, maximised.

``ROP_sim`` is the rock law's ROP after the founder layer when the layer has it on (Eq. 17; the
controller sees that ROP in both founder modes). Optima are brute force on a grid within the
WOB limit, the RPM range and (if given) the torque limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.objectives import bit_area_mm2, mse_mpa, rop_over_mse
from simrig.bitrock import LabBitRock
from simrig.founder import founder_rop

#: Lab bit diameter (2.8 cm two-wing PDC), in.
LAB_BIT_IN = 2.8 / 2.54
#: cm/min -> m/h.
M_H_PER_CM_MIN = 60.0 / 100.0
#: Objectives the controller can optimise, and whether each is maximised.
MAXIMISED = {"rop_mu_wob": True, "mse": False, "rop_over_mse": True}


def lab_objective(rock: LabBitRock, founder: bool, objective: str, wob_kg: float, rpm: float,
                  mu: float = 0.1) -> float:
    """The model's objective at ``(wob_kg, rpm)``; ``inf``/``-inf`` where undefined (no ROP)."""
    raw = rock.rop_cm_min(wob_kg, rpm)
    rop_cm_min = founder_rop(raw) if founder and raw > 0.0 else raw
    if objective == "rop_mu_wob":
        return rop_cm_min - mu * wob_kg
    rop_m_h = rop_cm_min * M_H_PER_CM_MIN
    mse = mse_mpa(wob_kg, rpm, rock.torque_nm(wob_kg, rpm), rop_m_h, bit_area_mm2(LAB_BIT_IN))
    if objective == "mse":
        return mse
    if objective == "rop_over_mse":
        return rop_over_mse(rop_m_h, mse)
    raise ValueError(f"unknown objective {objective!r}")


@dataclass(frozen=True)
class Optimum:
    wob_kg: float
    rpm: float
    objective: float


def lab_optimum(rock: LabBitRock, founder: bool, objective: str, rpm: float, *, wob_max_kg: float = 45.0,
                rpm_range: tuple[float, float] | None = None, torque_limit_nm: float | None = None,
                wob_step_kg: float = 0.05, rpm_step: float = 1.0) -> Optimum:
    """Best ``(WOB, RPM)`` on a grid: RPM fixed at ``rpm`` unless ``rpm_range`` is given."""
    sign = 1.0 if MAXIMISED[objective] else -1.0
    rpms = [rpm] if rpm_range is None else [
        rpm_range[0] + k * rpm_step for k in range(int((rpm_range[1] - rpm_range[0]) / rpm_step) + 1)]
    best = Optimum(math.nan, math.nan, -math.inf * sign)
    n_wob = int(wob_max_kg / wob_step_kg)
    for r in rpms:
        for k in range(1, n_wob + 1):
            w = k * wob_step_kg
            if torque_limit_nm is not None and rock.torque_nm(w, r) > torque_limit_nm:
                break
            j = lab_objective(rock, founder, objective, w, r)
            if math.isfinite(j) and sign * j > sign * best.objective:
                best = Optimum(w, r, j)
    return best
