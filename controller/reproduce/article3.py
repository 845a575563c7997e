"""Article 3 Simulations 1-5: the extended model driven by the reference procedure's seeker.

The seeker is :func:`controller.reproduce.reference_seeker.reference_article3_seeker` (or, for
the thesis-text variant, the product's ``WobRpmSeeker.article3``).

Follows the reference procedure of ``models.md`` §1 exactly (loop index ``i = 1..N``, recorded
time ``i - 1``): the plant (:class:`simrig.extended.ExtendedRig`) applies the setpoints produced
at ``i - 1`` (the initial values up to ``i = 61``); the seeker ``observe()``-s the sample for
``i <= 60`` and ``step()``-s from ``i = 61``.

Each CSV row holds the values *after* step ``i``'s update: applied ``WOB``/``RPM`` (after the
actuator update), the plant's ``ROP``/``T``/``MSE`` at those values, the bases ``WOB_0``/``RPM_0``
and setpoints ``WOB_SP``/``RPM_SP`` the seeker produced at ``i`` (applied at ``i + 1``; the
initial values before the seeker starts), and the latest gradient estimates (0 before the first
least-squares fit at ``i = 181``). In Sim 3 the gradients are those of ``J`` (the ROP-limited MSE).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.es import Sample, WobRpmSeeker
from controller.formation_guard import GuardConfig
from controller.reproduce.reference_seeker import reference_article3_seeker
from controller.reproduce.trace import Figure, Trace, Track, format_figures, mean_between, plot_tracks, value_at
from gateway.contract.errors import ConfigError
from simrig.extended import (
    FORMATION_A,
    FORMATION_B,
    ExtendedRig,
    ExtendedRigConfig,
    FormationSwitch,
    TorqueStep,
)

COLUMNS = ("time", "WOB", "WOB_0", "WOB_SP", "RPM", "RPM_0", "RPM_SP", "ROP", "T", "MSE", "dMSEdWOB", "dMSEdRPM")


@dataclass(frozen=True)
class Scenario:
    """One of the five published simulations."""

    sim: int
    wob0_kg: float
    rpm0: float
    duration_s: int
    rop_limit_m_h: float | None = None
    torque_limit_nm: float | None = None
    torque_step: TorqueStep | None = None
    switches: tuple[FormationSwitch, ...] = ()

    #: Number of initial samples the seeker only observes (no dither, no adaptation).
    OBSERVE_STEPS = 60
    #: "Off" ROP limit, m/h: large and finite like the reference (an infinite limit makes its Eq. 13 arithmetic NaN).
    ROP_LIMIT_OFF_M_H = 1e9


SCENARIOS: dict[int, Scenario] = {
    1: Scenario(1, 8000.0, 60.0, 4000),
    2: Scenario(2, 13000.0, 160.0, 6000),
    3: Scenario(3, 8000.0, 60.0, 3000, rop_limit_m_h=20.0),
    4: Scenario(4, 8000.0, 100.0, 3500, torque_limit_nm=10000.0, torque_step=TorqueStep(2000, 1000.0)),
    5: Scenario(
        5, 13000.0, 90.0, 5000, switches=(FormationSwitch(5.0, FORMATION_B), FormationSwitch(23.0, FORMATION_A))
    ),
}


@dataclass
class Article3Run:
    """A finished run: the CSV trace plus per-row extras not in the published column set."""

    scenario: Scenario
    trace: Trace
    reference: bool = True
    guard: bool = False
    formation: list[str] = field(default_factory=list)
    depth_m: list[float] = field(default_factory=list)
    predictive: list[bool] = field(default_factory=list)
    reactive: list[bool] = field(default_factory=list)


def scenario(sim: int) -> Scenario:
    """The scenario of Simulation ``sim`` (1..5)."""
    try:
        return SCENARIOS[sim]
    except KeyError as e:
        raise ConfigError(f"Article 3 has simulations 1..5, but got --sim {sim}") from e


def make_seeker(sc: Scenario, reference: bool = True, guard: bool = False) -> WobRpmSeeker:
    """The scenario's seeker (Table 3 tuning plus its constraint): the reference variant, or the thesis-text one.

    ``guard`` adds the formation-change guard (not in the articles; Sim 5 shows what it changes).
    """
    overrides: dict[str, object] = {}
    if guard:
        overrides["formation_guard"] = GuardConfig()
    if sc.rop_limit_m_h is not None:
        overrides["rop_limit_m_h"] = sc.rop_limit_m_h
    elif reference:
        overrides["rop_limit_m_h"] = Scenario.ROP_LIMIT_OFF_M_H
    if sc.torque_limit_nm is not None:
        overrides["torque_limit_nm"] = sc.torque_limit_nm
    if reference:
        return reference_article3_seeker(sc.wob0_kg, sc.rpm0, **overrides)
    return WobRpmSeeker.article3(sc.wob0_kg, sc.rpm0, **overrides)


def run(sim: int, duration_s: int | None = None, reference: bool = True, guard: bool = False) -> Article3Run:
    """Run Simulation ``sim`` for its published duration (or ``duration_s`` steps of 1 s).

    ``reference=False`` drives the product default (the thesis text's variant: reactive integral
    reset after recovery, RPM adaptation not frozen by the reactive loop, predictive gate only
    against increases) through the same procedure, to show where the two differ.
    """
    sc = scenario(sim)
    n_steps = sc.duration_s if duration_s is None else duration_s
    if n_steps < 1:
        raise ConfigError(f"Article 3 duration must be >= 1 s, but got {n_steps}")
    rig = ExtendedRig(ExtendedRigConfig(formation=FORMATION_A, switches=sc.switches, torque_step=sc.torque_step))
    seeker = make_seeker(sc, reference, guard)
    wob_sp, rpm_sp = sc.wob0_kg, sc.rpm0
    wob_0, rpm_0 = sc.wob0_kg, sc.rpm0
    out = Article3Run(sc, Trace(COLUMNS), reference, guard)
    for i in range(1, n_steps + 1):
        s = rig.step(wob_sp, rpm_sp, dt_s=1.0)
        sample = Sample(wob=s.wob_kg, rpm=s.rpm, torque=s.torque_nm, rop=s.rop_m_h)
        if i <= Scenario.OBSERVE_STEPS:
            seeker.observe(sample, 1.0)
        else:
            sp = seeker.step(sample, 1.0)
            wob_sp, rpm_sp, wob_0, rpm_0 = sp.wob, sp.rpm, sp.wob0, sp.rpm0
        st = seeker.state
        row = (i - 1, s.wob_kg, wob_0, wob_sp, s.rpm, rpm_0, rpm_sp, s.rop_m_h, s.torque_nm, s.mse_mpa)
        out.trace.append(row + (st.g_wob, st.g_rpm))
        out.formation.append(s.formation.name)
        out.depth_m.append(s.depth_m)
        out.predictive.append(st.predictive_active)
        out.reactive.append(st.reactive_active)
    return out


# --- published figures -------------------------------------------------------------------------


def _first_time(run_: Article3Run, flags: list[bool]) -> float:
    t = run_.trace.column("time")
    return next((float(t[k]) for k, f in enumerate(flags) if f), float("nan"))


def _switch_times(run_: Article3Run) -> list[float]:
    t = run_.trace.column("time")
    return [float(t[k]) for k in range(1, len(t)) if run_.formation[k] != run_.formation[k - 1]]


def figures(run_: Article3Run) -> list[Figure]:
    """The numbers the thesis reports for this simulation (text of §4) beside this run's."""
    tr, sim = run_.trace, run_.scenario.sim
    end = float(tr.column("time")[-1]) + 1.0
    f: list[Figure] = []
    if sim in (1, 3):
        f += [
            Figure("initial ROP (mean 60-180 s)", "about 11.5", mean_between(tr, "ROP", 60, 180), "m/h"),
            Figure("initial MSE (mean 60-180 s)", "about 184", mean_between(tr, "MSE", 60, 180), "MPa"),
        ]
    if sim == 1:
        f += [
            Figure("WOB_0 at end", "about 13,000", value_at(tr, "WOB_0", end), "kg"),
            Figure("RPM_0 at end", "about 90", value_at(tr, "RPM_0", end), "rpm"),
            Figure("mean ROP 2700 s - end", "31.5", mean_between(tr, "ROP", 2700, end), "m/h"),
        ]
    elif sim == 2:
        f += [
            Figure("initial MSE (mean 60-180 s)", "about 300", mean_between(tr, "MSE", 60, 180), "MPa"),
            Figure("mean MSE 1740-1860 s", "about 181", mean_between(tr, "MSE", 1740, 1860), "MPa"),
            Figure("WOB_0 rate 181-1500 s", "-2.5 (max rate)", _rate(tr, "WOB_0", 181, 1500), "kg/s"),
            Figure("RPM_0 rate 181-1500 s", "-0.02 (max rate)", _rate(tr, "RPM_0", 181, 1500), "rpm/s"),
            Figure("WOB_0 at end", "-> 12,900-13,000", value_at(tr, "WOB_0", end), "kg"),
            Figure("RPM_0 at end", "-> 89.5-90", value_at(tr, "RPM_0", end), "rpm"),
        ]
    elif sim == 3:
        f += [
            Figure("WOB_0 at 1300-1500 s", "10,900", mean_between(tr, "WOB_0", 1300, 1500), "kg"),
            Figure("RPM_0 at 1300-1500 s", "71", mean_between(tr, "RPM_0", 1300, 1500), "rpm"),
            Figure("mean ROP 1500 s - end", "at or below 20", mean_between(tr, "ROP", 1500, end), "m/h"),
        ]
    elif sim == 4:
        f += [
            Figure("first predictive stop of WOB_0", "around 1200", _first_time(run_, run_.predictive), "s"),
            Figure("RPM_0 at 1999 s", "about 111", value_at(tr, "RPM_0", 1999), "rpm"),
            Figure("mean MSE 1880-1999 s", "about 180", mean_between(tr, "MSE", 1880, 1999), "MPa"),
            Figure("mean MSE 2100-2220 s", "about 200", mean_between(tr, "MSE", 2100, 2220), "MPa"),
            Figure(
                "WOB_0 drop after torque step",
                "about 900",
                # From the last row before the step (time 1999 is i = 2000, already after the first reactive cut).
                value_at(tr, "WOB_0", 1998) - mean_between(tr, "WOB_0", 2400, 2600),
                "kg",
            ),
            Figure("RPM_0 at end", "120", value_at(tr, "RPM_0", end), "rpm"),
            Figure("mean ROP last 500 s", "about 29", mean_between(tr, "ROP", end - 500, end), "m/h"),
        ]
    elif sim == 5:
        sw = _switch_times(run_) + [float("nan")] * 2
        f += [
            Figure("entry into formation B", "about 580", sw[0], "s"),
            Figure("mean ROP just after entry (60 s)", "36", mean_between(tr, "ROP", sw[0], sw[0] + 60), "m/h"),
            Figure("WOB_0 rise after entry (50 s)", "about 125", _rise(tr, "WOB_0", sw[0], 60), "kg"),
            Figure("WOB_0 before return to A", "12,000", value_at(tr, "WOB_0", sw[1] - 1), "kg"),
            Figure("RPM_0 before return to A", "109", value_at(tr, "RPM_0", sw[1] - 1), "rpm"),
            Figure("mean MSE 1800 s - return", "149", mean_between(tr, "MSE", 1800, sw[1]), "MPa"),
            Figure("mean ROP 1800 s - return", "43", mean_between(tr, "ROP", 1800, sw[1]), "m/h"),
            Figure("return into formation A", "about 2200", sw[1], "s"),
            Figure("WOB_0 at end", "13,000", value_at(tr, "WOB_0", end), "kg"),
            Figure("RPM_0 at end", "90", value_at(tr, "RPM_0", end), "rpm"),
        ]
    return f


