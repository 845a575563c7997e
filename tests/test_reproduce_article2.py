"""Article 2 on the in-process lab rig: the offline rig itself, then Experiments 1-4 (full length, seeded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.reproduce import article2
from controller.reproduce.trace import Trace, mean_between, value_at
from gateway.contract.errors import ConfigError
from simrig.bitrock import CONCRETE_A
from simrig.offline import LabAutodriller, LabAutodrillerConfig, OfflineLabConfig, OfflineLabRig
from simrig.plant import LabRigConfig


def _rig_on_bottom(seed: int = 3) -> OfflineLabRig:
    cfg = OfflineLabConfig(rig=LabRigConfig(initial_block_pos_m=0.845))
    rig = OfflineLabRig(cfg, np.random.default_rng(seed))
    rig.tare()
    rig.set_rpm(200.0)
    return rig


def test_tare_measures_the_frame_weight() -> None:
    rig = OfflineLabRig(OfflineLabConfig(), np.random.default_rng(0))
    tare = rig.tare()
    assert tare == pytest.approx(rig.config.rig.tare_kg, abs=1.5)  # 25 samples of 3 kg noise


def test_autodriller_holds_the_wob_setpoint() -> None:
    rig = _rig_on_bottom()
    rig.command_velocity(0.005)
    for _ in range(500):  # 10 s: lower onto the rock
        if rig.step().wob_kg > 2.0:
            break
    rig.command_wob(20.0)
    samples = [rig.step() for _ in range(50 * 30)]  # 30 s at 50 Hz
    true_wob = np.array([s.wob_true_kg for s in samples[-500:]])
    assert true_wob.mean() == pytest.approx(20.0, abs=0.5)
    rop = np.array([s.rop_true_cm_min for s in samples[-500:]])
    assert rop.mean() == pytest.approx(CONCRETE_A.rop_cm_min(20.0, 200.0), abs=0.3)


def test_autodriller_does_not_wind_up_in_saturation() -> None:
    ad = LabAutodriller(LabAutodrillerConfig())
    for _ in range(1000):  # a huge error for 20 s: the output saturates downward
        out = ad.step(100.0, 0.0, 0.02).output_m_s
    assert out == pytest.approx(0.002)
    out = ad.step(0.0, 10.0, 0.02).output_m_s  # the error reverses: the output must reverse at once
    assert out < 0.002 - 1e-4


@pytest.fixture(scope="module")
def runs() -> dict[int, article2.Article2Run]:
    return {n: article2.run(n, seed=1) for n in (1, 2, 3, 4)}


def _optimize(tr: Trace, name: str) -> np.ndarray:
    """The column while the seeker runs (EXCITE: first period without adaptation, then OPTIMIZE)."""
    codes = [article2.PHASE_CODES[article2.Phase.EXCITE], article2.PHASE_CODES[article2.Phase.OPTIMIZE]]
    return tr.column(name)[np.isin(tr.column("phase"), codes)]


def test_exp1_rises_from_15_kg_and_settles_near_the_plants_j_optimum(runs) -> None:
    tr = runs[1].trace
    w0 = _optimize(tr, "WOB_0")
    assert w0[0] == pytest.approx(15.0)
    optimum = article2.lab_j_optimum_kg()
    assert 32.0 < optimum < 33.5  # models.md: "near 32-33 kg"
    end = tr.column("time")[-1]
    assert mean_between(tr, "WOB_0", end - 60, end + 1) == pytest.approx(optimum, abs=1.5)
    late = _optimize(tr, "WOB_0")[-600:]  # last 60 s: settled
    assert late.max() - late.min() < 1.0
    assert mean_between(tr, "ROP", 20, 60) == pytest.approx(3.0, abs=0.5)  # 3 cm/min at 15 kg


def test_exp2_predictive_gate_stops_before_the_torque_limit(runs) -> None:
    r = runs[2]
    tr = r.trace
    assert np.isfinite(r.first_gate_s)
    w_gate = value_at(tr, "WOB_0", r.first_gate_s)
    assert 22.0 < w_gate < 27.0  # thesis: 24.2 kg; the limit itself is reached near 30.7 kg
    t = tr.column("time")
    after = t > r.first_gate_s
    assert tr.column("WOB_0")[after].max() < w_gate + 0.5  # no further climb
    assert tr.column("T_filt")[after].max() < 4.5  # the filtered torque stays below the limit
    assert value_at(tr, "WOB_0", t[-1]) < article2.lab_j_optimum_kg() - 5.0


def test_exp3_decreases_monotonically_from_35_kg(runs) -> None:
    w0 = _optimize(runs[3].trace, "WOB_0")
    assert w0[0] == pytest.approx(35.0)
    assert np.diff(w0).max() < 1e-3  # 10 Hz rows; numerical jitter only
    assert w0[-1] < 34.0


def test_exp4_increases_after_the_shift_to_concrete_b(runs) -> None:
    r = runs[4]
    tr = r.trace
    shift = r.layer_shift_s
    assert 60.0 < shift < 200.0
    assert mean_between(tr, "ROP", shift - 30, shift) > 6.5  # concrete A near 7.5 cm/min
    assert mean_between(tr, "ROP", shift + 10, shift + 60) < 3.5  # drastic drop in B
    end = tr.column("time")[-1]
    assert value_at(tr, "WOB_0", end) > value_at(tr, "WOB_0", shift + 60) + 5.0
    assert not r.stalled


def test_same_seed_same_run_other_seed_other_noise() -> None:
    a = article2.run(3, seed=5, duration_s=30)
    b = article2.run(3, seed=5, duration_s=30)
    c = article2.run(3, seed=6, duration_s=30)
    assert a.trace.rows == b.trace.rows
    assert a.trace.rows != c.trace.rows


def test_unknown_experiment_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="1..4"):
        article2.run(5)


def test_cli_article2_short_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["reproduce", "article2", "--experiment", "2", "--duration", "80", "--out", str(tmp_path), "--seed", "2"]
    code = main(args)
    assert code == 0
    assert "Experiment 2" in capsys.readouterr().out
    header = (tmp_path / "experiment2.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["time", "WOB", "WOB_0", "WOB_SP", "RPM", "ROP", "T"]
    assert len(Trace.read_csv(tmp_path / "experiment2.csv")) == 800  # 80 s at 10 rows/s
    assert (tmp_path / "experiment2.png").stat().st_size > 10_000


def test_the_drilling_program_runs_the_whole_sequence(runs) -> None:
    """Exp 3 drills through the block: tare, tag, ramps, excite, optimise, then pull off and stop."""
    r = runs[3]
    codes = {v: k for k, v in article2.PHASE_CODES.items()}
    seen = [codes[c] for c in dict.fromkeys(r.trace.column("phase").tolist())]
    P = article2.Phase
    assert seen == [P.TARE, P.TAG_BOTTOM, P.RAMP_RPM, P.RAMP_WOB, P.EXCITE, P.OPTIMIZE, P.PULL_OFF, P.STOP_ROTATION]
    assert r.final_phase is P.DONE
    assert r.trace.column("depth")[-1] == pytest.approx(0.6)  # the block's height


def test_last_n_s_windows_end_with_drilling_not_with_the_pull_off() -> None:
    from controller.program import Phase

    tr = Trace(article2.COLUMNS)
    code = {name: article2.PHASE_CODES[p] for name, p in (("opt", Phase.OPTIMIZE), ("pull", Phase.PULL_OFF),
                                                          ("stop", Phase.STOP_ROTATION))}
    plan = [("opt", 8.0)] * 200 + [("pull", 0.0)] * 30 + [("stop", 0.0)] * 20
    for i, (phase, rop) in enumerate(plan):
        row = dict.fromkeys(article2.COLUMNS, 0.0)
        row.update(time=i * 0.5, ROP=rop, phase=code[phase])
        tr.append([row[c] for c in article2.COLUMNS])
    assert article2.drilling_end_s(tr) == 199 * 0.5
    assert article2.last_mean(tr, "ROP", 60.0) == pytest.approx(8.0)
