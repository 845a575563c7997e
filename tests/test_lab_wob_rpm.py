"""The WOB+RPM seeker's lab tuning ends near the lab plant's MSE minimum (issue #15 item 5), offline.

Runs the bench's drilling program on the in-process lab rig (``benchmarks/lab_wob_rpm.py``: no
bus, no clock, 50 Hz fixed steps) for three seeds. The bench goal is 5 % at the end of the run;
held here: the end within 3 %, and even the lowest WOB0 of the last 100 s (the bottom of the
sawtooth the reactive torque cuts leave, where a run may happen to end) within 5 % (the old tuning,
2 kg dither and K_P 0.004 / K_I 0.01, ended 3.6-4.9 % off and its sawtooth went to 5.5 %).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from controller.runconfig import LAB_WOB_RPM_TORQUE_LIMIT_NM
from simrig.bitrock import CONCRETE_A
from simrig.optimum import lab_objective, lab_optimum

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "lab_wob_rpm.py"


def _harness():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("lab_wob_rpm", _PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_wob_rpm_lab_bench_ends_near_the_mse_minimum_and_stays_within_5_percent(seed: int) -> None:
    best = lab_optimum(CONCRETE_A, True, "mse", 200.0, wob_max_kg=45.0, rpm_range=(60.0, 250.0),
                       torque_limit_nm=LAB_WOB_RPM_TORQUE_LIMIT_NM, rpm_step=2.0)
    w, r, t_opt, _, t_max, _, low = _harness().run(seed, False, {}, 1200.0)
    gap = abs(lab_objective(CONCRETE_A, True, "mse", w, r) - best.objective) / best.objective
    low_gap = abs(lab_objective(CONCRETE_A, True, "mse", low, r) - best.objective) / best.objective
    assert t_opt > 300.0  # it did optimise (not halted early)
    assert gap < 0.03, f"seed {seed}: WOB0 {w:.2f} kg, RPM0 {r:.1f}: {100 * gap:.2f} % off"
    assert low_gap < 0.05, f"seed {seed}: sawtooth bottom {low:.2f} kg: {100 * low_gap:.2f} % off"
    assert t_max < 7.2  # the 1 s torque never reaches the top drive's stall
