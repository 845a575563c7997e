"""The gateway's publications are pure functions of frozen snapshots; one typed decoder of the frames."""

from __future__ import annotations

import dataclasses

import pytest

from gateway.autodriller import AutodrillerComponents
from gateway.contract.payloads import HoistCommand, HoistMode
from gateway.contract.states import DriveState, GatewayState, HoistFault, SafeStopPhase, TopdriveFault
from gateway.measurement import build_measurement
from gateway.report import state_report
from gateway.rig_inputs import RigInputs
from gateway.snapshot import CoreSnapshot, LinkSnapshot

SIGNALS = {
    "LOADCELL": {"hookload": 62.5, "overload": 0.0},
    "HOIST_STATUS": {"position": 0.41, "velocity": 0.002, "state": 1.0, "fault": 8.0},
    "TOPDRIVE_STATUS": {"rpm": 199.5, "torque": 3.2, "state": 2.0, "fault": 2.0},
    "INTERLOCKS": {"estop": 1.0, "upper_limit": 0.0, "lower_limit": 1.0, "target_depth": 0.0},
    "PUMP_STATUS": {"flow": 10.0, "pressure": 1.5},
    "RIG_CLOCK": {"time": 12.34, "speed": 1.0, "lockstep": 1.0},
}


def test_rig_inputs_decode_every_status_signal_with_units() -> None:
    rig = RigInputs.from_signals(SIGNALS)
    assert rig.hookload_kg == 62.5 and rig.block_pos_m == 0.41 and rig.hoist_vel_m_s == 0.002
    assert rig.hoist_fault == HoistFault.OVERLOAD and rig.topdrive_fault == TopdriveFault.STALL
    assert rig.topdrive_state == DriveState.FAULT and rig.estop and rig.lower_limit and not rig.upper_limit
    assert rig.flow_lpm == 10.0 and rig.pressure_bar == 1.5 and rig.clock_lockstep


def test_missing_frames_leave_unknown_numbers_none_and_no_fault() -> None:
    rig = RigInputs.from_signals({})
    assert rig.hookload_kg is None and rig.block_pos_m is None
    assert not rig.estop and not rig.hoist_fault and rig.hoist_state != DriveState.FAULT


def test_unknown_fault_bits_are_kept_not_dropped() -> None:
    rig = RigInputs.from_signals({"TOPDRIVE_STATUS": {"fault": 0xA2}})
    assert int(rig.topdrive_fault) == 0xA2 and TopdriveFault.STALL in rig.topdrive_fault


def _snapshot(**kw: object) -> CoreSnapshot:
    base = CoreSnapshot(
        t_s=12.34, meas_seq=7, inputs=RigInputs.from_signals(SIGNALS), tare_kg=40.0, wob_filt_kg=21.0,
        torque_filt_nm=3.1, on_bottom=True, state=GatewayState.ACTIVE, phase=SafeStopPhase.NONE, reasons=(),
        speed=1.0, link_up=True, hoist_cmd=HoistCommand(HoistMode.WOB, 3, 12.3, wob_kg=20.0), hoist_cmd_age_s=0.04,
        lockstep=True,
        rpm_target=200.0, rpm_out=199.0, velocity_out_m_s=0.0015, frame_ages_s={"LOADCELL": 0.0},
        autodriller=AutodrillerComponents(20.0, -1.0, 0.0, 0.0, 0.0, 0.0015, 0.0, False),
    )
    return dataclasses.replace(base, **kw)


def test_meas_is_a_pure_function_of_the_snapshot() -> None:
    snap = _snapshot()
    a, b = build_measurement(snap, 12.34), build_measurement(snap, 12.34)
    assert a == b
    assert a.wob_kg == pytest.approx(22.5) and a.seq == 7 and a.stall and a.hoist_fault == 8 and a.lockstep
    assert a.extra["hoist_cmd_m_s"] == 0.0015 and a.state == "ACTIVE"


def test_state_report_is_a_pure_function_of_the_snapshots() -> None:
    link = LinkSnapshot(channel="virtual", clock_source="rig_clock", backoff_s=0.1, reconnects=0, open_failures=0,
                        outages=[], counters={"frames_rx": 5})
    a = state_report(_snapshot(), link, 0.5, seq=9, wall_t=1.0)
    assert a == state_report(_snapshot(), link, 0.5, seq=9, wall_t=1.0)
    assert a["hoist_mode"] == "wob" and a["wob_setpoint_kg"] == 20.0 and a["watchdog"]["hoist_cmd_age_s"] == 0.04
    stopped = state_report(_snapshot(state=GatewayState.SAFE_STOP, reasons=("watchdog",)), link, 0.5, 10, 1.0)
    assert stopped["hoist_mode"] == "" and stopped["watchdog"]["tripped"] is True
