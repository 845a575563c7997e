"""Article 2 Experiments 1-4 on the in-process lab rig (50 Hz), driven by ``WobSeeker.article2_lab``.

The autonomous sequence (Article 2 §5.2) is the controller's own :class:`controller.program.DrillingProgram`
fed with the gateway's ``meas`` maps built from the offline rig: tare off bottom, tag bottom (the
pilot hole's floor), ramp RPM to 200 on a light WOB, ramp the WOB setpoint to WOB0, drill a few
seconds at constant WOB, one excitation period without adaptation (EXCITE), then optimise until
the rig's target-depth flag (the bit leaves the block), pull off; or until the run's duration.

The seeker sees what the real rig's ES saw: the tared, low-passed load-cell WOB, the raw
(noisy) torque, the RPM reading and the ROP from the Kalman filter on the noisy guide-frame
position, which moves at the foundered rate (the founder layer, Eq. 17, acts in the plant).

CSV rows at ``ROW_HZ`` (10 Hz): ``time`` s from the start of tagging; ``WOB``/``WOB_0``/``WOB_SP``
kg (measured filtered WOB, base, setpoint); ``RPM``; ``ROP`` cm/min (the Kalman estimate the
seeker used); ``T`` N·m (raw reading); extras ``T_filt`` (1 s average, the reactive loop's
input), ``WOB_true``, ``ROP_true`` (bit ROP after the founder layer), ``J``, ``dJdWOB``,
``dTdWOB``, ``depth`` (hole depth, m), ``layer`` (0 = A, 1 = B) and ``phase`` (see :class:`Phase`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from controller.es import WobSeeker
from controller.estimators import MovingAverage
from controller.program import Commands, DrillingProgram, Phase, ProgramConfig
from controller.reproduce.lab_blocks import EXP4_CONCRETE_B, lab_j_optimum_kg, stack
from controller.reproduce.trace import Figure, Trace, Track, format_figures, mean_between, plot_tracks, value_at
from gateway.contract.errors import ConfigError
from gateway.contract.payloads import HoistMode, Measurement
from gateway.contract.units import CM_MIN_PER_M_H
from simrig.offline import LabSample, OfflineLabConfig, OfflineLabRig
from simrig.plant import LabRigConfig

COLUMNS = (
    "time", "WOB", "WOB_0", "WOB_SP", "RPM", "ROP", "T",
    "T_filt", "WOB_true", "ROP_true", "J", "dJdWOB", "dTdWOB", "depth", "layer", "phase",
)  # fmt: skip
#: CSV/plot rows per second (the rig runs at 50 Hz; every fifth cycle is recorded).
ROW_HZ = 10


#: CSV code of each program phase (column ``phase``).
PHASE_CODES = {phase: float(k) for k, phase in enumerate(Phase)}


@dataclass(frozen=True)
class ProgramSettings:
    """The autonomous sequence of Article 2 §5.2 as a :class:`controller.program.ProgramConfig`."""

    #: Pilot hole below the rock top, m (the thesis drilled 4-5 cm), and the bit's start above its floor, m.
    pilot_depth_m: float = 0.05
    start_above_m: float = 0.01
    #: WOB setpoint ramp to WOB0, kg/s, and constant-WOB drilling before the excitation, s
    #: (adaptation then starts ~60 s in, as in Experiments 2-3).
    wob_ramp_kg_s: float = 1.5
    settle_s: float = 5.0
    #: Kalman filter tuning: process (acceleration) and measurement (encoder) noise std devs.
    kf_sigma_p_m_s2: float = 2e-6
    kf_sigma_m_m: float = 5e-6

    def program_config(self) -> ProgramConfig:
        # The run ends at the rig's target-depth flag (the bit leaves the block), not at a depth.
        return ProgramConfig(
            wob_ramp_kg_s=self.wob_ramp_kg_s, settle_s=self.settle_s, target_depth_m=None,
            rop_process_noise_m_s2=self.kf_sigma_p_m_s2, rop_position_noise_m=self.kf_sigma_m_m,
        )  # fmt: skip


@dataclass(frozen=True)
class Experiment:
    """One of the four lab experiments."""

    number: int
    wob0_kg: float
    duration_s: float
    formation: str  # "A" or "AB"
    torque_limit_nm: float | None = None


EXPERIMENTS: dict[int, Experiment] = {
    1: Experiment(1, 15.0, 600.0, "A"),
    2: Experiment(2, 15.0, 650.0, "A", torque_limit_nm=4.5),
    3: Experiment(3, 35.0, 450.0, "A"),
    4: Experiment(4, 28.0, 800.0, "AB"),
}


@dataclass
class Article2Run:
    experiment: Experiment
    trace: Trace
    seed: int
    adapt_start_s: float = math.nan
    first_gate_s: float = math.nan
    reactive_activations: int = 0
    layer_shift_s: float = math.nan
    stalled: bool = False
    final_phase: Phase = Phase.WAIT_GATEWAY


def experiment(number: int) -> Experiment:
    try:
        return EXPERIMENTS[number]
    except KeyError as e:
        raise ConfigError(f"Article 2 has experiments 1..4, but got --experiment {number}") from e


def make_seeker(exp: Experiment, wob0_kg: float | None = None) -> WobSeeker:
    """``WobSeeker.article2_lab`` with Experiment 2's torque limit where it applies."""
    wob0 = exp.wob0_kg if wob0_kg is None else wob0_kg
    if exp.torque_limit_nm is None:
        return WobSeeker.article2_lab(wob0)
    return WobSeeker.article2_lab(wob0, torque_limit_nm=exp.torque_limit_nm)


