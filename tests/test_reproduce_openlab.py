"""Article 2 §6 (OpenLab) Sims on the full-scale rig: climb, descent, torque constraint, under Table 2 noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.reproduce import openlab
from controller.reproduce.trace import mean_between, value_at


@pytest.fixture(scope="module")
def runs() -> dict[int, openlab.OpenLabRun]:
    return {n: openlab.run(n, seed=1) for n in (1, 2, 3)}


def test_sim1_climbs_towards_the_founder_point(runs) -> None:
    tr = runs[1].trace
    assert mean_between(tr, "ROP_true", 100, 250) == pytest.approx(30.0, abs=2.0)
    w_end = mean_between(tr, "WOB_true", 2200, 2500)
    assert 10500.0 < w_end < 12300.0  # thesis: 11,800 kg, slightly below the 12,000 kg founder point
    assert mean_between(tr, "ROP_true", 2200, 2500) > 55.0


def test_sim2_backs_out_of_the_founder_region(runs) -> None:
    tr = runs[2].trace
    assert mean_between(tr, "ROP_true", 100, 250) == pytest.approx(69.0, abs=2.5)
    w0 = tr.column("WOB_0")
    assert w0[-1] < 12500.0
    assert value_at(tr, "WOB_0", 2500) < value_at(tr, "WOB_0", 600)


def test_sim3_torque_limit_stops_the_climb(runs) -> None:
    r = runs[3]
    assert np.isfinite(r.first_gate_s)
    t = r.trace.column("time")
    after = t > r.first_gate_s + 200
    t_filt = r.trace.column("T_filt")[after]
    assert np.mean(t_filt > 6000.0) < 0.05  # the 5 s torque stays below the limit but for brief spikes
    assert mean_between(r.trace, "WOB_true", 2200, 2500) < mean_between(runs[1].trace, "WOB_true", 2200, 2500) - 800


def test_cli_article2_full_scale(tmp_path: Path) -> None:
    assert main(["reproduce", "article2", "--sim", "4", "--duration", "120", "--no-plot", "--out", str(tmp_path)]) == 0
    header = (tmp_path / "article2_sim4.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["time", "WOB", "WOB_0", "WOB_SP", "RPM", "ROP", "T"]
