"""Frozen views of the gateway that its publications are pure functions of.

- :class:`CoreSnapshot` — the control core after a cycle (:meth:`gateway.control.ControlCore.snapshot`):
  rig inputs, filters, tare, decision, commands in force, outputs;
- :class:`LinkSnapshot` — the I/O side (:meth:`gateway.bridge.Gateway.link_snapshot`): CAN link,
  clock source, counters.

``meas`` is :func:`gateway.measurement.build_measurement` of a core snapshot; ``state/gateway`` is
:func:`gateway.report.state_report` of both. Nothing here refers back to the objects it was taken
from, so the report code cannot reach into them (and no import cycle is needed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gateway.autodriller import AutodrillerComponents
from gateway.contract.payloads import HoistCommand
from gateway.contract.states import GatewayState, SafeStopPhase
from gateway.rig_inputs import RigInputs


@dataclass(frozen=True, slots=True)
class CoreSnapshot:
    """The control core's state at rig time ``t_s`` (None: no rig time yet)."""

    t_s: float | None
    meas_seq: int
    inputs: RigInputs
    tare_kg: float
    wob_filt_kg: float
    torque_filt_nm: float
    on_bottom: bool
    state: GatewayState
    phase: SafeStopPhase
    reasons: tuple[str, ...]
    speed: float
    link_up: bool
    hoist_cmd: HoistCommand | None
    hoist_cmd_age_s: float | None  # rig s since the stamp of the hoist command in force
    lockstep: bool  # the rig asks for lock-step and the gateway's config allows it
    rpm_target: float
    rpm_out: float
    velocity_out_m_s: float
    frame_ages_s: dict[str, float | None]
    autodriller: AutodrillerComponents


@dataclass(frozen=True, slots=True)
class LinkSnapshot:
    """The gateway's I/O side: where the CAN link stands and what the loops counted."""

    channel: str
    clock_source: str
    backoff_s: float
    reconnects: int
    open_failures: int
    outages: list[dict[str, Any]]
    counters: dict[str, Any]
    lockstep: dict[str, Any] = field(default_factory=dict)
    drives: dict[str, Any] = field(default_factory=dict)