#: Rig seconds allowed after the experiment's duration for pulling off and stopping rotation.
FINISH_GRACE_S = 60.0


def run(
    number: int, seed: int = 1, duration_s: float | None = None, settings: ProgramSettings | None = None
) -> Article2Run:
    """Run Experiment ``number`` (shortened to ``duration_s`` if given)."""
    exp = experiment(number)
    ps = settings or ProgramSettings()
    duration = exp.duration_s if duration_s is None else float(duration_s)
    rig_cfg = LabRigConfig(pilot_depth_m=ps.pilot_depth_m, formation=stack(exp.formation))
    rig_cfg = replace(rig_cfg, initial_block_pos_m=rig_cfg.rock_top_m + ps.pilot_depth_m - ps.start_above_m)
    cfg = OfflineLabConfig(rig=rig_cfg)
    rig = OfflineLabRig(cfg, np.random.default_rng(seed))
    program = DrillingProgram(ps.program_config(), lambda wob0, rpm0: make_seeker(exp, wob0), exp.wob0_kg, 200.0)
    t_filt = MovingAverage(max(1, int(round(program.seeker.config.reactive_avg_s / cfg.dt_s))))
    program.start()  # offline: the "operator" starts at once
    program.gateway_ready()
    out = Article2Run(exp, Trace(COLUMNS), seed)
    every = int(round(1.0 / (ROW_HZ * cfg.dt_s)))
    t0 = rig.t_s
    t_prev = t0
    last_layer = ""
    reactive_before = False
    drill_steps = int(round(duration / cfg.dt_s))
    # Past the experiment's duration the program is asked to finish (pull off, stop rotation),
    # as the rig does on a stop request; FINISH_GRACE_S bounds that wind-down.
    # A run shortened with ``duration_s`` is cut there (previews, tests).
    grace_steps = int(round(FINISH_GRACE_S / cfg.dt_s)) if duration_s is None else 0
    for k in range(drill_steps + grace_steps):
        if k == drill_steps and program.phase not in (Phase.PULL_OFF, Phase.STOP_ROTATION):
            program.request_stop()
        s = rig.step()
        meas = _measurement(s, k, rig.tare_kg)
        cmd = program.step(meas, s.t_s - t_prev)
        t_prev = s.t_s
        if cmd.tare:
            rig.tare()  # the gateway's tare queryable, answered at once
            program.on_tare_result(True, f"tare {rig.tare_kg:.2f} kg")
        _apply(rig, cmd)
        t = s.t_s - t0
        tf = t_filt.push(s.torque_nm)
        if s.layer and last_layer and s.layer != last_layer and math.isnan(out.layer_shift_s):
            out.layer_shift_s = t
        last_layer = s.layer or last_layer
        st = program.seeker.state
        seeking = program.phase in (Phase.EXCITE, Phase.OPTIMIZE)
        if seeking:
            if st.adapting and math.isnan(out.adapt_start_s):
                out.adapt_start_s = t
            if st.predictive_active and math.isnan(out.first_gate_s):
                out.first_gate_s = t
            if st.reactive_active and not reactive_before:
                out.reactive_activations += 1
            reactive_before = st.reactive_active
        if k % every == 0:
            status = program.status
            out.trace.append((
                t, s.wob_kg, status.wob0_kg, status.wob_sp_kg, s.rpm, status.rop_m_h * CM_MIN_PER_M_H, s.torque_nm,
                tf, s.wob_true_kg, s.rop_true_cm_min, st.objective if seeking else math.nan, st.g_wob, st.g_torque,
                s.hole_depth_m, {"A": 0.0, "B": 1.0}.get(s.layer, -1.0), PHASE_CODES[program.phase],
            ))  # fmt: skip
        if s.stall:
            out.stalled = True
        if program.phase in (Phase.DONE, Phase.HALTED):
            break
    out.final_phase = program.phase
    return out


