"""Benchmark: time to reach 95 % of the optimal objective, proposed least-squares ES vs classical ES.

Both seekers drive the same plant with the same seeded sensor noise, amplitude, period and
adaptation gain; each sees ``J = ROP_kf - mu*WOB`` with the ROP from the same Kalman filter on the
noisy block position. Plants: the full-scale rig of Article 1 (8 1/2 in, 150 rpm, 1 s steps,
``simrig.fullscale``), the lab rig of Article 2 (concrete A with the founder layer, 200 rpm,
50 Hz, ``simrig.offline``) and Article 3's extended model (``simrig.extended``, WOB + RPM, MSE,
with torque/ROP noise added): formation A from Sim 1's start, and "A -> B": A's optimum, then the
rock turns to B (see below). Classical ES there is two sine-dithered loops (WOB, RPM) on the MSE.
"Reached" (``t95``) = the plant's true static ``J`` at the seeker's base (WOB0, and RPM0 on
Article 3; never the dithered setpoint) is within 5 % of the way from the start to the optimum
and stays there for the next ``DWELL_PERIODS`` (5) dither periods (Article 1: 1200 s, lab: 200 s,
Article 3: 600 s) or to the end of the run if that comes first; the first such time counts.
Also printed (``to-end``): the older criterion, "stays there until the end of the run", which on
a noisy plant measures the last excursion of the dithering base and so grows with the run length.
Same criterion for every method. The ratio is classical / proposed (> 1: the proposed ES is
faster); ``warm/classical`` is the time of the proposed ES with the warm start over classical ES
(:mod:`controller.warmstart`: a WOB step test inside the limits, a local quadratic, ES from its
optimum; on Article 3 the 2-D trust-region design of :mod:`controller.warmstart2d`, re-run when
the formation guard sees the change). Every time counts from the first seeker step (A -> B: from
the change), so the warm start's step test is included in its time. "A -> B" drills formation A
from A's optimum for ``AB_PRE_S`` s (windows, filters and guard settled), then the rock turns to
B under every method at the same time.

    .venv/bin/python benchmarks/es_convergence.py [--seeds 5] [--max-s 9000] [--lab-max-s 700]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from controller.classical import ClassicalEs, ClassicalEsConfig
from controller.es import Sample, WobRpmSeeker, WobSeeker
from controller.estimators import RopKalmanFilter
from controller.formation_guard import GuardConfig
from controller.objectives import bit_area_mm2, mse_mpa
from controller.reproduce.lab_blocks import lab_j_optimum_kg
from controller.warmstart import StepTestConfig, WarmStart
from gateway.contract.units import CM_MIN_PER_M_H
from simrig.bitrock import CONCRETE_A
from simrig.extended import FORMATION_A, FORMATION_B, ExtendedRig, ExtendedRigConfig, bit_response
from simrig.founder import founder_rop
from simrig.fullscale import ARTICLE1_LAW, ARTICLE1_NOISE, FullScaleConfig, FullScaleRig, SensorNoise
from simrig.offline import OfflineLabConfig, OfflineLabRig
from simrig.plant import LabRigConfig

MU = 0.005  # m/h per kg (Article 1 Table 1)
RPM = 150.0
WOB0 = 2000.0
AMPLITUDE = 200.0
PERIOD = 240.0
GAIN = 250.0  # kg^2 h/m/s (Article 1 Table 2)
HOLD_S = 180
PLANT_DT = 0.1
#: Article 1: least-squares samples skipped after each square-wave switch (WobSeeker.lsq_settle_s).
#: The ROP comes from a Kalman filter on the block position; the string's compression at each
#: switch and the filter's lag correlate with the dither and bias dJ/dWOB upward (the base creeps
#: above the optimum, noise-free too); the last 30 s of each 120 s half-period are settled.
ART1_SETTLE_S = 90.0
#: The criterion's dwell: reached = within 95 % for this many dither (WOB) periods from then on.
DWELL_PERIODS = 5


def t95_of(ok: list[bool], dwell_steps: int, dt_s: float) -> tuple[float, float]:
    """(dwell t95, to-end t95) in s from a per-step "within 95 %" trace; nan when never.

    Dwell: the first step from which the next ``dwell_steps`` steps are all within, or all the
    steps to the end of the run if fewer are left (a lab run ends with the block). To-end: the
    first step after which every step is within.
    """
    dwell = to_end = math.nan
    run = 0
    for k in range(len(ok) - 1, -1, -1):  # backwards: run = within-streak starting at k
        run = run + 1 if ok[k] else 0
        if run >= min(dwell_steps, len(ok) - k):
            dwell = k * dt_s
        if run == len(ok) - k:
            to_end = k * dt_s
    return dwell, to_end


def true_j(wob_kg: float) -> float:
    return ARTICLE1_LAW.rop_m_h(wob_kg, RPM) - MU * wob_kg


def run(kind: str, seed: int, noisy: bool, max_s: int) -> tuple[float, float, float]:
    """Seconds (after the hold) to 95 % (dwell, to-end); and the final base WOB."""
    rig = FullScaleRig(FullScaleConfig(law=ARTICLE1_LAW, noise=ARTICLE1_NOISE if noisy else SensorNoise()),
                       np.random.default_rng(seed))  # fmt: skip
    kf = RopKalmanFilter(3e-5, 1e-2)
    if kind in ("proposed", "warm"):
        seeker = WobSeeker.article1(WOB0, noisy=True, gain=GAIN, lsq_settle_s=ART1_SETTLE_S)
        if kind == "warm":
            seeker = WarmStart(seeker, StepTestConfig.full_scale())
    else:
        classical = ClassicalEs(ClassicalEsConfig(u0=WOB0, amplitude=AMPLITUDE, period_s=PERIOD, gain=GAIN))
    j0, j_opt = true_j(WOB0), true_j(ARTICLE1_LAW.j_optimum_kg(RPM, MU))
    target = j0 + 0.95 * (j_opt - j0)
    wob_sp, base = 0.0, WOB0
    trace: list[bool] = []
    for t in range(max_s):
        wob_sp = min(WOB0, WOB0 * t / 60.0) if t < HOLD_S else wob_sp
        for _ in range(int(round(1.0 / PLANT_DT))):
            m = rig.step(wob_sp, min(RPM, RPM * t / 30.0), PLANT_DT)
            rop = kf.update(-m.block_pos_m, PLANT_DT)
        if not noisy:
            rop = m.rop_true_m_h
        if t < HOLD_S:
            continue
        if kind != "classical":
            sp = seeker.step(Sample(wob=m.wob_kg, rpm=m.rpm, torque=m.torque_nm, rop=rop), 1.0)
            wob_sp, base = sp.wob, sp.wob0
        else:
            wob_sp = classical.step(rop - MU * m.wob_kg, 1.0)
            base = classical.u_bar
        trace.append(true_j(base) >= target)
    return (*t95_of(trace, int(DWELL_PERIODS * PERIOD), 1.0), base)


LAB_MU = 0.1  # cm/min per kg (Article 2 Table 1)
LAB_WOB0 = 15.0


def lab_true_j(wob_kg: float) -> float:
    return founder_rop(CONCRETE_A.rop_cm_min(wob_kg, 200.0)) - LAB_MU * wob_kg


def run_lab(kind: str, seed: int, max_s: float) -> tuple[float, float, float]:
    """Lab rig at 50 Hz: on bottom at 15 kg, then the seeker; seconds to 95 % (staying) and the final base."""
    cfg = OfflineLabConfig(rig=LabRigConfig(pilot_depth_m=0.05, initial_block_pos_m=0.899))
    rig = OfflineLabRig(cfg, np.random.default_rng(seed))
    dt = cfg.dt_s
    rig.tare()
    rig.command_velocity(0.002)
    for _ in range(int(10.0 / dt)):  # tag the pilot hole's floor (bounded: 10 s)
        if rig.step().wob_kg > 2.0:
            break
    rig.set_rpm(200.0)
    kf = RopKalmanFilter(2e-6, 5e-6)
    for k in range(int(20.0 / dt)):  # ramp to 15 kg and settle
        rig.command_wob(min(LAB_WOB0, 2.0 + k * dt))
        s = rig.step()
        kf.update(-s.block_pos_m, dt)
    if kind in ("proposed", "warm"):
        seeker = WobSeeker.article2_lab(LAB_WOB0)
        if kind == "warm":
            seeker = WarmStart(seeker, StepTestConfig.lab())
    else:  # same amplitude, period and per-second gain as the proposed preset (gamma = 0.006 per sample)
        classical = ClassicalEs(ClassicalEsConfig(u0=LAB_WOB0, amplitude=2.5, period_s=40.0, gain=0.006 / dt))
    j0, j_opt = lab_true_j(LAB_WOB0), lab_true_j(lab_j_optimum_kg())
    target = j0 + 0.95 * (j_opt - j0)
    base = LAB_WOB0
    trace: list[bool] = []
    for _k in range(int(max_s / dt)):
        s = rig.step()
        rop = kf.update(-s.block_pos_m, dt)
        if kind != "classical":
            sp = seeker.step(Sample(wob=s.wob_kg, rpm=s.rpm, torque=s.torque_nm, rop=rop), dt)
            rig.command_wob(sp.wob)
            base = sp.wob0
        else:
            rig.command_wob(classical.step(rop * CM_MIN_PER_M_H - LAB_MU * s.wob_kg, dt))
            base = classical.u_bar
        trace.append(lab_true_j(base) >= target)
        if s.target_depth:
            break
    return (*t95_of(trace, int(round(DWELL_PERIODS * 40.0 / dt)), dt), base)


ART3_NOISE_T_NM = 100.0  # torque reading noise, N.m (Article 3 is noise-free; these runs add some)
ART3_NOISE_ROP_M_H = 0.3  # ROP estimate noise, m/h


def art3_optimum(formation: object) -> tuple[float, float, float]:
    """Brute-force MSE minimum of the extended model: (MSE, WOB, RPM) on a 50 kg x 0.5 rpm grid."""
    wobs = np.arange(9000.0, 16000.0, 50.0)
    rpms = np.arange(60.0, 130.0, 0.5)
    return min((bit_response(formation, w, r).mse_mpa, w, r) for w in wobs for r in rpms)  # type: ignore[arg-type]


#: A -> B: seconds drilled in A (from A's optimum) before the rock turns to B.
AB_PRE_S = 1500


def run_art3(kind: str, seed: int, formation: object, wob0: float, rpm0: float, max_s: int,
             pre_s: int = 0) -> tuple[float, float, float]:
    """Article 3 extended model (1 s steps, noisy T and ROP): seconds to 95 % (dwell, to-end); final base WOB.

    ``pre_s > 0``: drill formation A for ``pre_s`` s first, then switch the rock to ``formation``;
    times count from the switch and the start point of the criterion is ``(wob0, rpm0)``.
    """
    rng = np.random.default_rng(seed)
    rig = ExtendedRig(ExtendedRigConfig(formation=FORMATION_A if pre_s else formation))  # type: ignore[arg-type]
    if kind in ("proposed", "warm"):
        if kind == "warm":  # the warm start re-runs its 2-D test when the guard sees a change
            seeker = WarmStart(WobRpmSeeker.article3(wob0, rpm0, formation_guard=GuardConfig()),
                               StepTestConfig.full_scale_2d())
        else:
            seeker = WobRpmSeeker.article3(wob0, rpm0)
    else:  # sine dithers at the proposed ES's periods and amplitudes; gains give its maximal rates
        es_w = ClassicalEs(ClassicalEsConfig(u0=wob0, amplitude=200.0, period_s=120.0, gain=1000.0, maximise=False))
        es_r = ClassicalEs(ClassicalEsConfig(u0=rpm0, amplitude=2.0, period_s=60.0, gain=0.15, maximise=False))
    mse0 = bit_response(formation, wob0, rpm0).mse_mpa  # type: ignore[arg-type]
    mse_opt = art3_optimum(formation)[0]
    target = mse0 - 0.95 * (mse0 - mse_opt)
    wob_sp, rpm_sp, base_w, base_r = wob0, rpm0, wob0, rpm0
    trace: list[bool] = []
    for t in range(max_s + pre_s):
        if pre_s and t == pre_s:
            rig.state.formation = formation  # type: ignore[assignment]
        st = rig.step(wob_sp, rpm_sp, 1.0)
        sample = Sample(wob=st.wob_kg, rpm=st.rpm, torque=st.torque_nm + ART3_NOISE_T_NM * rng.standard_normal(),
                        rop=max(1e-3, st.rop_m_h + ART3_NOISE_ROP_M_H * rng.standard_normal()))
        if t < 60:  # the reference procedure's 60 s without dither
            if kind != "classical":
                seeker.observe(sample, 1.0)
            continue
        if kind != "classical":
            sp = seeker.step(sample, 1.0)
            wob_sp, rpm_sp, base_w, base_r = sp.wob, sp.rpm, sp.wob0, sp.rpm0
        else:
            j = mse_mpa(sample.wob, sample.rpm, sample.torque, sample.rop, bit_area_mm2(12.25))
            wob_sp, rpm_sp = es_w.step(j, 1.0), es_r.step(j, 1.0)
            base_w, base_r = es_w.u_bar, es_r.u_bar
        if t >= (pre_s if pre_s else 60):
            trace.append(bit_response(formation, base_w, base_r).mse_mpa <= target)  # type: ignore[arg-type]
    return (*t95_of(trace, DWELL_PERIODS * 120, 1.0), base_w)


def _row(label: str, results: dict[str, tuple[float, float, float]], wall_s: float, digits: int) -> str:
    tc = results["classical"][0]
    parts = [f"{label:>14}:"]
    for kind in KINDS:
        t, _, w = results[kind]
        parts.append(f"{kind} {t:8.0f} s (base {w:8.{digits}f} kg)")
    tp, tw = results["proposed"][0], results["warm"][0]
    ratio = tc / tp if tp > 0 and math.isfinite(tc) else math.inf
    warm_ratio = tw / tc if math.isfinite(tc) and tc > 0 else math.nan
    parts.append(f"ratio classical/proposed {ratio:5.2f}  warm/classical {warm_ratio:5.2f}")
    parts.append("to-end " + " ".join(f"{k} {results[k][1]:.0f}" for k in KINDS) + f"  [{wall_s:.1f} s wall]")
    return "  ".join(parts)


def _summary(label: str, runs: list[dict[str, tuple[float, float, float]]], digits: int) -> str:
    """Mean over seeds (finite times only; 'n never' says how many runs never got there)."""
    parts = [f"{label:>14}: mean of {len(runs)}:"]
    for k in KINDS:
        for idx, name in ((0, "t95"), (1, "to-end")):
            vals = [r[k][idx] for r in runs]
            fin = [v for v in vals if math.isfinite(v)]
            miss = len(vals) - len(fin)
            parts.append(f"{k} {name} {np.mean(fin) if fin else math.nan:.0f} s" + (f" ({miss} never)" if miss else ""))
        bases = [r[k][2] for r in runs]
        parts.append(f"{k} base {min(bases):.{digits}f}-{max(bases):.{digits}f} kg")
    return "  ".join(parts)


#: Seekers compared, in print order: the proposed least-squares ES, classical ES, proposed + warm start.
KINDS = ("proposed", "classical", "warm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--max-s", type=int, default=9000, help="full-scale run length, s (classical needs ~4400)")
    ap.add_argument("--lab-max-s", type=float, default=700.0, help="lab run length, s (the block is 0.6 m)")
    ap.add_argument("--art3-max-s", type=int, default=8000, help="Article 3 run length, s")
    ap.add_argument("--plants", default="full,lab,art3", help="comma-separated subset of full,lab,art3")
    args = ap.parse_args()
    plants = set(args.plants.split(","))
    if "full" in plants:
        _full_scale(args)
    if "lab" in plants:
        _lab(args)
    if "art3" in plants:
        _art3(args)


def _full_scale(args: argparse.Namespace) -> None:
    print(f"plant: Article 1 full-scale, optimum {ARTICLE1_LAW.j_optimum_kg(RPM, MU):.0f} kg; start {WOB0:.0f} kg;"
          f" A={AMPLITUDE:.0f} kg, P={PERIOD:.0f} s, gamma={GAIN:.0f}")  # fmt: skip
    for noisy in (False, True):
        seeds = [0] if not noisy else list(range(1, args.seeds + 1))
        runs = []
        for seed in seeds:
            t0 = time.perf_counter()
            results = {kind: run(kind, seed, noisy, args.max_s) for kind in KINDS}
            label = f"noisy seed {seed}" if noisy else "noise-free"
            print(_row(label, results, time.perf_counter() - t0, 0), flush=True)
            runs.append(results)
        if noisy:
            print(_summary("noisy", runs, 0), flush=True)


def _lab(args: argparse.Namespace) -> None:
    print(f"plant: Article 2 lab rig, concrete A, optimum {lab_j_optimum_kg():.2f} kg; start {LAB_WOB0:.0f} kg;"
          " A=2.5 kg, P=40 s, gamma=0.006 per 50 Hz sample")  # fmt: skip
    runs = []
    for seed in range(1, args.seeds + 1):
        t0 = time.perf_counter()
        results = {kind: run_lab(kind, seed, args.lab_max_s) for kind in KINDS}
        print(_row(f"lab seed {seed}", results, time.perf_counter() - t0, 2), flush=True)
        runs.append(results)
    print(_summary("lab", runs, 2), flush=True)


def _art3(args: argparse.Namespace) -> None:
    art3 = (("art3 A", FORMATION_A, 8000.0, 60.0), ("art3 AB", FORMATION_B, 13000.0, 90.0))
    for label, formation, wob0, rpm0 in art3:
        opt = art3_optimum(formation)
        where = "Sim 1" if label == "art3 A" else f"A optimum; A for {AB_PRE_S} s, then B"
        print(f"plant: Article 3 extended model, formation {formation.name}, MSE optimum {opt[0]:.1f} MPa at"
              f" {opt[1]:.0f} kg / {opt[2]:.1f} rpm; start {wob0:.0f} kg / {rpm0:.0f} rpm"
              f" ({where}); noise T {ART3_NOISE_T_NM:g} N.m,"
              f" ROP {ART3_NOISE_ROP_M_H:g} m/h")  # fmt: skip
        pre_s = AB_PRE_S if label == "art3 AB" else 0
        runs = []
        for seed in range(1, args.seeds + 1):
            t0 = time.perf_counter()
            results = {kind: run_art3(kind, seed, formation, wob0, rpm0, args.art3_max_s, pre_s) for kind in KINDS}
            print(_row(f"{label} seed {seed}", results, time.perf_counter() - t0, 0), flush=True)
            runs.append(results)
        print(_summary(label, runs, 0), flush=True)


if __name__ == "__main__":
    main()
