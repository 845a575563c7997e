"""Article 1 Simulations 1-4 on the full-scale rig: convergence, torque constraint, noise, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.reproduce import article1
from controller.reproduce.trace import Trace, mean_between, value_at
from gateway.contract.errors import ConfigError


@pytest.fixture(scope="module")
def runs() -> dict[int, article1.Article1Run]:
    return {n: article1.run(n, seed=1) for n in (1, 2, 3, 4)}


def test_three_stands_with_connections(runs) -> None:
    r = runs[1]
    assert len(r.stand_end_s) == 3
    depth = r.trace.column("depth")
    assert depth[-1] == pytest.approx(81.0, abs=0.5)
    # During a connection the bit is off bottom: zero WOB setpoint.
    t = r.trace.column("time")
    during = (t > r.stand_end_s[0] + 10) & (t < r.stand_end_s[0] + 200)
    assert np.all(r.trace.column("WOB_SP")[during] == 0.0)


def test_sim1_first_stand_gets_most_of_the_way(runs) -> None:
    r = runs[1]
    end1 = r.stand_end_s[0]
    assert end1 == pytest.approx(2850.0, rel=0.1)
    assert value_at(r.trace, "WOB_0", end1) == pytest.approx(4300.0, abs=250.0)
    gain = mean_between(r.trace, "ROP_true", end1 - 120, end1) - article1.ARTICLE1_LAW.rop_m_h(2000.0, 150.0)
    assert gain == pytest.approx(18.0, abs=2.0)  # ~90 % of the 20 m/h available


def test_sim1_converges_to_the_plant_optimum(runs) -> None:
    tr = runs[1].trace
    end = tr.column("time")[-1]
    optimum = article1.ARTICLE1_LAW.j_optimum_kg(150.0, 0.005)
    assert value_at(tr, "WOB_0", end) == pytest.approx(optimum, abs=120.0)


def test_sim2_torque_limit_stops_adaptation_and_costs_time(runs) -> None:
    r, free = runs[2], runs[1]
    assert 1000.0 < r.first_gate_s < 2500.0
    t = r.trace.column("time")
    after = t > r.first_gate_s
    w0 = r.trace.column("WOB_0")[after]
    assert w0.max() - w0.min() < 50.0
    assert np.all(r.trace.column("T_avg")[after] < 5000.0)  # noise-free: the predictive gate suffices
    assert r.reactive_activations == 0
    assert t[-1] > free.trace.column("time")[-1] + 300.0  # three stands take longer


def test_sim3_noisy_run_uses_kalman_rop_and_still_climbs(runs) -> None:
    tr = runs[3].trace
    rop, true = tr.column("ROP"), tr.column("ROP_true")
    drilling = tr.column("J") == tr.column("J")  # J is recorded (not NaN) while the seeker runs
    err = (rop - true)[drilling]
    assert np.abs(err).mean() < 1.5  # the KF tracks the true ROP within ~1 m/h on average
    assert np.abs(np.diff(tr.column("T"))).mean() > 100.0  # the torque reading is noisy
    end = tr.column("time")[-1]
    assert value_at(tr, "WOB_0", end) > 4000.0
    first = runs[3].stand_end_s[0]
    assert mean_between(tr, "ROP_true", first - 120, first) - 22.85 == pytest.approx(12.0, abs=3.0)


def test_sim4_noisy_torque_limit(runs) -> None:
    r = runs[4]
    assert np.isfinite(r.first_gate_s)
    end, free_end = r.trace.column("time")[-1], runs[3].trace.column("time")[-1]
    assert value_at(r.trace, "WOB_0", end) < value_at(runs[3].trace, "WOB_0", free_end) - 300.0
    assert end > free_end  # the constrained run needs longer for three stands


def test_unknown_sim_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="1..4"):
        article1.run(0)


def test_cli_article1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "article1", "--sim", "3", "--duration", "600", "--out", str(tmp_path)]) == 0
    assert "Simulation 3" in capsys.readouterr().out
    tr = Trace.read_csv(tmp_path / "article1_sim3.csv")
    assert tr.columns[:7] == ("time", "WOB", "WOB_0", "WOB_SP", "RPM", "ROP", "T")
    assert len(tr) == 600
    assert (tmp_path / "article1_sim3.png").exists()
