"""Objectives selectable in both seekers (ROP - mu*WOB, MSE, ROP/MSE) and the extra Eq. 13 penalty terms."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest

from controller.es import Sample, WobRpmSeeker, WobSeeker
from controller.objectives import bit_area_mm2, mse_mpa
from controller.penalties import TorqueOscillation, excess_factor
from gateway.contract.errors import ConfigError
from simrig.bitrock import CONCRETE_A
from simrig.founder import founder_rop


def _lab_sample(wob: float, rpm: float = 200.0) -> Sample:
    rop_m_h = founder_rop(CONCRETE_A.rop_cm_min(wob, rpm)) * 0.6
    return Sample(wob=wob, rpm=rpm, torque=CONCRETE_A.torque_nm(wob, rpm), rop=rop_m_h)


def _drive(seeker: WobSeeker | WobRpmSeeker, steps: int) -> float:
    wob = seeker.wob0
    for _ in range(steps):
        sp = seeker.step(_lab_sample(wob), 0.5)
        wob = sp.wob
    return seeker.wob0


@pytest.mark.parametrize(("objective", "gain"), [("mse", 0.01), ("rop_over_mse", 30.0)])
def test_wob_seeker_climbs_phase_two_with_the_mse_objectives(objective: str, gain: float) -> None:
    # In phase II of concrete A at 200 rpm (25 kg) MSE falls and ROP/MSE rises with WOB: both must raise WOB0.
    seeker = WobSeeker.article2_lab(25.0, dt_s=0.5, period_s=20.0, gain=gain, objective=objective)
    assert seeker.MAXIMISE is (objective != "mse")
    j0 = seeker.objective(_lab_sample(25.0))
    end = _drive(seeker, 400)
    assert end > 26.0
    j_end = seeker.objective(_lab_sample(end))
    assert (j_end < j0) if objective == "mse" else (j_end > j0)


def test_wob_seeker_mse_objective_skips_samples_without_rop() -> None:
    seeker = WobSeeker.article2_lab(20.0, objective="mse")
    seeker.step(Sample(wob=20.0, rpm=200.0, torque=3.0, rop=0.0), 0.02)
    assert seeker.state.rejected_samples == 1 and seeker.window_samples == 2000


def test_wob_rpm_seeker_rop_over_mse_ascends() -> None:
    seeker = WobRpmSeeker.article3(25.0, 200.0, objective="rop_over_mse", dt_s=0.5, period_wob_s=20.0,
                                   period_rpm_s=10.0, amplitude_wob_kg=2.0, amplitude_rpm=5.0, gain_wob_kg_s=0.1,
                                   gain_rpm_s=0.0, k_wob_mpa_per_kg=0.0, k_rpm_mpa_per_rpm=0.0,
                                   sigma_wob_mpa_per_kg=1e-3, sigma_rpm_mpa_per_rpm=1e-3, bit_diameter_in=2.8 / 2.54)
    assert seeker.MAXIMISE
    wob, rpm = 25.0, 200.0
    for _ in range(200):
        sp = seeker.step(_lab_sample(wob, rpm), 0.5)
        wob, rpm = sp.wob, sp.rpm
    assert seeker.wob0 > 27.0  # MSE alone would also go up here; the sign of the ascent is what is checked
    assert seeker.state.adapt_wob > 0.0
    with pytest.raises(ConfigError):
        WobRpmSeeker.article3(objective="rop")


def test_eq13_extra_penalties_multiply_mse_and_divide_rop_over_mse() -> None:
    assert excess_factor(12.0, 10.0, 0.5) == pytest.approx(1.1)
    assert excess_factor(9.0, 10.0, 0.5) == 1.0 and excess_factor(1e9, math.inf, 0.5) == 1.0
    osc = TorqueOscillation(4)
    for t in (9.0, 11.0, 9.0, 11.0):
        osc.push(t)
    assert osc.std_nm == pytest.approx(1.0)
    s = Sample(wob=12000.0, rpm=90.0, torque=12000.0, rop=30.0)
    mse = mse_mpa(s.wob, s.rpm, s.torque, s.rop, bit_area_mm2(12.25))
    plain = WobRpmSeeker.article3()
    margin = WobRpmSeeker.article3(torque_margin_nm=10000.0, torque_margin_rho=0.5)
    assert plain.objective(s) == pytest.approx(mse)
    assert margin.objective(s) == pytest.approx(mse * 1.1)
    ratio = WobRpmSeeker.article3(objective="rop_over_mse", torque_margin_nm=10000.0, torque_margin_rho=0.5)
    assert ratio.objective(s) == pytest.approx(30.0 / mse / 1.1)
    vib = WobRpmSeeker.article3(vibration_limit_nm=100.0, vibration_rho=1.0, vibration_window_s=4.0)
    for t in (11800.0, 12200.0, 11800.0):  # std 200 N.m over the window once the 4th sample is in
        vib.observe(Sample(wob=12000.0, rpm=90.0, torque=t, rop=30.0), 1.0)
    vib.observe(s.__class__(wob=12000.0, rpm=90.0, torque=12200.0, rop=30.0), 1.0)
    got = vib.state.objective
    t_mse = mse_mpa(12000.0, 90.0, 12200.0, 30.0, bit_area_mm2(12.25))
    assert got == pytest.approx(t_mse * 2.0)


def test_objective_option_reaches_the_seekers_and_the_bench(tmp_path: Path) -> None:
    from controller.run_cli import add_run_parser, config_from_args
    from controller.runconfig import build_program, config_from_dict
    from simrig.bench import BenchOptions, add_bench_parser, commands

    p = build_program(config_from_dict({"seeker": {"objective": "rop_over_mse"}}))
    assert p.seeker.config.objective == "rop_over_mse" and p.seeker.config.gain == 30.0
    rpm = build_program(config_from_dict({"seeker": {"kind": "wob_rpm", "objective": "rop_over_mse"}}))
    assert rpm.seeker.config.objective == "rop_over_mse" and rpm.seeker.MAXIMISE
    with pytest.raises(ConfigError):
        build_program(config_from_dict({"seeker": {"kind": "wob_rpm", "objective": "rop_mu_wob"}}))
    parser = argparse.ArgumentParser()
    add_run_parser(parser.add_subparsers())
    assert config_from_args(parser.parse_args(["run", "--objective", "mse"])).seeker.objective == "mse"
    bench = argparse.ArgumentParser()
    add_bench_parser(bench.add_subparsers())
    assert bench.parse_args(["bench", "--objective", "rop_over_mse"]).objective == "rop_over_mse"
    ctl = commands(BenchOptions(objective="mse"), tmp_path, can_port=1)["controller"]
    assert ctl[ctl.index("--objective") + 1] == "mse"
