"""The gateway against the simulated rig on a virtual bus, stepped deterministically, with real Zenoh.

WOB tracking in concrete A with the rig's noise, clamping, rejected commands (no motion),
watchdog -> safe stop and lift-off, e-stop latch and reset (Zenoh and interlock), drive status
timeout, bad frames, tare and config queryables, liveliness.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Iterator
from pathlib import Path

import can
import msgpack
import numpy as np
import pytest
from gateway_rig import RigHarness

from gateway.config import GatewayConfig
from gateway.contract.codec import RigCodec
from gateway.contract.payloads import HoistMode, pack
from simrig.drive import DriveState

STEP_S = 0.02


#: The drive profiles the behaviour tests run with (issue #12: the same behaviour over both).
PROFILES = ["rigbus", "cia402"]


@pytest.fixture
def rig() -> Iterator[RigHarness]:
    harness = RigHarness(seed=3)
    yield harness
    harness.close()


@pytest.fixture(params=PROFILES)
def any_rig(request: pytest.FixtureRequest) -> Iterator[RigHarness]:
    """The rig with either drive profile: rig.dbc drives, or CiA 402 drives (emulated, nodes 2 and 3)."""
    harness = RigHarness(seed=3, drives=request.param)
    yield harness
    harness.close()


@pytest.fixture(params=PROFILES)
def relayed_rig(request: pytest.FixtureRequest) -> Iterator[RigHarness]:
    harness = RigHarness(seed=4, relay=True, drives=request.param)
    yield harness
    harness.close()


def drill(rig: RigHarness, wob_kg: float, seconds: float, rpm: float = 200.0) -> list[tuple[float, float, float]]:
    """Hold ``wob_kg`` for ``seconds``; returns (t, wob_filt_kg from the gateway, true WOB) per step."""
    samples = []

    def command() -> None:
        rig.hoist(HoistMode.WOB, wob_kg)
        rig.topdrive(rpm)

    for i in range(round(seconds / STEP_S)):
        rig.step(1, command if i % 5 == 0 else None)
        samples.append((rig.t, rig.gateway.core.wob_filter.value or 0.0, rig.node.rig.state.wob_kg))
    return samples


def test_wob_mode_tracks_setpoint_steps_in_concrete_a(any_rig: RigHarness) -> None:
    rig = any_rig
    rig.tag_bottom()
    for setpoint in (20.0, 30.0, 15.0):
        samples = np.array(drill(rig, setpoint, 20.0))
        settled = samples[samples[:, 0] > samples[0, 0] + 10.0]  # the last 10 s of each step
        assert abs(settled[:, 1] - setpoint).max() < 2.0, setpoint  # filtered WOB, with the 3 kg load-cell noise
        assert abs(settled[:, 2].mean() - setpoint) < 0.5, setpoint  # true WOB on average
    assert rig.state == "ACTIVE"
    assert abs(rig.node.rig.state.rpm_true - 200.0) < 2.0
    # meas: one sample per rig step (the gateway published one per RIG_CLOCK), t on the rig clock
    assert rig.gateway.core.meas_seq == rig.gateway.health.cycles
    assert rig.gateway.health.cycles >= rig.node.steps - (2 if rig.cia402 else 0)  # (cia402: boot steps)
    ts = np.array([m.t for m in rig.meas])
    seqs = np.array([m.seq for m in rig.meas])
    assert np.allclose(np.diff(ts) / STEP_S, np.diff(seqs), atol=1e-4)  # seq and rig time advance together
    assert len(rig.meas) >= 0.99 * rig.node.steps  # meas is best effort (DROP), but nearly all arrive
    last = rig.meas[-1]
    assert last.on_bottom and last.state == "ACTIVE" and abs(last.wob_kg - (last.hookload_kg - 30.0)) < 1e-9
    assert abs(last.flow_lpm - rig.cfg.pump.flow_lpm) < 0.5  # the gateway runs the pump while drilling


def test_torque_limit_backs_the_autodriller_off() -> None:
    cfg = GatewayConfig(limits=dataclasses.replace(GatewayConfig().limits, max_torque_nm=4.0))
    rig = RigHarness(cfg, seed=8)
    try:
        rig.tag_bottom()
        samples = drill(rig, 40.0, 40.0)  # asks for 40 kg; 4 N.m allows about 27 kg on this bit
        tail = [s for s in samples if s[0] > samples[-1][0] - 10.0]
        mean_wob = float(np.mean([s[2] for s in tail]))
        assert 24.0 < mean_wob < 30.0
        assert abs(rig.gateway.core.torque_filter.value - 4.0) < 0.3
        assert rig.gateway.core.autodriller.components.torque_backoff_kg > 8.0
        assert rig.state == "ACTIVE" and not rig.node.rig.state.stall
    finally:
        rig.close()


def test_setpoints_are_clamped_and_counted(rig: RigHarness) -> None:
    rig.hoist(HoistMode.VELOCITY, -5.0)  # far beyond the hoist speed limit, upward
    rig.topdrive(5000.0)
    rig.step(100, lambda: (rig.hoist(HoistMode.VELOCITY, -5.0), rig.topdrive(5000.0)))
    lim = rig.cfg.limits
    s = rig.node.rig.state
    assert s.hoist_vel_m_s == pytest.approx(-lim.max_hoist_speed_m_s, rel=0.05)
    assert s.rpm_true <= lim.max_rpm + 1.0
    counters = rig.latest_state()["counters"]
    assert counters["clamps"]["velocity_m_s"] >= 1 and counters["clamps"]["rpm"] >= 1
    rig.hoist(HoistMode.WOB, 1e6)
    assert rig.gateway.core.hoist_cmd.wob_kg == lim.max_wob_kg


def test_travel_limit_stops_the_hoist(rig: RigHarness) -> None:
    def up() -> None:
        rig.hoist(HoistMode.VELOCITY, -0.02)
    rig.wait_for(lambda: rig.gateway.health.interlock_clamps > 0, steps=3000, every=up)
    rig.step(50, up)
    assert rig.gateway.core.velocity_out_m_s == 0.0 and rig.node.rig.state.hoist_vel_m_s == 0.0
    assert rig.node.rig.state.block_pos_true_m >= rig.cfg.limits.travel_min_m - 1e-3
    assert rig.state == "ACTIVE"  # an interlock clamp is not a fault
    rig.step(50, lambda: rig.hoist(HoistMode.VELOCITY, 0.002))  # moving away from the limit is allowed
    assert rig.node.rig.state.hoist_vel_m_s > 0.0


def test_top_drive_ramp_rate_limited(rig: RigHarness) -> None:
    rig.hoist(HoistMode.HOLD)
    rig.topdrive(200.0)
    rig.step(25, lambda: (rig.hoist(HoistMode.HOLD), rig.topdrive(200.0)))  # 0.5 s
    assert rig.gateway.core.rpm_out == pytest.approx(rig.cfg.limits.rpm_ramp_rpm_s * 0.5, abs=2.5)


def test_bad_commands_rejected_counted_and_never_acted_on(rig: RigHarness) -> None:
    rig.step(10)
    pos0 = rig.node.rig.state.block_pos_true_m
    key = rig.keys.cmd_hoist
    bad = [
        b"\x93\x01\x02",  # a msgpack list
        b"not msgpack at all \xc1",
        msgpack.packb({"mode": "velocity", "seq": 1, "t": rig.t, "velocity_m_s": math.nan}),
        msgpack.packb({"mode": "velocity", "seq": 2, "t": rig.t, "velocity_m_s": math.inf}),
        pack({"mode": "spin", "seq": 3, "t": rig.t}),
        pack({"mode": "velocity", "seq": 4, "t": rig.t, "velocity_m_s": "0.01"}),
        pack({"mode": "velocity", "seq": 5, "t": rig.t - 1.0, "velocity_m_s": 0.01}),  # stale
        pack({"mode": "velocity", "seq": 6, "t": rig.t + 1.0, "velocity_m_s": 0.01}),  # future
    ]
    for payload in bad:
        rig.put(key, payload)
    rig.step(50)
    assert rig.state == "IDLE"
    assert abs(rig.node.rig.state.block_pos_true_m - pos0) < 1e-9  # nothing moved
    counters = rig.latest_state()["counters"]
    assert counters["commands_rejected"] == {"malformed": 6, "stale": 1, "future": 1}
    assert counters["commands_rejected_by_key"] == {"hoist": 8}
    assert "hoist" not in counters["commands_accepted"]
    # an accepted command, then a replay of it and an older one: out of order, ignored
    rig.hoist(HoistMode.VELOCITY, 0.0, seq=10)
    rig.hoist(HoistMode.VELOCITY, 0.01, seq=10)
    rig.hoist(HoistMode.VELOCITY, 0.01, seq=9)
    rig.step(20, lambda: rig.hoist(HoistMode.VELOCITY, 0.0, seq=rig.next_seq("hoist") + 10))
    assert abs(rig.node.rig.state.block_pos_true_m - pos0) < 1e-9
    assert rig.latest_state()["counters"]["commands_rejected"]["out_of_order"] == 2


def test_watchdog_stops_lowering_then_lifts_off_then_spins_down(any_rig: RigHarness) -> None:
    rig = any_rig
    rig.tag_bottom()
    drill(rig, 20.0, 12.0)
    time.sleep(0.1)  # let any late Zenoh delivery land before the reference time is taken
    rig.gateway.poll()
    t_last = rig.gateway.core.hoist_cmd_time_s  # rig time of the last accepted command
    pos_at_stop = None
    lowering_stopped_at = None
    lifted_off_at = None
    phases = []
    for _ in range(round(60.0 / STEP_S)):
        rig.step()
        phases.append(str(rig.gateway.core.decision.phase))
        s = rig.node.rig.state
        if lowering_stopped_at is None and s.hoist_vel_m_s <= 0.0:
            lowering_stopped_at = rig.t
            pos_at_stop = s.block_pos_true_m
        if lifted_off_at is None and lowering_stopped_at is not None and s.wob_kg == 0.0:
            lifted_off_at = rig.t
        if rig.state == "IDLE":
            break
    assert lowering_stopped_at is not None and lowering_stopped_at - t_last <= rig.cfg.timeouts.watchdog_s + 1e-6
    assert lowering_stopped_at - t_last > rig.cfg.timeouts.watchdog_s / 2  # it did wait for the timeout
    assert lifted_off_at is not None
    s = rig.node.rig.state
    assert pos_at_stop - s.block_pos_true_m >= rig.cfg.safe_stop.clearance_m  # lifted above the bottom
    assert not s.on_bottom and abs(s.rpm_true) < 2.0 and rig.state == "IDLE"
    rig.step(100)
    assert rig.node.rig.state.flow_lpm < 0.5  # and stops it in IDLE
    reasons = {r for st in rig.states for r in st["reasons"]}
    assert "watchdog" in reasons
    sequence = [p for p, _ in itertools.groupby(phases)]
    assert sequence == ["NONE", "HALT", "LIFT_OFF", "SPIN_DOWN", "NONE"]
    # resuming needs a fresh command stream: an old command is stale and rejected
    rig.hoist(HoistMode.WOB, 20.0, t=t_last)
    assert rig.state == "IDLE"
    rig.hoist(HoistMode.VELOCITY, 0.001)
    assert rig.state == "ACTIVE"


def test_zenoh_estop_latches_until_reset(any_rig: RigHarness) -> None:
    rig = any_rig
    rig.tag_bottom()
    drill(rig, 15.0, 4.0)
    rig.estop()
    assert rig.state == "ESTOP"
    rig.step(25)
    s = rig.node.rig.state
    assert s.hoist_vel_m_s == 0.0 and s.hoist_state is DriveState.DISABLED
    assert s.rpm_true < 100.0  # the top drive ramps down at once (disabled)
    drill(rig, 15.0, 2.0)  # a live command stream does not clear the latch
    assert rig.state == "ESTOP"
    assert rig.latest_state()["counters"]["commands_rejected"]["not_ready"] > 0
    rig.step(250)
    assert rig.state == "ESTOP" and rig.node.rig.state.rpm_true < 1.0
    rig.reset()
    assert rig.state == "IDLE"
    rig.hoist(HoistMode.VELOCITY, -0.001)
    rig.step(5, lambda: rig.hoist(HoistMode.VELOCITY, -0.001))
    assert rig.state == "ACTIVE" and rig.node.rig.state.hoist_vel_m_s < 0.0


def test_estop_latch_survives_a_gateway_restart(tmp_path: Path) -> None:
    latch = tmp_path / "gateway-sim0.estop"
    first = RigHarness(seed=5, latch_path=str(latch))
    try:
        first.hoist(HoistMode.VELOCITY, 0.001)
        first.step(5)
        first.estop()
        first.step(2)
        assert first.state == "ESTOP" and latch.exists()
    finally:
        first.close()
    second = RigHarness(seed=6, latch_path=str(latch))  # a restarted gateway
    try:
        assert second.state == "ESTOP" and "estop:persisted" in second.gateway.core.decision.reasons
        second.step(25, lambda: second.hoist(HoistMode.VELOCITY, 0.001))
        assert second.state == "ESTOP" and second.node.rig.state.hoist_vel_m_s == 0.0
        second.reset()
        assert second.state == "IDLE" and not latch.exists()
    finally:
        second.close()


def test_interlock_estop_latches_and_reset_needs_release(any_rig: RigHarness) -> None:
    rig = any_rig
    rig.hoist(HoistMode.VELOCITY, 0.001)
    rig.step(5)
    rig.node.press_estop()
    rig.step(3)
    assert rig.state == "ESTOP" and "estop:interlock" in rig.gateway.core.decision.reasons
    rig.reset()
    rig.step(3)
    assert rig.state == "ESTOP"  # still pressed
    rig.node.release_estop()
    rig.step(3)
    assert rig.state == "ESTOP"  # released but latched
    rig.reset()
    rig.step(3)
    assert rig.state == "IDLE"
    assert rig.node.rig.state.hoist_state is not DriveState.ESTOP  # the reset pulse reached the drives


def test_drive_status_timeout_safe_stops(relayed_rig: RigHarness) -> None:
    rig = relayed_rig
    rig.tag_bottom()
    drill(rig, 15.0, 3.0)
    assert rig.state == "ACTIVE"
    if rig.cia402:  # the top drive's TPDOs (0x180 / 0x280 + node id) carry its status
        rig.relay.dropped_ids |= {0x180 + rig.cfg.drives.topdrive.node_id, 0x280 + rig.cfg.drives.topdrive.node_id}
    else:
        rig.relay.dropped_ids.add(RigCodec().frame_id("TOPDRIVE_STATUS"))
    t_cut = rig.t
    rig.wait_for(lambda: rig.state == "SAFE_STOP", steps=20,
                 every=lambda: rig.hoist(HoistMode.WOB, 15.0))
    assert rig.t - t_cut <= rig.cfg.timeouts.status_timeout_s + 2 * STEP_S + 1e-9  # (rig times are sums of 0.02)
    assert "status_timeout:TOPDRIVE_STATUS" in rig.gateway.core.decision.reasons
    rig.step(100)
    assert rig.node.rig.state.rpm_true < 100.0  # spun down although its status is unseen
    assert rig.gateway.core.frame_age_s("TOPDRIVE_STATUS") > 1.0
    assert rig.latest_state()["frame_ages_s"]["TOPDRIVE_STATUS"] > 1.0


def test_unknown_and_corrupt_frames_counted_and_ignored(rig: RigHarness) -> None:
    codec = RigCodec()
    rig.step(10)
    injector = can.Bus(interface="virtual", channel=rig.node_bus.channel_info.split()[-1])
    try:
        good = codec.encode_message("LOADCELL", {"hookload": 400.0, "overload": 0}, counter=200)
        bad_crc = bytearray(good.data)
        bad_crc[7] ^= 0xFF
        frames = [
            can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False),
            can.Message(arbitration_id=good.arbitration_id, data=bytes(bad_crc), is_extended_id=False),
            can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data[:6]), is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF, data=bytes(8), is_extended_id=True),
            can.Message(is_error_frame=True),
        ]
        for msg in frames:
            injector.send(msg)
        rig.step(1)
        counters = rig.latest_state()["counters"]
        assert counters["bad_frames"] == {"unknown_id": 2, "crc": 1, "bad_length": 1}
        assert counters["crc_errors"] == 1 and counters["error_frames"] == 1
        # a replayed frame (same counter as one already seen) is a counter error
        injector.send(good)
        rig.step(1)
        injector.send(good)
        rig.step(1)
        assert rig.latest_state()["counters"]["counter_errors"] >= 1
    finally:
        injector.shutdown()
    rig.step(10)
    assert rig.meas[-1].hookload_kg < 100.0  # the forged 400 kg did not stick
    assert rig.state == "IDLE"


def test_tare_only_off_bottom_and_config_query(rig: RigHarness) -> None:
    rig.step(100)
    reply = rig.query(rig.keys.tare)
    assert reply["ok"] is True and abs(reply["tare_kg"] - 30.0) < 10.0
    rig.tag_bottom()
    drill(rig, 15.0, 4.0)
    tare = rig.gateway.core.tare_kg
    reply = rig.query(rig.keys.tare)
    assert reply["ok"] is False and "on bottom" in reply["error"] and rig.gateway.core.tare_kg == tare
    config = rig.query(rig.keys.config_gateway)
    assert config["rig_id"] == "sim0" and config["dbc_sha256"] == RigCodec().dbc_sha256
    assert config["limits"]["max_wob_kg"] == GatewayConfig().limits.max_wob_kg
    assert config["timeouts"]["watchdog_s"] == 0.5 and config["contract_version"] == "v0"


def test_liveliness_token(rig: RigHarness) -> None:
    replies = list(rig.client.liveliness().get(rig.keys.alive_gateway, timeout=2.0))
    assert [str(r.ok.key_expr) for r in replies if r.ok is not None] == [rig.keys.alive_gateway]


def test_state_gateway_contract_fields(rig: RigHarness) -> None:
    rig.step(10)
    st = rig.latest_state()
    for field in ("t", "seq", "state", "phase", "reasons", "watchdog", "can", "can_outages", "frame_ages_s",
                  "counters"):
        assert field in st
    assert st["can"]["link_up"] is True and st["can"]["clock_source"] == "rig_clock"
    assert st["frame_ages_s"]["LOADCELL"] <= STEP_S
