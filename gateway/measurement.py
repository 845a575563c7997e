"""The ``meas`` map of one cycle, from the latest decoded frames and the control core's state.

Field names and units are the Zenoh contract (:class:`gateway.contract.payloads.Measurement`,
``docs/gateway.md``); no I/O here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gateway.contract.payloads import Measurement
from gateway.contract.states import TopdriveFault

if TYPE_CHECKING:
    from gateway.control import ControlCore


def build_measurement(core: ControlCore, now_s: float) -> Measurement:
    """``meas`` at rig time ``now_s`` (``seq`` is the core's current ``meas_seq``)."""
    s = core.signals
    load, hoist, td = s.get("LOADCELL", {}), s.get("HOIST_STATUS", {}), s.get("TOPDRIVE_STATUS", {})
    io, pump = s.get("INTERLOCKS", {}), s.get("PUMP_STATUS", {})
    hookload = load.get("hookload", 0.0)
    meas = Measurement(
        t=now_s, seq=core.meas_seq, wob_kg=hookload - core.tare_kg, hookload_kg=hookload,
        block_pos_m=hoist.get("position", 0.0), hoist_vel_m_s=hoist.get("velocity", 0.0),
        rpm=td.get("rpm", 0.0), torque_nm=td.get("torque", 0.0), flow_lpm=pump.get("flow", 0.0),
        on_bottom=core.on_bottom, wob_filt_kg=core.wob_filter.value or 0.0, tare_kg=core.tare_kg,
        state=str(core.decision.state), estop=bool(io.get("estop", 0)),
        upper_limit=bool(io.get("upper_limit", 0)), lower_limit=bool(io.get("lower_limit", 0)),
        target_depth=bool(io.get("target_depth", 0)), stall=bool(int(td.get("fault", 0)) & TopdriveFault.STALL),
        hoist_fault=int(hoist.get("fault", 0)), topdrive_fault=int(td.get("fault", 0)), speed=core.speed,
        lockstep=bool(s.get("RIG_CLOCK", {}).get("lockstep", 0)),
        extra={"hoist_cmd_m_s": core.velocity_out_m_s, "rpm_cmd": core.rpm_out,
               "torque_filt_nm": core.torque_filter.value or 0.0, "pressure_bar": pump.get("pressure", 0.0)},
    )
    return meas

