"""The ``meas`` map of one cycle: a pure function of the control core's snapshot.

Field names and units are the Zenoh contract (:class:`gateway.contract.payloads.Measurement`,
``docs/gateway.md``); no I/O here.
"""

from __future__ import annotations

from gateway.contract.payloads import Measurement
from gateway.contract.states import TopdriveFault
from gateway.snapshot import CoreSnapshot


def build_measurement(snap: CoreSnapshot, now_s: float) -> Measurement:
    """``meas`` at rig time ``now_s`` (``seq`` is the snapshot's ``meas_seq``)."""
    rig = snap.inputs
    hookload = rig.hookload_kg if rig.hookload_kg is not None else 0.0
    return Measurement(
        t=now_s, seq=snap.meas_seq, wob_kg=hookload - snap.tare_kg, hookload_kg=hookload,
        block_pos_m=rig.block_pos_m if rig.block_pos_m is not None else 0.0, hoist_vel_m_s=rig.hoist_vel_m_s,
        rpm=rig.rpm, torque_nm=rig.torque_nm, flow_lpm=rig.flow_lpm,
        on_bottom=snap.on_bottom, wob_filt_kg=snap.wob_filt_kg, tare_kg=snap.tare_kg,
        state=str(snap.state), estop=rig.estop, upper_limit=rig.upper_limit, lower_limit=rig.lower_limit,
        target_depth=rig.target_depth, stall=TopdriveFault.STALL in rig.topdrive_fault,
        hoist_fault=int(rig.hoist_fault), topdrive_fault=int(rig.topdrive_fault), speed=snap.speed,
        lockstep=snap.lockstep,
        extra={"hoist_cmd_m_s": snap.velocity_out_m_s, "rpm_cmd": snap.rpm_out,
               "torque_filt_nm": snap.torque_filt_nm, "pressure_bar": rig.pressure_bar},
    )
