"""Article 1 Simulations 1-4 on the full-scale rig (:mod:`simrig.fullscale`), driven by ``WobSeeker.article1``.

Article 1 ran OpenLab (8 1/2 in section from 2500 m, 150 rpm, three 27 m stands with
connections). Each stand: ramp RPM and WOB, drill at constant WOB for three minutes, then the
seeker takes over; its first excitation period runs without adaptation. Sims 1-2 are noise-free
(the seeker gets the simulator's true ROP, gamma = 400); Sims 3-4 add Table 2 noise on block
position and torque and estimate ROP with the Kalman filter on the block position (gamma = 250).
Sims 2 and 4 impose a 5000 N·m torque limit.

The plant runs at ``PLANT_DT_S`` (0.1 s) under the autodriller; the seeker runs at 1 s.
CSV: one row per second, ``time,WOB,WOB_0,WOB_SP,RPM,ROP,T`` (WOB as measured, ROP in m/h as the
seeker saw it, T the measured torque) plus ``T_avg`` (5 s mean, the reactive loop's input),
``ROP_true``, ``J``, ``dJdWOB``, ``dTdWOB``, ``depth`` (m drilled) and ``stand``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from controller.es import Sample, WobSeeker
from controller.estimators import MovingAverage, RopKalmanFilter
from controller.reproduce.trace import Figure, Trace, Track, format_figures, mean_between, plot_tracks, value_at
from gateway.contract.errors import ConfigError
from simrig.fullscale import (
    ARTICLE1_LAW,
    ARTICLE1_NOISE,
    FullScaleConfig,
    FullScaleMeasurement,
    FullScaleRig,
    SensorNoise,
)

COLUMNS = (
    "time", "WOB", "WOB_0", "WOB_SP", "RPM", "ROP", "T",
    "T_avg", "ROP_true", "J", "dJdWOB", "dTdWOB", "depth", "stand",
)  # fmt: skip
#: Plant integration step, s (the seeker's step is the article's 1 s).
PLANT_DT_S = 0.1


class Phase(Enum):
    CONNECTION = 0
    RAMP = 1
    HOLD = 2
    OPTIMIZE = 3


@dataclass(frozen=True)
class StandProgram:
    """How each stand is drilled (Article 1 "Simulation results")."""

    stand_m: float = 27.0
    stands: int = 3
    rpm: float = 150.0
    rpm_ramp_s: float = 30.0
    wob_ramp_s: float = 60.0
    #: Constant-WOB drilling at the start of a stand, s (three minutes), counted from the ramp's end.
    hold_s: float = 180.0
    #: Connection time between stands (pull off, add a stand), s.
    connection_s: float = 300.0
    #: Kalman filter (Table 2): sigma_p m/s², sigma_m m.
    kf_sigma_p_m_s2: float = 3e-5
    kf_sigma_m_m: float = 1e-2
    #: Safety cap on the run length, s.
    max_s: float = 20000.0


@dataclass(frozen=True)
class Simulation:
    number: int
    noisy: bool
    torque_limit_nm: float | None = None


SIMULATIONS = {
    1: Simulation(1, noisy=False),
    2: Simulation(2, noisy=False, torque_limit_nm=5000.0),
    3: Simulation(3, noisy=True),
    4: Simulation(4, noisy=True, torque_limit_nm=5000.0),
}
WOB0_KG = 2000.0


@dataclass
class Article1Run:
    simulation: Simulation
    trace: Trace
    seed: int
    stand_end_s: list[float]
    first_gate_s: float = math.nan
    reactive_activations: int = 0


def simulation(number: int) -> Simulation:
    try:
        return SIMULATIONS[number]
    except KeyError as e:
        raise ConfigError(f"Article 1 has simulations 1..4, but got --sim {number}") from e


def make_seeker(sim: Simulation) -> WobSeeker:
    if sim.torque_limit_nm is None:
        return WobSeeker.article1(WOB0_KG, noisy=sim.noisy)
    return WobSeeker.article1(WOB0_KG, noisy=sim.noisy, torque_limit_nm=sim.torque_limit_nm)


def run(
    number: int, seed: int = 1, duration_s: float | None = None, program: StandProgram | None = None
) -> Article1Run:
    """Run Simulation ``number``: three stands (or until ``duration_s``)."""
    sim = simulation(number)
    prog = program or StandProgram()
    noise = ARTICLE1_NOISE if sim.noisy else SensorNoise()
    rig = FullScaleRig(FullScaleConfig(law=ARTICLE1_LAW, noise=noise), np.random.default_rng(seed))
    seeker = make_seeker(sim)
    kf = RopKalmanFilter(prog.kf_sigma_p_m_s2, prog.kf_sigma_m_m)
    t_avg = MovingAverage(5)
    out = Article1Run(sim, Trace(COLUMNS), seed, [])
    sub = int(round(1.0 / PLANT_DT_S))
    limit_s = prog.max_s if duration_s is None else float(duration_s)
    stand, stand_top_m = 0, 0.0
    phase, phase_t0 = Phase.RAMP, 0.0
    wob0 = WOB0_KG
    wob_sp = rpm_sp = 0.0
    reactive_before = False
    for t in range(int(limit_s)):
        # The rig runs 1 s under the held setpoints; the seeker then sees the end-of-second sample.
        for _ in range(sub):
            m = rig.step(wob_sp, rpm_sp, PLANT_DT_S)
            rop_kf = kf.update(-m.block_pos_m, PLANT_DT_S)  # the filter's h decreases while drilling
        rop = rop_kf if sim.noisy else m.rop_true_m_h
        ta = t_avg.push(m.torque_nm)
        since = t - phase_t0
        if phase is Phase.CONNECTION and since >= prog.connection_s:
            phase, phase_t0, since = Phase.RAMP, t, 0
            kf.reset()
        if phase is Phase.RAMP:
            rpm_sp = prog.rpm * min(1.0, since / prog.rpm_ramp_s)
            ramp = (since - prog.rpm_ramp_s) / prog.wob_ramp_s
            wob_sp = wob0 * min(1.0, max(0.0, ramp))
            if ramp >= 1.0:
                phase, phase_t0 = Phase.HOLD, t
        elif phase is Phase.HOLD and since >= prog.hold_s:
            phase, phase_t0 = Phase.OPTIMIZE, t
            seeker.reset(wob0)
        if phase is Phase.OPTIMIZE:
            sp = seeker.step(Sample(wob=m.wob_kg, rpm=m.rpm, torque=m.torque_nm, rop=rop), 1.0)
            wob_sp, wob0 = sp.wob, sp.wob0
            st = seeker.state
            if st.predictive_active and math.isnan(out.first_gate_s):
                out.first_gate_s = float(t)
            if st.reactive_active and not reactive_before:
                out.reactive_activations += 1
            reactive_before = st.reactive_active
            if m.bit_depth_m - stand_top_m >= prog.stand_m:
                out.stand_end_s.append(float(t))
                stand += 1
                stand_top_m = m.bit_depth_m
                if stand >= prog.stands:
                    _record(out, t, m, wob0, wob_sp, rop, ta, seeker, phase, stand)
                    break
                phase, phase_t0 = Phase.CONNECTION, t
                wob_sp = rpm_sp = 0.0
        _record(out, t, m, wob0, wob_sp, rop, ta, seeker, phase, stand)
    return out


def _record(
    out: Article1Run, t: int, m: FullScaleMeasurement, wob0: float, wob_sp: float, rop: float, ta: float,
    seeker: WobSeeker, phase: Phase, stand: int,
) -> None:  # fmt: skip
    st = seeker.state
    j = st.objective if phase is Phase.OPTIMIZE else math.nan
    out.trace.append((
        t, m.wob_kg, wob0, wob_sp, m.rpm, rop, m.torque_nm,
        ta, m.rop_true_m_h, j, st.g_wob, st.g_torque, m.bit_depth_m, stand,
    ))  # fmt: skip


def figures(r: Article1Run, baseline: Article1Run | None = None) -> list[Figure]:
    tr, n = r.trace, r.simulation.number
    end = float(tr.column("time")[-1])
    first_end = r.stand_end_s[0] if r.stand_end_s else end
    law = ARTICLE1_LAW
    f = [
        Figure("ROP at 2000 kg (plant)", "23", law.rop_m_h(2000.0, 150.0), "m/h"),
        Figure("J-optimum of the plant", "4700 kg, 43 m/h", law.j_optimum_kg(150.0, 0.005), "kg"),
        Figure("first stand ends", "about 2850 (Sim 1)", first_end, "s"),
        Figure("WOB_0 at end of stand 1", "about 4300 (Sim 1)", value_at(tr, "WOB_0", first_end), "kg"),
        Figure("true ROP gain over stand 1", "18 (Sim 1), 12 (Sim 3)",
               mean_between(tr, "ROP_true", first_end - 120, first_end) - law.rop_m_h(2000.0, 150.0), "m/h"),
        Figure("WOB_0 at end", "-> 4700 (Sims 1, 3)", value_at(tr, "WOB_0", end), "kg"),
    ]  # fmt: skip
    if n in (2, 4):
        f.append(Figure("predictive gate first stops WOB_0", "after 1400 s (Sim 2)", r.first_gate_s, "s"))
        f.append(Figure("reactive activations (T_avg > limit)", "0 (Sim 2), several (Sim 4)",
                        float(r.reactive_activations)))  # fmt: skip
    if baseline is not None:
        extra = (end - float(baseline.trace.column("time")[-1])) / 60.0
        f.append(Figure("extra time for 3 stands vs unconstrained", "about 23 (Sim 2)", extra, "min"))
    return f


def report(r: Article1Run, baseline: Article1Run | None = None) -> str:
    sim = r.simulation
    kind = "noisy" if sim.noisy else "noise-free"
    title = f"Article 1, Simulation {sim.number} (full-scale rig, {kind}, seed {r.seed})"
    return format_figures(title, figures(r, baseline))


TRACKS = (
    Track("ROP [m/h]", ("ROP", "ROP_true")),
    Track("J [m/h]", ("J",)),
    Track("WOB [kg]", ("WOB", "WOB_0", "WOB_SP"), styles=("-", "-", ":")),
    Track("T [N·m]", ("T", "T_avg")),
    Track("dJ/dWOB", ("dJdWOB",), hlines=(0.0,)),
)


def write(r: Article1Run, out_dir: Path, plot: bool = True) -> list[Path]:
    n = r.simulation.number
    paths = [r.trace.write_csv(out_dir / f"article1_sim{n}.csv")]
    if plot:
        tracks = list(TRACKS)
        if r.simulation.torque_limit_nm is not None:
            tracks[3] = Track("T [N·m]", ("T", "T_avg"), hlines=(r.simulation.torque_limit_nm,))
        paths.append(plot_tracks(r.trace, tracks, out_dir / f"article1_sim{n}.png", f"Article 1 Simulation {n}"))
    return paths
