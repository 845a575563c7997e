"""The controller's side of the Zenoh state contract: judging ``state/gateway``, building ``state/controller``."""

from __future__ import annotations

import math
from typing import Any

from controller.program_types import ProgramStatus
from gateway.contract.reports import ControllerStatus
from gateway.contract.states import HEALTHY_GATEWAY_STATES


def gateway_health(state: dict[str, Any]) -> tuple[bool, str]:
    """(healthy, reason) from a ``state/gateway`` map (its ``state`` field, case-insensitive)."""
    value = state.get("state")
    if not isinstance(value, str):
        return False, "state/gateway has no state field"
    if value.upper() in HEALTHY_GATEWAY_STATES and state.get("estop", False) is not True:
        return True, ""
    return False, f"gateway state {value}"


def _finite(x: float) -> float | None:
    """NaN/inf -> None: readers reject non-finite floats (gateway.contract.payloads)."""
    return x if math.isfinite(x) else None


def status_payload(status: ProgramStatus, seq: int, static: dict[str, Any] | None = None) -> dict[str, Any]:
    """The flat ``state/controller`` map (None where a value is undefined, e.g. MSE at ROP 0).

    ``static`` adds fixed fields of the run (seeker kind, preset, torque limit).
    """
    rep = status.seeker
    return ControllerStatus(
        t=status.t,
        seq=seq,
        phase=status.phase.value,
        reason=status.reason,
        wob0_kg=status.wob0_kg,
        rpm0=status.rpm0,
        wob_sp_kg=status.wob_sp_kg,
        rpm_sp=status.rpm_sp,
        wob_kg=status.wob_kg,
        rpm=status.rpm,
        torque_nm=status.torque_nm,
        rop_m_h=_finite(status.rop_m_h),
        mse_mpa=_finite(status.mse_mpa),
        objective=_finite(rep.objective),
        grad_wob=_finite(rep.g_wob),
        grad_rpm=_finite(rep.g_rpm),
        grad_torque_wob=_finite(rep.g_torque),
        torque_avg_nm=_finite(rep.t_avg),
        penalty_kg=_finite(rep.penalty_kg),
        adapting=rep.adapting,
        predictive_active=rep.predictive_active,
        reactive_active=rep.reactive_active,
        apriori_active=rep.apriori_active,
        rop_limit_active=rep.rop_limit_active,
        depth_m=status.depth_m,
        max_depth_m=status.max_depth_m,
        tag_pos_m=status.tag_pos_m,
        halts=status.halts,
        extra=dict(static or {}),
    ).to_map()