def _measurement(s: LabSample, seq: int, tare_kg: float) -> Measurement:
    """The gateway's ``meas`` map for one rig cycle (what the live controller would receive)."""
    return Measurement(
        t=s.t_s, seq=seq, wob_kg=s.wob_raw_kg, hookload_kg=s.hookload_kg, block_pos_m=s.block_pos_m,
        hoist_vel_m_s=s.hoist_vel_m_s, rpm=s.rpm, torque_nm=s.torque_nm, flow_lpm=10.0, on_bottom=s.on_bottom,
        wob_filt_kg=s.wob_kg, tare_kg=tare_kg, upper_limit=s.upper_limit, lower_limit=s.lower_limit,
        target_depth=s.target_depth, stall=s.stall,
    )  # fmt: skip


def _apply(rig: OfflineLabRig, cmd: Commands) -> None:
    """What the gateway does with the program's commands (no safety layer offline)."""
    if not cmd.active or cmd.hoist_mode is HoistMode.HOLD:
        rig.hold()
    elif cmd.hoist_mode is HoistMode.VELOCITY:
        rig.command_velocity(cmd.velocity_m_s or 0.0)
    else:
        rig.command_wob(cmd.wob_kg or 0.0)
    rig.set_rpm(cmd.rpm if cmd.active else 0.0)


def drilling_end_s(tr: Trace) -> float:
    """Last row time in OPTIMIZE: the end of drilling (the "last N s" windows exclude the pull-off)."""
    if not len(tr):
        return 0.0
    times, phases = tr.column("time"), tr.column("phase")
    code = PHASE_CODES[Phase.OPTIMIZE]
    drilling = [float(t) for t, p in zip(times, phases, strict=True) if p == code]
    return drilling[-1] if drilling else float(times[-1])


def last_mean(tr: Trace, name: str, span_s: float) -> float:
    """Mean of ``name`` over the last ``span_s`` of drilling (OPTIMIZE), the pull-off excluded."""
    end = drilling_end_s(tr)
    return mean_between(tr, name, end - span_s, end + 1e-6)


