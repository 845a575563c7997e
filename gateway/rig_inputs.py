"""The rig as the gateway last heard it: decoded frames turned into one typed value.

:meth:`RigInputs.from_signals` is the one place that names the DBC's status signals (``hookload``,
``position``, ``fault``, ``estop`` …); everything downstream — the measurement, the reports —
reads typed fields with units. A frame never received leaves its fields at ``None`` (a number that
must be known) or at the safe default (no e-stop, no fault: the supervisor's status timeouts, not
these defaults, decide what a missing frame means).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from gateway.contract.states import DriveState, HoistFault, TopdriveFault

Signals = Mapping[str, Mapping[str, float]]


@dataclass(frozen=True, slots=True)
class RigInputs:
    """The latest value of every status signal (SI units, kg, rpm; positions positive down)."""

    hookload_kg: float | None
    loadcell_overload: bool
    block_pos_m: float | None
    hoist_vel_m_s: float
    hoist_state: int
    hoist_fault: HoistFault
    rpm: float
    torque_nm: float
    topdrive_state: int
    topdrive_fault: TopdriveFault
    estop: bool
    upper_limit: bool
    lower_limit: bool
    target_depth: bool
    flow_lpm: float
    pressure_bar: float
    clock_lockstep: bool

    @classmethod
    def from_signals(cls, signals: Signals) -> RigInputs:
        """Decode the per-frame signal maps of :class:`gateway.contract.codec.DecodedFrame`."""
        load = signals.get("LOADCELL", {})
        hoist = signals.get("HOIST_STATUS", {})
        td = signals.get("TOPDRIVE_STATUS", {})
        io = signals.get("INTERLOCKS", {})
        pump = signals.get("PUMP_STATUS", {})
        clock = signals.get("RIG_CLOCK", {})
        return cls(
            hookload_kg=load.get("hookload"),
            loadcell_overload=bool(load.get("overload", 0)),
            block_pos_m=hoist.get("position"),
            hoist_vel_m_s=hoist.get("velocity", 0.0),
            # A drive never heard from is not in FAULT: its status timeout is what stops the rig.
            hoist_state=int(hoist.get("state", DriveState.ENABLED)),
            hoist_fault=HoistFault(int(hoist.get("fault", 0))),
            rpm=td.get("rpm", 0.0),
            torque_nm=td.get("torque", 0.0),
            topdrive_state=int(td.get("state", DriveState.ENABLED)),
            topdrive_fault=TopdriveFault(int(td.get("fault", 0))),
            estop=bool(io.get("estop", 0)),
            upper_limit=bool(io.get("upper_limit", 0)),
            lower_limit=bool(io.get("lower_limit", 0)),
            target_depth=bool(io.get("target_depth", 0)),
            flow_lpm=pump.get("flow", 0.0),
            pressure_bar=pump.get("pressure", 0.0),
            clock_lockstep=bool(clock.get("lockstep", 0)),
        )
