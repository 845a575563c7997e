"""Article 3 reproduction: the seeker-driven run equals a straight transcription of models.md §1 at every row.

The oracle below is written independently of ``simrig.extended`` and ``controller.wob_rpm_seeker``
(own Detournay law, own penalty, numpy least squares, plain lists as the zero-filled buffers).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.reproduce import article3
from controller.reproduce.trace import Trace, mean_between, value_at
from gateway.contract.errors import ConfigError

G = 9.81
R_MM = 12.25 * 25.4 / 2
AREA = math.pi * R_MM**2

ROCK = {"A": 60.0, "B": 50.0}
ZONES = {
    "A": [(-1.1, 1.135, 1.0, +1), (0.5, -0.1, 1.0, -1), (1.2, 0.1, 0.5, +1)],
    "B": [(-1.1, 1.2, 1.3, +1), (0.5, -0.1, 1.3, -1), (0.9, 0.1, 0.8, +1)],
}


def oracle_plant(form, wob, rpm, tstep):
    ucs = ROCK[form]
    eta, zeta, kappa, mu, gam, wear_mm = 0.35, 0.7, 5.0, 0.3, 1.0, 2.0
    eps = ucs / eta
    E0 = (1 - mu * gam * zeta) * eps
    S = zeta * eps + kappa * ucs
    Es = eps + mu * gam * ucs * kappa
    ws = ucs * wear_mm * (Es - E0) / (Es - eps)
    ds = ws / S
    ts = ws * Es / S
    w = wob * G / R_MM
    if w < ws:
        d, t = w / S, w * Es / S
    else:
        d, t = ds + (w - ws) / (zeta * eps), ts + (w - ws) / zeta
    Wn, Rn = wob / 20000, rpm / 200
    x = 0.0
    for a, b, c, side in ZONES[form]:
        line = b + a * Rn
        if (side > 0 and Wn > line) or (side < 0 and Wn < line):
            Rp = (Wn + Rn / a - b) / (a + 1 / a)
            x += c * math.sqrt((Wn - line) ** 2 + (Rn - Rp) ** 2)
    Rp = 0.0 if x <= 0 else (1.0 if x >= 1 else 3 * x * x - 2 * x**3)
    rop = d * (1 - Rp) * rpm / 60 * 3.6
    T = t * R_MM**2 / 2 / 1000 + tstep
    om = rpm * 2 * math.pi / 60
    mse = wob * G / AREA + T * om * 3600 / (rop * AREA)
    return rop, T, mse


def oracle_sat(s, b):
    return math.copysign(1.0, s) if abs(s) >= b else s / b


def oracle_sq(i, t0, P):
    return 1.0 if (i - t0) % P < P / 2 else -1.0


def oracle_run(wob0, rpm0, n, rop_lim=1e9, t_lim=1e9, step_i=None, step_nm=0.0, switching=False):
    WOB = RPM = 0.0
    WOB_SP, RPM_SP = wob0, rpm0
    WOB_0, RPM_0 = wob0, rpm0
    depth = 0.0
    form = "A"
    s1 = s2 = False
    bW, bR, bT, bJ = (np.zeros(120) for _ in range(4))
    g_wob = g_rpm = g_T = 0.0
    E = 0.0
    rows = []
    for i in range(1, n + 1):
        if switching:
            if depth > 5 and not s1:
                s1 = True
                form = "B"
            if depth > 23 and not s2:
                s2 = True
                form = "A"
        tstep = step_nm if (step_i is not None and i >= step_i) else 0.0
        WOB += (WOB_SP - WOB) / 4
        RPM += (RPM_SP - RPM) / 3
        rop, T, mse = oracle_plant(form, WOB, RPM, tstep)
        depth += rop / 3600
        J = mse * (1 + (max(rop, rop_lim) - rop_lim) / (rop_lim * 10))
        for b, v in ((bW, WOB), (bR, RPM), (bT, T), (bJ, J)):
            b[:-1] = b[1:]
            b[-1] = v
        T_avg = bT.mean()
        if i > 60:
            aw = ar = 0.0
            if i > 180:
                X = np.column_stack([np.ones(120), bW, bR])
                coef = np.linalg.lstsq(X, bJ, rcond=None)[0]
                g_wob, g_rpm = coef[1], coef[2]
                g_T = np.polyfit(bW, bT, 1)[0]
                aw = oracle_sat(g_wob - 0.001, 0.002) * 2.5
                ar = oracle_sat(g_rpm - 0.05, 0.1) * 0.02
            if T_avg + 200 * g_T * 2 > t_lim:
                aw = 0.0
            if t_lim < T:  # T > T_lim
                aw = ar = 0.0
                e = T - t_lim
                E += e
                lam = 0.05 * e + 0.001 * E
            else:
                lam = 0.0
            WOB_0 -= aw + lam
            WOB_SP = WOB_0 + 200 * oracle_sq(i, 60, 120)
            RPM_0 -= ar
            RPM_SP = RPM_0 + 2 * oracle_sq(i, 60, 60)
        rows.append((i - 1, WOB, WOB_0, WOB_SP, RPM, RPM_0, RPM_SP, rop, T, mse, g_wob, g_rpm, form, depth))
    return rows


ORACLE_ARGS = {
    1: dict(wob0=8000, rpm0=60, n=4000),
    2: dict(wob0=13000, rpm0=160, n=6000),
    3: dict(wob0=8000, rpm0=60, n=3000, rop_lim=20),
    4: dict(wob0=8000, rpm0=100, n=3500, t_lim=10000, step_i=2000, step_nm=1000),
    5: dict(wob0=13000, rpm0=90, n=5000, switching=True),
}


@pytest.fixture(scope="module")
def runs() -> dict[int, article3.Article3Run]:
    return {k: article3.run(k) for k in range(1, 6)}


@pytest.mark.parametrize("sim", [1, 2, 3, 4, 5])
def test_run_matches_reference_transcription_at_every_row(sim: int, runs) -> None:
    oracle = oracle_run(**ORACLE_ARGS[sim])
    expected = np.array([row[:12] for row in oracle])
    got = np.array(runs[sim].trace.rows)
    assert got.shape == expected.shape == (article3.SCENARIOS[sim].duration_s, 12)
    cols = article3.COLUMNS
    # "a few kilograms / hundredths of an rpm": we ask for far less, i.e. the same arithmetic.
    tol = {"WOB": 1e-6, "WOB_0": 1e-6, "WOB_SP": 1e-6, "T": 1e-6, "RPM": 1e-9, "RPM_0": 1e-9, "RPM_SP": 1e-9}
    for k, name in enumerate(cols):
        np.testing.assert_allclose(got[:, k], expected[:, k], rtol=0, atol=tol.get(name, 1e-9), err_msg=name)
    assert runs[sim].formation == [row[12] for row in oracle]


def test_rows_are_one_per_second_from_zero(runs) -> None:
    t = runs[1].trace.column("time")
    assert t[0] == 0.0 and np.all(np.diff(t) == 1.0)


def test_first_row_is_after_first_actuator_update(runs) -> None:
    row = dict(zip(article3.COLUMNS, runs[1].trace.rows[0], strict=True))
    assert row["WOB"] == 2000.0 and row["RPM"] == 20.0  # from 0 towards 8000 kg / 60 rpm
    assert row["WOB_SP"] == 8000.0 and row["WOB_0"] == 8000.0
    assert row["dMSEdWOB"] == 0.0 and row["dMSEdRPM"] == 0.0


def test_gradients_zero_until_first_fit(runs) -> None:
    tr = runs[1].trace
    t = tr.column("time")
    g = tr.column("dMSEdWOB")
    assert np.all(g[t < 180] == 0.0)  # i <= 180
    assert g[t == 180][0] != 0.0  # i = 181


def test_dither_is_in_phase_square_waves_from_i61(runs) -> None:
    tr = runs[1].trace
    d_wob = tr.column("WOB_SP") - tr.column("WOB_0")
    d_rpm = tr.column("RPM_SP") - tr.column("RPM_0")
    assert np.all(d_wob[:60] == 0.0)
    np.testing.assert_allclose(np.abs(d_wob[60:]), 200.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(d_rpm[60:]), 2.0, atol=1e-9)
    # sq(i, 60, P) = +1 iff (i - 60) mod P < P/2; row = i - 1. i = 61..89: both +; i = 90..119: WOB +, RPM -.
    assert np.all(d_wob[60:119] > 0) and d_wob[119] < 0 and np.all(d_wob[119:179] < 0) and d_wob[179] > 0
    assert np.all(d_rpm[60:89] > 0) and np.all(d_rpm[89:119] < 0) and d_rpm[119] > 0


def test_sim1_thesis_figures(runs) -> None:
    tr = runs[1].trace
    assert mean_between(tr, "ROP", 60, 180) == pytest.approx(11.5, abs=0.2)
    assert mean_between(tr, "MSE", 60, 180) == pytest.approx(184.0, abs=1.0)
    assert value_at(tr, "WOB_0", 4000) == pytest.approx(13000.0, abs=100.0)
    assert value_at(tr, "RPM_0", 4000) == pytest.approx(90.0, abs=1.0)
    assert mean_between(tr, "ROP", 2700, 4000) == pytest.approx(31.5, abs=0.5)


def test_sim2_exits_dysfunction_at_max_rate(runs) -> None:
    tr = runs[2].trace
    assert mean_between(tr, "MSE", 60, 180) == pytest.approx(300.0, abs=10.0)
    rate = (value_at(tr, "WOB_0", 1500) - value_at(tr, "WOB_0", 181)) / (1500 - 181)
    assert rate == pytest.approx(-2.5, abs=0.01)
    assert mean_between(tr, "MSE", 1740, 1860) == pytest.approx(181.0, abs=2.5)


def test_sim3_rop_limit(runs) -> None:
    tr = runs[3].trace
    assert mean_between(tr, "WOB_0", 1300, 1500) == pytest.approx(10900.0, abs=200.0)
    assert mean_between(tr, "RPM_0", 1300, 1500) == pytest.approx(71.0, abs=1.0)
    assert mean_between(tr, "ROP", 1500, 3000) == pytest.approx(20.0, abs=0.3)


def test_sim4_torque_limit_and_step(runs) -> None:
    r = runs[4]
    tr = r.trace
    first_gate = next(k for k, f in enumerate(r.predictive) if f)
    assert 1000 <= first_gate <= 1300
    assert value_at(tr, "RPM_0", 1999) == pytest.approx(111.0, abs=2.0)
    drop = value_at(tr, "WOB_0", 1999) - mean_between(tr, "WOB_0", 2400, 2600)
    assert drop == pytest.approx(900.0, abs=150.0)
    # The reported figure starts from the last row before the step (1999 is already after the first cut).
    reported = next(f for f in article3.figures(r) if f.label == "WOB_0 drop after torque step")
    assert reported.run == pytest.approx(900.0, abs=10.0)
    assert value_at(tr, "RPM_0", 3500) == pytest.approx(120.0, abs=1.0)
    t = tr.column("time")
    assert np.all(tr.column("T")[t < 1999] < 10000.0)


def test_sim5_formation_shifts(runs) -> None:
    r = runs[5]
    tr = r.trace
    switches = [k for k in range(1, len(r.formation)) if r.formation[k] != r.formation[k - 1]]
    assert len(switches) == 2
    assert switches[0] == pytest.approx(580, abs=20)
    assert switches[1] == pytest.approx(2200, abs=150)
    assert value_at(tr, "WOB_0", switches[1] - 1) == pytest.approx(12000.0, abs=150.0)
    assert value_at(tr, "RPM_0", switches[1] - 1) == pytest.approx(109.0, abs=1.5)
    assert mean_between(tr, "MSE", 1800, switches[1]) == pytest.approx(149.0, abs=1.0)
    assert mean_between(tr, "ROP", 1800, switches[1]) == pytest.approx(43.0, abs=1.0)
    assert value_at(tr, "WOB_0", 5000) == pytest.approx(13000.0, abs=100.0)


def test_short_duration_is_a_prefix_of_the_full_run(runs) -> None:
    short = article3.run(2, duration_s=500)
    assert short.trace.rows == runs[2].trace.rows[:500]


def test_unknown_sim_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="1..5"):
        article3.run(6)


def test_report_prints_thesis_beside_run(runs) -> None:
    text = article3.report(runs[3])
    assert "10,900" in text and "Simulation 3" in text


def test_cli_writes_csv_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["reproduce", "article3", "--sim", "1", "--out", str(tmp_path), "--duration", "400"])
    assert code == 0
    out = capsys.readouterr().out
    assert "thesis" in out and "sim1.csv" in out
    csv_path = tmp_path / "sim1.csv"
    header = csv_path.read_text().splitlines()[0]
    assert header == "time,WOB,WOB_0,WOB_SP,RPM,RPM_0,RPM_SP,ROP,T,MSE,dMSEdWOB,dMSEdRPM"
    back = Trace.read_csv(csv_path)
    assert len(back) == 400
    assert back.rows == article3.run(1, duration_s=400).trace.rows  # CSV floats round-trip exactly
    png = tmp_path / "sim1.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_no_plot_and_error_exit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "article3", "--sim", "2", "--out", str(tmp_path), "--no-plot", "--duration", "10"]) == 0
    assert (tmp_path / "sim2.csv").exists() and not (tmp_path / "sim2.png").exists()
    assert main(["reproduce", "article3", "--sim", "9", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().err.startswith("error: ")
    assert main(["reproduce", "article3", "--out", str(tmp_path)]) == 1


def test_oracle_is_not_trivially_equal_to_itself_under_a_changed_rule() -> None:
    """Guard: the comparison can fail — a different penalty distance changes the trace visibly."""
    assert not math.isclose(oracle_plant("A", 13000, 160, 0.0)[0], oracle_plant("A", 13000, 90, 0.0)[0])


def test_text_variant_matches_reference_where_the_rules_agree(runs) -> None:
    """Sim 1 has no constraint: the text variant's seeker follows the same path (up to Eq. 13 rounding)."""
    text = article3.run(1, reference=False)
    np.testing.assert_allclose(np.array(text.trace.rows), np.array(runs[1].trace.rows), rtol=0, atol=1e-6)


def test_text_variant_differs_after_the_torque_step(runs) -> None:
    """Sim 4: the text resets the reactive integral after recovery, so the WOB_0 drop is smaller."""
    text = article3.run(4, reference=False)
    t = runs[4].trace.column("time")
    before = t < 1999
    np.testing.assert_allclose(text.trace.column("WOB_0")[before], runs[4].trace.column("WOB_0")[before], atol=1e-6)
    drop_ref = value_at(runs[4].trace, "WOB_0", 1999) - value_at(runs[4].trace, "WOB_0", 3000)
    drop_text = value_at(text.trace, "WOB_0", 1999) - value_at(text.trace, "WOB_0", 3000)
    assert drop_text < drop_ref - 10.0


def test_cli_text_variant_file_names(tmp_path: Path) -> None:
    args = ["reproduce", "article3", "--sim", "3", "--text-variant", "--duration", "50", "--out", str(tmp_path)]
    assert main(args) == 0
    assert (tmp_path / "sim3_text.csv").exists() and (tmp_path / "sim3_text.png").exists()
