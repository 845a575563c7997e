"""The WOB+RPM seeker's lab tuning ends near the lab plant's MSE minimum (issue #15 item 5), offline.

Runs the bench's drilling program on the in-process lab rig (``benchmarks/lab_wob_rpm.py``: no
bus, no clock, 50 Hz fixed steps) for three seeds. The bench goal is 5 %; the tuning is held to
3 % so that a noisy end of run keeps a margin (the old 2 kg WOB dither ended 3.6-4.9 % off).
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
def test_wob_rpm_lab_bench_ends_within_3_percent_of_the_mse_minimum(seed: int) -> None:
    best = lab_optimum(CONCRETE_A, True, "mse", 200.0, wob_max_kg=45.0, rpm_range=(60.0, 250.0),
                       torque_limit_nm=LAB_WOB_RPM_TORQUE_LIMIT_NM, rpm_step=2.0)
    w, r, t_opt, _, t_max, _ = _harness().run(seed, False, {}, 1200.0)
    gap = abs(lab_objective(CONCRETE_A, True, "mse", w, r) - best.objective) / best.objective
    assert t_opt > 300.0  # it did optimise (not halted early)
    assert gap < 0.03, f"seed {seed}: WOB0 {w:.2f} kg, RPM0 {r:.1f}: {100 * gap:.2f} % off"
    assert t_max < 7.2  # the 1 s torque never reaches the top drive's stall