def _rate(tr: Trace, name: str, t0: float, t1: float) -> float:
    return (value_at(tr, name, t1) - value_at(tr, name, t0)) / (t1 - t0)


def _rise(tr: Trace, name: str, t0: float, span: float) -> float:
    t = tr.column("time")
    v = tr.column(name)
    sel = (t >= t0) & (t <= t0 + span)
    return float(v[sel].max() - value_at(tr, name, t0)) if sel.any() else float("nan")


def report(run_: Article3Run) -> str:
    """Thesis-vs-run text for the CLI."""
    variant = ("reference procedure" if run_.reference else "thesis-text variant") + (
        " + formation guard" if run_.guard else "")
    return format_figures(f"Article 3, Simulation {run_.scenario.sim} ({len(run_.trace)} s, {variant})", figures(run_))


TRACKS = (
    Track("WOB [kg]", ("WOB", "WOB_0", "WOB_SP"), styles=("-", "-", ":"), ylim_from_s=60),
    Track("RPM [rpm]", ("RPM", "RPM_0", "RPM_SP"), styles=("-", "-", ":"), ylim_from_s=60),
    Track("ROP [m/h]", ("ROP",), ylim_from_s=60),
    Track("T [N·m]", ("T",), ylim_from_s=60),
    Track("MSE [MPa]", ("MSE",), ylim_from_s=60),
    Track("dMSE/dWOB", ("dMSEdWOB",), hlines=(0.001,)),
    Track("dMSE/dRPM", ("dMSEdRPM", "dMSEdRPM_avg"), hlines=(0.05,)),
)
#: Moving-average window of the dMSE/dRPM track (Fig. 11 shows one), s.
GRADIENT_AVG_S = 120


def write(run_: Article3Run, out_dir: Path, plot: bool = True) -> list[Path]:
    """Write ``sim{N}.csv`` (and ``sim{N}.png``) into ``out_dir``; returns the paths written."""
    n = run_.scenario.sim
    name = (f"sim{n}" if run_.reference else f"sim{n}_text") + ("_guard" if run_.guard else "")
    paths = [run_.trace.write_csv(out_dir / f"{name}.csv")]
    if plot:
        g = run_.trace.column("dMSEdRPM")
        kernel = np.ones(GRADIENT_AVG_S) / GRADIENT_AVG_S
        avg = np.convolve(g, kernel)[: len(g)]  # trailing average, like a live moving average
        rows = [row + (float(a),) for row, a in zip(run_.trace.rows, avg, strict=True)]
        shown = Trace(COLUMNS + ("dMSEdRPM_avg",), rows)
        title = f"Article 3 Simulation {n}" + ("" if run_.reference else " (thesis-text variant)")
        paths.append(plot_tracks(shown, TRACKS, out_dir / f"{name}.png", title))
    return paths
