"""Warm start (controller.warmstart): the local quadratic, the step test's stops, the hand-over to ES.

The plant here is static and noise-free (ROP an exact function of the commanded WOB, no lag), so
each guarantee is checked on fixed steps without any simulator.
"""

from __future__ import annotations

import math

import pytest

from controller.constraints import AprioriLimits
from controller.es import Sample, WobRpmSeeker, WobSeeker
from controller.warmstart import StepTestConfig, WarmStart, quadratic_optimum
from gateway.contract.errors import ConfigError

M_H_PER_CM_MIN = 0.6


def peaked_rop_cm_min(wob_kg: float) -> float:
    """A concave ROP curve: J = ROP - 0.1*WOB peaks at exactly 31 kg."""
    return 0.1 * wob_kg + 8.0 - 0.02 * (wob_kg - 31.0) ** 2


def drive(seeker: WarmStart, steps: int, dt: float, torque_per_kg: float = 0.1) -> list[float]:
    """Step the wrapper on the static plant; returns the commanded WOB of every step."""
    wob = seeker.wob0
    out = []
    for _ in range(steps):
        rop_m_h = peaked_rop_cm_min(wob) * M_H_PER_CM_MIN
        sp = seeker.step(Sample(wob=wob, rpm=200.0, torque=torque_per_kg * wob, rop=rop_m_h), dt)
        wob = sp.wob
        out.append(wob)
    return out


def lab_warm(config: StepTestConfig | None = None, **overrides: float) -> WarmStart:
    return WarmStart(WobSeeker.article2_lab(15.0, dt_s=0.5, gain=0.15, **overrides),
                     config or StepTestConfig(step_kg=5.0, hold_s=4.0, settle_s=2.0))


def test_quadratic_optimum_is_the_vertex_of_the_best_three_points() -> None:
    xs = [15.0, 20.0, 25.0, 30.0, 35.0]
    js = [-(x - 27.0) ** 2 for x in xs]
    assert quadratic_optimum(xs, js, True, 0.0, 50.0) == pytest.approx(27.0)
    # minimisation: same points upside down
    assert quadratic_optimum(xs, [-j for j in js], False, 0.0, 50.0) == pytest.approx(27.0)


def test_quadratic_optimum_never_extrapolates_and_respects_limits() -> None:
    xs = [10.0, 20.0, 30.0]
    rising = [1.0, 2.9, 4.0]  # concave, vertex far beyond 30
    assert quadratic_optimum(xs, rising, True, 0.0, 50.0) == pytest.approx(30.0)
    assert quadratic_optimum(xs, rising, True, 0.0, 25.0) == pytest.approx(25.0)
    convex = [1.0, 0.5, 4.0]  # wrong curvature for a maximum: the best point
    assert quadratic_optimum(xs, convex, True, 0.0, 50.0) == pytest.approx(30.0)
    assert quadratic_optimum([12.0], [1.0], True, 0.0, 50.0) == 12.0


def test_step_test_climbs_stops_past_the_optimum_and_hands_over_at_the_fit() -> None:
    warm = lab_warm()
    wobs = drive(warm, 200, 0.5)
    assert not warm.testing
    assert warm.stop_reason == "objective fell: optimum passed"
    assert [lv.wob_sp_kg for lv in warm.levels] == [15.0, 20.0, 25.0, 30.0, 35.0]
    assert warm.fitted_wob_kg == pytest.approx(31.0, abs=0.01)  # the exact peak of the quadratic plant
    # The staircase is the only thing commanded before the hand-over: levels, no dither.
    n_test = 5 * 8
    assert set(wobs[: n_test - 1]) <= {15.0, 20.0, 25.0, 30.0, 35.0}
    # ES then dithers around the fitted base and stays near the optimum.
    assert abs(warm.seeker.wob0 - 31.0) < 1.0
    assert warm.state.adapting


def test_step_test_reports_not_adapting_so_the_program_stays_in_excite() -> None:
    warm = lab_warm()
    wob = warm.wob0
    sp = warm.step(Sample(wob=wob, rpm=200.0, torque=1.0, rop=peaked_rop_cm_min(wob) * 0.6), 0.5)
    assert warm.testing and not warm.state.adapting and sp.wob == 15.0


def test_step_test_stays_inside_the_wob_limit_minus_amplitude() -> None:
    warm = lab_warm(limits=AprioriLimits(wob_min_kg=0.0, wob_max_kg=27.5))  # room for 15, 20, 25 only
    wobs = drive(warm, 60, 0.5)
    assert warm.stop_reason == "WOB limit"
    assert max(lv.wob_sp_kg for lv in warm.levels) == 25.0
    assert max(wobs) <= 27.5 + 1e-9
    assert warm.fitted_wob_kg <= 25.0


