"""Founder modes: the controller's software founder layer (thesis) vs the simrig's physical one."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from controller.founder_layer import founder_layer_m_h
from controller.runconfig import build_program, config_from_dict
from gateway.contract.payloads import Measurement
from simrig.bench import BenchOptions, add_bench_parser, commands
from simrig.founder import founder_rop

M_H_PER_CM_MIN = 0.6


@pytest.mark.parametrize("rop_cm_min", [0.0, 3.0, 7.0, 8.0, 10.6, 13.0, 30.0])
def test_software_layer_is_eq17_as_the_plant_applies_it(rop_cm_min: float) -> None:
    got = founder_layer_m_h(rop_cm_min * M_H_PER_CM_MIN) / M_H_PER_CM_MIN
    assert got == pytest.approx(founder_rop(rop_cm_min), abs=1e-9)


def _sample_rop(founder_layer: bool, rop_cm_min: float) -> float:
    program = build_program(config_from_dict({"program": {"founder_layer": founder_layer}}))
    program._rop_m_h = rop_cm_min * M_H_PER_CM_MIN  # what the Kalman filter estimated from the block
    meas = Measurement(t=1.0, seq=1, wob_kg=30.0, hookload_kg=60.0, block_pos_m=0.9, hoist_vel_m_s=0.0,
                       rpm=200.0, torque_nm=4.0, flow_lpm=10.0, on_bottom=True, wob_filt_kg=30.0)
    return program._sample(meas).rop / M_H_PER_CM_MIN


def test_measured_mode_gives_the_seeker_the_reduced_rop_and_keeps_the_raw_one_in_status() -> None:
    assert _sample_rop(False, 13.0) == pytest.approx(13.0)
    assert _sample_rop(True, 13.0) == pytest.approx(founder_rop(13.0))
    assert _sample_rop(True, 5.0) == pytest.approx(5.0)  # below the threshold nothing changes


def test_bench_founder_modes_put_the_layer_in_one_place_only(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    add_bench_parser(parser.add_subparsers())
    assert parser.parse_args(["bench"]).founder == "physical"
    assert parser.parse_args(["bench", "--founder"]).founder == "physical"
    assert parser.parse_args(["bench", "--founder", "measured"]).founder == "measured"
    assert parser.parse_args(["bench", "--no-founder"]).founder == "off"
    physical = commands(BenchOptions(founder=True, founder_mode="physical"), tmp_path, can_port=1)
    measured = commands(BenchOptions(founder=True, founder_mode="measured"), tmp_path, can_port=1)
    off = commands(BenchOptions(founder=False), tmp_path, can_port=1)
    assert "--founder" in physical["simrig"] and "--founder-layer" not in physical["controller"]
    assert "--no-founder" in measured["simrig"] and "--founder-layer" in measured["controller"]
    assert "--no-founder" in off["simrig"] and "--founder-layer" not in off["controller"]
