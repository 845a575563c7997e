"""The seeker of the models.md Section 1 reference procedure: the product's WOB+RPM seeker with the reference's parts.

The published Article 3 figures come from the authors' implementation, which differs from the
thesis text (the product default) in small rules. None of them is a switch inside the seeker;
this module assembles them (thesis text -> reference):

* reactive integral ``Psi``: reset after recovery (Eq. 19) -> never reset
  (tuning ``reactive_reset=NEVER``);
* reactive branch: freezes WOB adaptation -> WOB and RPM (tuning ``freeze_rpm_on_reactive=True``);
* reactive PI: ``T >= T_lim``, ``Kp*e + Ki*Psi*dt`` -> ``T > T_lim``, ``Kp*e + Ki*Psi``
  (part ``ReactivePI(reference_arithmetic=True)``);
* predictive gate: ``>=`` -> ``>`` (part ``PredictiveGate(strict=True)``);
* windows: start empty -> start filled with zeros (part ``SlidingMoments(prefill_zeros=True)``);
* Eq. (13): ``MSE*(1 + rho*max(0, ROP-lim)/lim)`` -> ``MSE*(1 + (max(ROP,lim)-lim)/(lim*10))``
  (part :func:`reference_rop_limit`);
* a-priori limits: WOB, RPM >= 0 (clamped) -> none (tuning ``limits=NO_LIMITS``).

Both run the gate in both directions (Article 3 Eq. 16, the preset's ``gate_both_directions``).
The procedure is defined at ``dt = 1`` s, where ``gamma*sat(...)*dt`` and the reference's
``gamma*sat(...)`` are the same numbers.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

from controller.constraints import AprioriLimits, PredictiveGate, ReactivePI, ReactiveReset
from controller.lsq import SlidingMoments
from controller.objectives import reference_rop_limit_mse
from controller.seeker_parts import SeekerParts
from controller.wob_rpm_seeker import WobRpmSeeker
from gateway.contract.errors import ConfigError

#: rho of Eq. (13) that the reference arithmetic ``(max(ROP,lim)-lim)/(lim*10)`` hard-codes.
REFERENCE_RHO = 0.1


def reference_rop_limit(mse: float, rop_m_h: float, rop_limit_m_h: float, rho: float) -> float:
    """Eq. (13) in the reference's order of operations (its rho is 0.1; the seeker checks the tuning agrees)."""
    return reference_rop_limit_mse(mse, rop_m_h, rop_limit_m_h)


#: The reference implementation's building blocks.
REFERENCE_PARTS = SeekerParts(
    window=partial(SlidingMoments, prefill_zeros=True),
    gate=partial(PredictiveGate, strict=True),
    reactive=partial(ReactivePI, reference_arithmetic=True),
    rop_limit=reference_rop_limit,
)

#: The reference procedure clamps nothing: limits that never bite.
NO_LIMITS = AprioriLimits(wob_min_kg=-math.inf, rpm_min=-math.inf)


def reference_article3_seeker(wob0: float = 8000.0, rpm0: float = 60.0, **overrides: Any) -> WobRpmSeeker:
    """``WobRpmSeeker.article3`` assembled as the models.md Section 1 reference procedure (drive it at dt = 1 s).

    ``overrides`` are :class:`controller.wob_rpm_seeker.WobRpmSeekerConfig` fields as for
    ``article3`` (``torque_limit_nm=10000``, ``rop_limit_m_h=20``, ``formation_guard=...``).
    """
    tuning: dict[str, Any] = {
        "reactive_reset": ReactiveReset.NEVER,
        "freeze_rpm_on_reactive": True,
        "limits": NO_LIMITS,
        **overrides,
    }
    seeker = WobRpmSeeker.article3(wob0, rpm0, parts=REFERENCE_PARTS, **tuning)
    if seeker.config.rho != REFERENCE_RHO:
        raise ConfigError(f"the reference Eq. (13) arithmetic has rho = {REFERENCE_RHO}, but got {seeker.config.rho}")
    return seeker