def test_step_test_never_commands_a_level_projected_over_the_torque_limit() -> None:
    # torque = 0.1 N.m/kg: the limit 3.0 N.m is at 30 kg; 0.9 * 3.0 = 2.7 -> the 30 kg level is projected over.
    warm = lab_warm(torque_limit_nm=3.0)
    wobs = drive(warm, 60, 0.5)
    assert warm.stop_reason == "torque projected over the limit"
    assert max(wobs[: len(warm.levels) * 8 - 1]) == 25.0  # the last one is ES's first setpoint
    assert warm.fitted_wob_kg <= 25.0 + 1e-9


def test_step_test_minimises_for_the_mse_seeker() -> None:
    seeker = WobRpmSeeker.article3(8000.0, 90.0, dt_s=1.0)
    warm = WarmStart(seeker, StepTestConfig(step_kg=1000.0, hold_s=10.0, settle_s=5.0))
    wob = warm.wob0
    for _ in range(200):
        mse = 100.0 + 1e-6 * (wob - 11200.0) ** 2  # convex bowl, minimum at 11200 kg
        rop = 20.0
        area = seeker._area_mm2
        torque = (mse - wob * 9.81 / area) * rop * area / (90.0 * 2 * math.pi / 60.0 * 3600.0)  # Eq. 6 inverted
        sp = warm.step(Sample(wob=wob, rpm=90.0, torque=torque, rop=rop), 1.0)
        wob = sp.wob
        if not warm.testing:
            break
    assert warm.stop_reason == "objective fell: optimum passed"
    assert warm.fitted_wob_kg == pytest.approx(11200.0, abs=1.0)


def test_bad_step_test_config_is_a_config_error() -> None:
    with pytest.raises(ConfigError):
        StepTestConfig(step_kg=0.0)
    with pytest.raises(ConfigError):
        StepTestConfig(hold_s=5.0, settle_s=5.0)


def test_config_warm_start_wraps_seekers_until_a_step_test_has_finished() -> None:
    from controller.runconfig import build_program, config_from_dict

    program = build_program(config_from_dict({"seeker": {"warm_start": True}}))
    assert isinstance(program.seeker, WarmStart) and program.seeker.testing
    program.restart_seeker()  # halted during the step test: the resume tests again
    first = program.seeker
    assert isinstance(first, WarmStart)
    drive(first, 200, 0.02 * 25)  # type: ignore[arg-type]
    assert not first.testing
    program.restart_seeker()  # a resume after a finished test continues from WOB0 without a new one
    assert isinstance(program.seeker, WobSeeker)
    plain = build_program(config_from_dict({"seeker": {}}))
    assert isinstance(plain.seeker, WobSeeker)
    with pytest.raises(ConfigError):
        config_from_dict({"seeker": {"warm_start": 1}})


def test_cli_warm_start_flags_reach_the_controller_and_the_bench(tmp_path: object) -> None:
    import argparse
    from pathlib import Path

    from controller.run_cli import add_run_parser, config_from_args
    from simrig.bench import BenchOptions, add_bench_parser, commands

    parser = argparse.ArgumentParser()
    add_run_parser(parser.add_subparsers())
    assert config_from_args(parser.parse_args(["run", "--warm-start"])).seeker.warm_start
    assert not config_from_args(parser.parse_args(["run"])).seeker.warm_start
    bench = argparse.ArgumentParser()
    add_bench_parser(bench.add_subparsers())
    assert bench.parse_args(["bench", "--warm-start"]).warm_start
    ctl = commands(BenchOptions(warm_start=True), Path(str(tmp_path)), can_port=1)["controller"]
    assert "--warm-start" in ctl
    assert "--warm-start" not in commands(BenchOptions(), Path(str(tmp_path)), can_port=1)["controller"]


def test_rpm_stage_steps_rpm_at_the_fitted_wob_and_turns_down_when_up_is_worse() -> None:
    seeker = WobRpmSeeker.article3(11000.0, 100.0, dt_s=1.0)
    warm = WarmStart(seeker, StepTestConfig(step_kg=1000.0, hold_s=10.0, settle_s=5.0, rpm_step=10.0))
    area = seeker._area_mm2
    wob, rpm = warm.wob0, 100.0
    for _ in range(400):
        # convex bowl: minimum at 11200 kg and 82 rpm
        mse = 100.0 + 1e-6 * (wob - 11200.0) ** 2 + 0.01 * (rpm - 82.0) ** 2
        torque = (mse - wob * 9.81 / area) * 20.0 * area / (rpm * 2 * math.pi / 60.0 * 3600.0)
        sp = warm.step(Sample(wob=wob, rpm=rpm, torque=torque, rop=20.0), 1.0)
        wob, rpm = sp.wob, sp.rpm
        if not warm.testing:
            break
    assert not warm.testing
    assert [r for r, _ in warm.rpm_levels] == [100.0, 110.0, 90.0, 80.0, 70.0]
    assert warm.fitted_rpm == pytest.approx(82.0, abs=0.5)
    assert seeker.rpm0 == pytest.approx(warm.fitted_rpm) and seeker.wob0 == pytest.approx(warm.fitted_wob_kg)