def figures(r: Article2Run) -> list[Figure]:
    tr, n = r.trace, r.experiment.number
    end = drilling_end_s(tr)
    start = r.adapt_start_s - 40.0
    f = [Figure("adaptation starts", "about 65" if n == 2 else ("about 75" if n == 3 else "-"), r.adapt_start_s, "s")]
    if n in (1, 2):
        rop_first = mean_between(tr, "ROP", start, r.adapt_start_s)
        f.append(Figure("ROP during first excitation", "about 3", rop_first, "cm/min"))
    if n == 1:
        f += [
            Figure("WOB_0 at end", "28 (text)", value_at(tr, "WOB_0", end), "kg"),
            Figure("plant J-optimum (brute force)", "28; models.md 32-33", lab_j_optimum_kg(), "kg"),
            Figure("mean ROP last 100 s drilling", "about 7-8", last_mean(tr, "ROP", 100), "cm/min"),
        ]
    elif n == 2:
        f += [
            Figure("predictive gate stops WOB_0", "160", r.first_gate_s, "s"),
            Figure("WOB_0 when stopped", "24.2", value_at(tr, "WOB_0", r.first_gate_s), "kg"),
            Figure("WOB_0 at end", "22.9", value_at(tr, "WOB_0", end), "kg"),
            Figure("max 1 s torque after gate", "< 4.5 (spikes)", _max_after(tr, "T_filt", r.first_gate_s), "N·m"),
            Figure("reactive activations", "a few (350 s, 405 s)", float(r.reactive_activations)),
            Figure("mean ROP last 100 s drilling", "about 5", last_mean(tr, "ROP", 100), "cm/min"),
        ]
    elif n == 3:
        f += [
            Figure("WOB_0 at end", "30 (from 35)", value_at(tr, "WOB_0", end), "kg"),
            Figure("largest WOB_0 rise over 10 s", "0 (monotonic)", _largest_rise(tr, "WOB_0", 10.0), "kg"),
        ]
    elif n == 4:
        shift = r.layer_shift_s
        f += [
            Figure("shift to concrete B", "about 110", r.layer_shift_s, "s"),
            Figure("ROP before the shift", "about 7.5", mean_between(tr, "ROP", shift - 30, shift), "cm/min"),
            Figure("ROP after the shift", "about 2", mean_between(tr, "ROP", shift + 10, shift + 60), "cm/min"),
            Figure("WOB_0 at end", "about 42", value_at(tr, "WOB_0", end), "kg"),
            Figure("mean ROP last 60 s drilling", "about 4", last_mean(tr, "ROP", 60), "cm/min"),
            Figure("B J-optimum (brute force, 0-50 kg)", "> 42", lab_j_optimum_kg(EXP4_CONCRETE_B), "kg"),
        ]
    return f


def _max_after(tr: Trace, name: str, t0: float) -> float:
    t = tr.column("time")
    sel = t >= t0
    return float(tr.column(name)[sel].max()) if sel.any() else math.nan


def _largest_rise(tr: Trace, name: str, span_s: float) -> float:
    t, v = tr.column("time"), tr.column(name)
    sel = np.isin(tr.column("phase"), [PHASE_CODES[Phase.EXCITE], PHASE_CODES[Phase.OPTIMIZE]])
    t, v = t[sel], v[sel]
    if len(t) < 2:
        return math.nan
    step = max(1, int(round(span_s * ROW_HZ)))
    return float(max(0.0, (v[step:] - v[:-step]).max())) if len(v) > step else 0.0


def report(r: Article2Run) -> str:
    seconds = len(r.trace) / ROW_HZ
    title = f"Article 2, Experiment {r.experiment.number} (lab rig, 50 Hz, seed {r.seed}, {seconds:.0f} s)"
    text = format_figures(title, figures(r))
    return text + ("\n  the top drive STALLED: run stopped" if r.stalled else "")


TRACKS = (
    Track("WOB [kg]", ("WOB", "WOB_0", "WOB_SP"), styles=("-", "-", ":")),
    Track("ROP [cm/min]", ("ROP", "ROP_true")),
    Track("T [N·m]", ("T", "T_filt")),
    Track("J [cm/min]", ("J",)),
    Track("dJ/dWOB", ("dJdWOB",), hlines=(0.0,)),
    Track("dT/dWOB", ("dTdWOB",)),
)


def write(r: Article2Run, out_dir: Path, plot: bool = True) -> list[Path]:
    n = r.experiment.number
    paths = [r.trace.write_csv(out_dir / f"experiment{n}.csv")]
    if plot:
        tracks = list(TRACKS)
        if r.experiment.torque_limit_nm is not None:
            tracks[2] = Track("T [N·m]", ("T", "T_filt"), hlines=(r.experiment.torque_limit_nm,))
        paths.append(plot_tracks(r.trace, tracks, out_dir / f"experiment{n}.png", f"Article 2 Experiment {n}"))
    return paths
