"""Article 2 §6 Sims 1-4 (OpenLab, 12 1/4 in) on the full-scale rig, driven by ``WobSeeker.article2_openlab``.

As in the article: RPM ramped to 100, WOB ramped to WOB0, one excitation period without
adaptation, then optimisation. The seeker only sees noisy measurements (Table 2: WOB ~ N(0,
1000) kg from the hook load, torque ~ N(0, 333) N·m, hook position ~ N(0, 0.01) m); the plant's
PI autodriller regulates the noisy WOB. ROP comes from the Kalman filter on the bit position
corrected for drill-string compliance (Eq. 16) with a low-passed WOB. The seeker runs at the
article's dt = 0.1 s, like the plant.

CSV ``article2_sim{N}.csv``, one row per second: ``time,WOB,WOB_0,WOB_SP,RPM,ROP,T`` (WOB the
low-passed measurement the seeker saw, T as measured, ROP in m/h as the seeker saw it) plus
``WOB_true``, ``ROP_true``, ``T_filt`` (the reactive loop's 5 s average), ``J``, ``dJdWOB``, ``dTdWOB``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.es import Sample, WobSeeker
from controller.estimators import LowPassFilter, MovingAverage, RopKalmanFilter, bit_position_m
from controller.reproduce.trace import Figure, Trace, Track, format_figures, mean_between, plot_tracks, value_at
from gateway.contract.errors import ConfigError
from simrig.fullscale import ARTICLE2_LAW, ARTICLE2_NOISE, FullScaleConfig, FullScaleRig

COLUMNS = (
    "time", "WOB", "WOB_0", "WOB_SP", "RPM", "ROP", "T",
    "WOB_true", "ROP_true", "T_filt", "J", "dJdWOB", "dTdWOB",
)  # fmt: skip
DT_S = 0.1


@dataclass(frozen=True)
class OpenLabSim:
    number: int
    wob0_kg: float
    torque_limit_nm: float | None = None
    duration_s: float = 2500.0


SIMS = {
    1: OpenLabSim(1, 7000.0),
    2: OpenLabSim(2, 15000.0),
    3: OpenLabSim(3, 7000.0, torque_limit_nm=6000.0),
    4: OpenLabSim(4, 10000.0),
}


@dataclass(frozen=True)
class OpenLabProgram:
    rpm: float = 100.0
    rpm_ramp_s: float = 30.0
    wob_ramp_s: float = 60.0
    #: Low-pass of the noisy hook-load WOB, s: the seeker's regressor and the compliance correction use it
    #: (Article 2 §3.2: filter very noisy data; raw 1000 kg noise against a 500 kg dither attenuates the
    #: least-squares slope five-fold).
    wob_filter_tau_s: float = 5.0
    #: Kalman filter: Article 2 gives no tuning; Article 1's sigma_p = 3e-5 m/s² lags the 180 s dither by
    #: ~25 s and halves the gradient, so a faster filter is used (sigma_m = the hook-position noise).
    kf_sigma_p_m_s2: float = 1e-4
    kf_sigma_m_m: float = 1e-2


@dataclass
class OpenLabRun:
    sim: OpenLabSim
    trace: Trace
    seed: int
    adapt_start_s: float = math.nan
    first_gate_s: float = math.nan


def sim(number: int) -> OpenLabSim:
    try:
        return SIMS[number]
    except KeyError as e:
        raise ConfigError(f"Article 2 (OpenLab) has simulations 1..4, but got --sim {number}") from e


def run(
    number: int, seed: int = 1, duration_s: float | None = None, program: OpenLabProgram | None = None
) -> OpenLabRun:
    sc = sim(number)
    prog = program or OpenLabProgram()
    cfg = FullScaleConfig(law=ARTICLE2_LAW, noise=ARTICLE2_NOISE)
    rig = FullScaleRig(cfg, np.random.default_rng(seed))
    if sc.torque_limit_nm is None:
        seeker = WobSeeker.article2_openlab(sc.wob0_kg)
    else:
        seeker = WobSeeker.article2_openlab(sc.wob0_kg, torque_limit_nm=sc.torque_limit_nm, safety_factor=3.0)
    kf = RopKalmanFilter(prog.kf_sigma_p_m_s2, prog.kf_sigma_m_m)
    wob_lp = LowPassFilter(prog.wob_filter_tau_s)
    t_filt = MovingAverage(int(round(seeker.config.reactive_avg_s / DT_S)))
    out = OpenLabRun(sc, Trace(COLUMNS), seed)
    duration = sc.duration_s if duration_s is None else float(duration_s)
    ramp_end = prog.rpm_ramp_s + prog.wob_ramp_s
    wob_sp = rpm_sp = 0.0
    wob0 = sc.wob0_kg
    per_row = int(round(1.0 / DT_S))
    for k in range(int(round(duration / DT_S))):
        t = k * DT_S
        m = rig.step(wob_sp, rpm_sp, DT_S)
        w_f = wob_lp.update(m.wob_kg, DT_S)
        rop = kf.update(bit_position_m(-m.block_pos_m, w_f, cfg.compliance_m_per_n), DT_S)
        tf = t_filt.push(m.torque_nm)
        if t < ramp_end:
            rpm_sp = prog.rpm * min(1.0, t / prog.rpm_ramp_s)
            wob_sp = sc.wob0_kg * min(1.0, max(0.0, (t - prog.rpm_ramp_s) / prog.wob_ramp_s))
        else:
            sp = seeker.step(Sample(wob=w_f, rpm=m.rpm, torque=m.torque_nm, rop=rop), DT_S)
            wob_sp, wob0 = sp.wob, sp.wob0
            st = seeker.state
            if st.adapting and math.isnan(out.adapt_start_s):
                out.adapt_start_s = t
            if st.predictive_active and math.isnan(out.first_gate_s):
                out.first_gate_s = t
        if k % per_row == 0:
            st = seeker.state
            j = st.objective if t >= ramp_end else math.nan
            out.trace.append((t, w_f, wob0, wob_sp, m.rpm, rop, m.torque_nm,
                              m.wob_true_kg, m.rop_true_m_h, tf, j, st.g_wob, st.g_torque))  # fmt: skip
    return out


def figures(r: OpenLabRun) -> list[Figure]:
    tr, n = r.trace, r.sim.number
    end = float(tr.column("time")[-1])
    start = r.adapt_start_s
    law = ARTICLE2_LAW
    f = [
        Figure("founder point of the plant (J-optimum)", "12000 kg, 64.5 m/h", law.j_optimum_kg(100.0, 0.0035), "kg"),
        Figure("initial mean ROP (first excitation)", {1: "30", 2: "69", 3: "30", 4: "54"}[n],
               mean_between(tr, "ROP_true", start - 180, start), "m/h"),
        Figure("mean WOB (true) last 300 s", {1: "11800", 2: "11750", 3: "8900", 4: "11900"}[n],
               mean_between(tr, "WOB_true", end - 300, end + 1), "kg"),
        Figure("mean ROP (true) last 300 s", {1: "64", 2: "64", 3: "46", 4: "64.3"}[n],
               mean_between(tr, "ROP_true", end - 300, end + 1), "m/h"),
        Figure("WOB_0 at end", "-", value_at(tr, "WOB_0", end), "kg"),
    ]  # fmt: skip
    if n == 3:
        f.append(Figure("predictive gate stops WOB_0", "about 550", r.first_gate_s, "s"))
        f.append(Figure("max 5 s torque after the gate", "< 6000", _max_after(tr, "T_filt", r.first_gate_s), "N·m"))
    return f


def _max_after(tr: Trace, name: str, t0: float) -> float:
    t = tr.column("time")
    sel = t >= t0
    return float(tr.column(name)[sel].max()) if sel.any() else math.nan


def report(r: OpenLabRun) -> str:
    return format_figures(f"Article 2 §6, Simulation {r.sim.number} (full-scale rig, seed {r.seed})", figures(r))


TRACKS = (
    Track("WOB [kg]", ("WOB_true", "WOB_0", "WOB_SP"), styles=("-", "-", ":")),
    Track("ROP [m/h]", ("ROP", "ROP_true")),
    Track("dJ/dWOB", ("dJdWOB",), hlines=(0.0,)),
    Track("T [N·m]", ("T", "T_filt")),
)


def write(r: OpenLabRun, out_dir: Path, plot: bool = True) -> list[Path]:
    n = r.sim.number
    paths = [r.trace.write_csv(out_dir / f"article2_sim{n}.csv")]
    if plot:
        tracks = list(TRACKS)
        if r.sim.torque_limit_nm is not None:
            tracks[3] = Track("T [N·m]", ("T", "T_filt"), hlines=(r.sim.torque_limit_nm,))
        paths.append(plot_tracks(r.trace, tracks, out_dir / f"article2_sim{n}.png", f"Article 2 (OpenLab) Sim {n}"))
    return paths
