"""The drilling program against the in-process lab plant, at fixed 50 Hz steps (no sleeps).

The plant is :class:`simrig.plant.LabRig`; between program and plant sits the gateway's own
autodriller and WOB filter (``gateway.autodriller``), as the real gateway does it, and the
gateway's tare rule (refused on bottom or in WOB mode; tare = one hook-load sample).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import pytest

from controller.program import SILENT, Commands, DrillingProgram, Phase, ProgramConfig
from controller.runconfig import ControllerConfig, SeekerSettings, build_program
from gateway.autodriller import Autodriller, LowPass
from gateway.config import GatewayConfig
from gateway.contract.payloads import HoistMode, Measurement
from simrig.labconfig import LabRigConfig
from simrig.plant import LabRig

DT_S = 0.02


@dataclass
class Bench:
    """LabRig + the gateway's autodriller/filters + a tare rule like the gateway's."""

    program: DrillingProgram
    rig: LabRig
    tare_kg: float = 30.0
    refuse_tare: bool = False
    gw: GatewayConfig = field(default_factory=GatewayConfig)
    phases: list[Phase] = field(default_factory=list)
    commands: list[Commands] = field(default_factory=list)
    steps: int = 0

    def __post_init__(self) -> None:
        self.autodriller = Autodriller(self.gw.autodriller, self.gw.limits)
        self.wob_filter = LowPass(self.gw.loadcell.wob_filter_tau_s)
        self.torque_filter = LowPass(self.gw.loadcell.torque_filter_tau_s)
        self.mode: HoistMode | None = None
        self.rig.enable_hoist(True)
        self.rig.enable_topdrive(True)

    def meas(self, **changes: object) -> Measurement:
        st = self.rig.state
        dt = DT_S if self.steps else 0.0
        wob_filt = self.wob_filter.step(st.hookload_kg - self.tare_kg, dt)
        self.torque_filter.step(st.torque_nm, dt)
        m = Measurement(
            t=st.t_s, seq=self.steps, wob_kg=st.hookload_kg - self.tare_kg, hookload_kg=st.hookload_kg,
            block_pos_m=st.block_pos_m, hoist_vel_m_s=st.hoist_vel_m_s, rpm=st.rpm, torque_nm=st.torque_nm,
            flow_lpm=st.flow_lpm, on_bottom=wob_filt > self.gw.loadcell.on_bottom_kg, wob_filt_kg=wob_filt,
            tare_kg=self.tare_kg, target_depth=st.target_depth, upper_limit=st.upper_limit,
            lower_limit=st.lower_limit, stall=st.stall,
        )
        return replace(m, **changes) if changes else m

    def step(self, **meas_changes: object) -> Commands:
        m = self.meas(**meas_changes)
        cmd = self.program.step(m, DT_S if self.steps else 0.0)
        self.steps += 1
        if cmd.tare:
            on_bottom = (self.wob_filter.value or 0.0) > self.gw.loadcell.on_bottom_kg
            if self.refuse_tare or on_bottom or self.mode is HoistMode.WOB:
                self.program.on_tare_result(False, "on bottom: lift off before taring")
            else:
                self.tare_kg = self.rig.state.hookload_kg
                self.wob_filter.reset(0.0)
                self.program.on_tare_result(True, "ok")
        if cmd.active:
            self._apply(cmd)
        else:
            self.rig.set_hoist_velocity(0.0)  # the gateway's watchdog would hold
        self.rig.step(DT_S)
        self.phases.append(self.program.phase) if not self.phases or self.phases[-1] is not self.program.phase \
            else None
        self.commands.append(cmd)
        return cmd

    def _apply(self, cmd: Commands) -> None:
        lim = self.gw.limits
        if cmd.hoist_mode is HoistMode.WOB:
            if self.mode is not HoistMode.WOB:
                self.autodriller.reset(0.0)
            v = self.autodriller.step(cmd.wob_kg or 0.0, self.wob_filter.value or 0.0,
                                      self.torque_filter.value or 0.0, DT_S)
        elif cmd.hoist_mode is HoistMode.VELOCITY:
            v = cmd.velocity_m_s or 0.0
        else:
            v = 0.0
        self.mode = cmd.hoist_mode
        self.rig.set_hoist_velocity(min(lim.max_hoist_speed_m_s, max(-lim.max_hoist_speed_m_s, v)))
        self.rig.set_rpm(cmd.rpm)

    def run_until(self, phase: Phase, max_rig_s: float) -> None:
        for _ in range(int(max_rig_s / DT_S)):
            self.step()
            if self.program.phase is phase:
                return
        raise AssertionError(f"{phase} not reached in {max_rig_s} s; phases {self.phases}")


def make_bench(config: ControllerConfig | None = None, seed: int = 1, rig: LabRigConfig | None = None,
               **bench: object) -> Bench:
    program = build_program(config or ControllerConfig())
    b = Bench(program, LabRig(rig or LabRigConfig(), rng=seed), **bench)  # type: ignore[arg-type]
    assert program.start()
    program.gateway_ready()
    return b


def test_starts_silent_until_gateway_ready() -> None:
    program = build_program(ControllerConfig())
    assert program.start()
    bench = Bench(program, LabRig(LabRigConfig(), rng=0))
    for _ in range(10):
        assert bench.step() == SILENT
    assert program.phase is Phase.WAIT_GATEWAY
    program.gateway_ready()
    assert program.phase is Phase.TARE


def test_waits_for_the_operator_start_whatever_the_gateway_says() -> None:
    """No start, no motion: gateway_ready, resumes and a loaded bit never leave WAIT_START."""
    program = build_program(ControllerConfig())
    bench = Bench(program, LabRig(LabRigConfig(), rng=0))
    assert program.phase is Phase.WAIT_START
    for i in range(500):
        program.gateway_ready()
        if i % 100 == 50:
            program.halt("gateway state SAFE_STOP")
        assert bench.step(on_bottom=i % 2 == 0) == SILENT
    assert program.phase is Phase.WAIT_START and program.status.halts == 0
    assert program.start() and program.phase is Phase.WAIT_GATEWAY
    assert not program.start()  # a second start changes nothing
    program.gateway_ready()
    assert program.phase is Phase.TARE


def test_stop_while_waiting_for_start_is_done_for_good() -> None:
    program = build_program(ControllerConfig())
    program.request_stop()
    assert program.phase is Phase.DONE
    assert not program.start() and program.phase is Phase.DONE


def test_full_run_in_concrete_a_climbs_to_the_founder_point() -> None:
    bench = make_bench(seed=3)
    bench.run_until(Phase.DONE, max_rig_s=900.0)
    assert bench.phases == [Phase.TARE, Phase.TAG_BOTTOM, Phase.RAMP_RPM, Phase.RAMP_WOB, Phase.EXCITE,
                            Phase.OPTIMIZE, Phase.PULL_OFF, Phase.STOP_ROTATION, Phase.DONE]
    status = bench.program.status
    # Article 2 experiment 1: from 15 kg WOB0 rises to the founder point (models.md: 28-33 kg
    # for mu = 0.1 with the founder layer on).
    assert 27.0 <= status.wob0_kg <= 37.0
    assert status.max_depth_m >= 0.5
    assert "target depth" in status.reason
    # Ends off bottom, not rotating, holding.
    st = bench.rig.state
    assert not st.on_bottom and abs(st.rpm_true) < 2.0
    assert bench.commands[-1] == Commands(True, HoistMode.HOLD, rpm=0.0)


def test_tag_finds_the_rock_top_despite_a_noisy_tare() -> None:
    rig = LabRigConfig()
    bench = make_bench(seed=5, rig=rig)
    bench.run_until(Phase.RAMP_RPM, max_rig_s=60.0)
    # The bit touches the rock when the block is at rock_top_m (unloaded string).
    tag = bench.program.status.tag_pos_m
    assert tag is not None and rig.rock_top_m <= tag <= rig.rock_top_m + 0.002
    # The approach is the gateway autodriller's (WOB mode), never a blind downward velocity.
    assert not any(c.hoist_mode is HoistMode.VELOCITY and (c.velocity_m_s or 0.0) > 0.0 for c in bench.commands)
    assert any(c.hoist_mode is HoistMode.WOB and c.rpm == 0.0 for c in bench.commands)


def test_velocity_mode_approach_when_configured() -> None:
    bench = make_bench(ControllerConfig(program=ProgramConfig(tag_speed_m_s=0.005)), seed=5)
    bench.run_until(Phase.RAMP_RPM, max_rig_s=60.0)
    assert any(c.hoist_mode is HoistMode.VELOCITY and c.velocity_m_s == 0.005 for c in bench.commands)
    tag = bench.program.status.tag_pos_m
    assert tag is not None and abs(tag - bench.rig.config.rock_top_m) < 0.003


def test_excitation_period_runs_without_adaptation() -> None:
    bench = make_bench(seed=2)
    bench.run_until(Phase.EXCITE, max_rig_s=120.0)
    t0 = bench.program.status.t
    wob0 = bench.program.status.wob0_kg
    bench.run_until(Phase.OPTIMIZE, max_rig_s=60.0)
    # One 40 s period of steps with WOB0 unchanged, and the WOB setpoint square-waving about it.
    assert bench.program.status.t - t0 == pytest.approx(40.0, abs=0.1)
    assert bench.program.status.seeker.adapting
    excite = [c.wob_kg for c in bench.commands[-2000:-1]]
    assert min(excite) == pytest.approx(wob0 - 2.5) and max(excite) == pytest.approx(wob0 + 2.5)


def test_rop_from_the_kalman_filter_tracks_the_plant() -> None:
    bench = make_bench(seed=4)
    bench.run_until(Phase.OPTIMIZE, max_rig_s=200.0)
    errors = []
    for _ in range(1000):
        bench.step()
        errors.append(bench.program.status.rop_m_h - bench.rig.state.rop_m_s * 3600.0)
    mean_rop_m_h = 3.0 * 0.6  # ~3 cm/min at 15 kg
    assert abs(sum(errors) / len(errors)) < 0.1 * mean_rop_m_h


def test_request_stop_while_drilling_pulls_off_then_stops_rotation() -> None:
    bench = make_bench(seed=6)
    bench.run_until(Phase.EXCITE, max_rig_s=120.0)
    bench.program.request_stop()
    assert bench.program.phase is Phase.PULL_OFF
    cmd = bench.step()
    assert cmd.hoist_mode is HoistMode.VELOCITY and (cmd.velocity_m_s or 0.0) < 0.0 and cmd.rpm > 100.0
    bench.run_until(Phase.DONE, max_rig_s=60.0)
    assert Phase.STOP_ROTATION in bench.phases
    assert not bench.rig.state.on_bottom and abs(bench.rig.state.rpm_true) < 2.0


def test_request_stop_before_drilling_goes_to_done_without_rotating() -> None:
    program = build_program(ControllerConfig())
    program.start()
    program.request_stop()
    assert program.phase is Phase.DONE
    program.gateway_ready()
    assert program.phase is Phase.DONE


def test_halt_stops_commanding_and_resume_retags_from_the_last_wob0() -> None:
    bench = make_bench(seed=7)
    bench.run_until(Phase.OPTIMIZE, max_rig_s=150.0)
    for _ in range(3000):
        bench.step()
    wob0 = bench.program.status.wob0_kg
    first_tag = bench.program.status.tag_pos_m
    assert wob0 > 15.0 and first_tag is not None
    bench.program.halt("gateway state SAFE_STOP")
    assert bench.program.phase is Phase.HALTED and bench.program.status.reason == "gateway state SAFE_STOP"
    assert all(bench.step() == SILENT for _ in range(20))
    bench.program.restart_seeker()
    bench.program.gateway_ready()
    assert bench.program.phase is Phase.TARE
    bench.run_until(Phase.RAMP_WOB, max_rig_s=120.0)
    bench.run_until(Phase.EXCITE, max_rig_s=120.0)
    assert bench.commands[-1].wob_kg == pytest.approx(wob0)
    assert bench.program.status.halts == 1
    # Tared once (the first start); depth still counts from the first tag point.
    assert sum(1 for c in bench.commands if c.tare) == 1
    assert bench.program.status.depth_m == pytest.approx(bench.rig.state.block_pos_m - first_tag, abs=1e-4)


def test_estop_in_measurements_halts() -> None:
    bench = make_bench(seed=8)
    bench.run_until(Phase.RAMP_WOB, max_rig_s=60.0)
    assert bench.step(estop=True) == SILENT
    assert bench.program.phase is Phase.HALTED and "e-stop" in bench.program.status.reason


def test_refused_tare_halts_after_the_configured_attempts() -> None:
    bench = make_bench(seed=9, refuse_tare=True)
    bench.run_until(Phase.HALTED, max_rig_s=30.0)
    assert "tare failed" in bench.program.status.reason
    assert sum(1 for c in bench.commands if c.tare) == bench.program.config.tare_attempts


def test_no_rock_below_halts_at_the_lower_travel_limit() -> None:
    rig = LabRigConfig(rock_top_m=5.0, initial_block_pos_m=1.45)  # nothing to tag above the limit
    bench = make_bench(rig=rig)
    bench.run_until(Phase.HALTED, max_rig_s=60.0)
    assert "lower travel limit" in bench.program.status.reason


def test_rig_target_depth_flag_ends_drilling() -> None:
    cfg = ControllerConfig(program=ProgramConfig(target_depth_m=10.0))
    bench = make_bench(cfg, seed=10)
    bench.run_until(Phase.EXCITE, max_rig_s=120.0)
    bench.step(target_depth=True)
    assert bench.program.phase is Phase.PULL_OFF


def test_torque_limit_keeps_wob0_below_the_unconstrained_climb() -> None:
    cfg = ControllerConfig(seeker=SeekerSettings(preset="article2_torque"), program=ProgramConfig(target_depth_m=0.3))
    bench = make_bench(cfg, seed=11)
    bench.run_until(Phase.DONE, max_rig_s=900.0)
    # Article 2 experiment 2: T_limit 4.5 N.m holds WOB0 near 23-24 kg (torque ~0.14 N.m/kg).
    assert 18.0 <= bench.program.status.wob0_kg <= 27.0


def test_resume_with_the_bit_loaded_lifts_first_and_never_stalls() -> None:
    bench = make_bench(seed=12)
    bench.run_until(Phase.OPTIMIZE, max_rig_s=150.0)
    for _ in range(500):
        bench.step()
    bench.program.halt("gateway state SAFE_STOP")
    bench.rig.set_rpm(0.0)  # worst case: rotation stopped with the bit still loaded on bottom
    for _ in range(200):
        bench.step()
    assert bench.rig.state.wob_kg > 10.0 and abs(bench.rig.state.rpm_true) < 1.0
    bench.program.restart_seeker()
    bench.program.gateway_ready()
    n0 = len(bench.commands)
    stalled = False
    for _ in range(int(120.0 / DT_S)):
        bench.step()
        stalled |= bench.rig.state.stall
        if bench.program.phase is Phase.RAMP_WOB:
            break
    assert bench.program.phase is Phase.RAMP_WOB and not stalled
    resumed = bench.commands[n0:]
    assert any(c.hoist_mode is HoistMode.VELOCITY and (c.velocity_m_s or 0.0) < 0.0 for c in resumed)
    assert max(bench.rig.state.torque_true_nm, 0.0) < bench.rig.config.stall_torque_nm


def test_rpm_ramp_waits_until_the_bit_is_unloaded() -> None:
    bench = make_bench(seed=13)
    bench.run_until(Phase.TAG_BOTTOM, max_rig_s=30.0)
    for _ in range(100):  # past the baseline second, still above the rock
        bench.step()
    # A tag seen with the bit heavily loaded (as after an overshoot): no rotation until unloaded.
    cmd = bench.step(wob_filt_kg=40.0)
    assert bench.program.phase is Phase.RAMP_RPM and cmd.rpm == 0.0 and cmd.hoist_mode is HoistMode.WOB
    assert bench.step(wob_filt_kg=40.0).rpm == 0.0
    assert bench.step().rpm > 0.0  # the real (unloaded) WOB: the ramp starts
    bench.run_until(Phase.RAMP_WOB, max_rig_s=30.0)
