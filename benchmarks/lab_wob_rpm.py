"""Benchmark: the WOB+RPM seeker on the lab rig offline, its final MSE vs the plant's minimum.

The drilling program the bench runs (``controller.runconfig.build_program`` with ``[seeker] kind
= "wob_rpm"``, the bench's 15 kg / 200 rpm start and 0.5 m target depth) drives the in-process lab
rig (``simrig.offline``: concrete A, founder layer on, 50 Hz, the rig's autodriller) with no bus
and no clock: tag, ramp, excite, optimise, as on the bench. Per seed it prints the base WOB0/RPM0
at the end of OPTIMIZE, the model's MSE there (``simrig.optimum.lab_objective``) and its gap to
the plant's minimum under the 5.5 N.m torque limit (``simrig.optimum.lab_optimum``, the numbers
``simrig bench`` puts in ``summary.json``: ``objective_gap_percent``). ``--set NAME=V`` overrides a
seeker config field (repeatable), ``--warm-start`` wraps the seeker in its warm start.

    .venv/bin/python benchmarks/lab_wob_rpm.py [--seeds 3] [--warm-start] [--set amplitude_wob_kg=1.5]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from controller.estimators import MovingAverage
from controller.program_types import Phase
from controller.reproduce.article2 import _apply, _measurement
from controller.runconfig import LAB_WOB_RPM_TORQUE_LIMIT_NM, build_program, config_from_dict
from simrig.bitrock import CONCRETE_A
from simrig.formations import by_name
from simrig.offline import OfflineLabConfig, OfflineLabRig
from simrig.optimum import lab_objective, lab_optimum
from simrig.plant import LabRigConfig

PILOT_M, START_ABOVE_M = 0.05, 0.001


def run(seed: int, warm: bool, overrides: dict[str, float],
        max_s: float) -> tuple[float, float, float, float, float, float, float]:
    """(final WOB0, final RPM0, rig s of OPTIMIZE, rig s to the end, max 1 s torque, % of OPTIMIZE
    with the 1 s torque above the limit, lowest WOB0 of the last 100 s of OPTIMIZE) of one run."""
    cfg = config_from_dict({"seeker": {"kind": "wob_rpm", "preset": "article3_lab", "wob0_kg": 15.0, "rpm": 200.0,
                                       "warm_start": warm, "overrides": overrides},
                            "program": {"target_depth_m": 0.5}})  # fmt: skip
    rig_cfg = LabRigConfig(pilot_depth_m=PILOT_M, formation=by_name("A"))
    rig_cfg = replace(rig_cfg, initial_block_pos_m=rig_cfg.rock_top_m + PILOT_M - START_ABOVE_M)
    rig = OfflineLabRig(OfflineLabConfig(rig=rig_cfg), np.random.default_rng(seed))
    program = build_program(cfg)
    program.start()
    program.gateway_ready()
    t_prev = rig.t_s
    w0 = r0 = float("nan")
    t_opt = t_end = 0.0
    torque_1s = MovingAverage(int(round(1.0 / rig.config.dt_s)))
    t_max = over = 0.0
    recent: list[tuple[float, float]] = []
    for k in range(int(max_s / rig.config.dt_s)):
        s = rig.step()
        cmd = program.step(_measurement(s, k, rig.tare_kg), s.t_s - t_prev)
        t_prev = s.t_s
        if cmd.tare:
            rig.tare()
            program.on_tare_result(True, "tare")
        _apply(rig, cmd)
        tq = torque_1s.push(s.torque_nm)
        if program.phase is Phase.OPTIMIZE:
            st = program.status
            w0, r0 = st.wob0_kg, st.rpm0
            t_opt += rig.config.dt_s
            recent.append((s.t_s, w0))
            t_max = max(t_max, tq)
            over += rig.config.dt_s if tq > LAB_WOB_RPM_TORQUE_LIMIT_NM else 0.0
        t_end = s.t_s
        if program.phase in (Phase.DONE, Phase.HALTED):
            break
    low = min((w for t, w in recent if t >= t_end - 100.0), default=w0)
    return w0, r0, t_opt, t_end, t_max, 100.0 * over / max(t_opt, 1e-9), low


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--warm-start", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=V", help="seeker config override")
    ap.add_argument("--max-s", type=float, default=1200.0, help="rig-time bound, s (the bench's --duration)")
    args = ap.parse_args()
    overrides = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    best = lab_optimum(CONCRETE_A, True, "mse", 200.0, wob_max_kg=45.0, rpm_range=(60.0, 250.0),
                       torque_limit_nm=LAB_WOB_RPM_TORQUE_LIMIT_NM, rpm_step=2.0)
    print(f"lab rig, concrete A, founder on: MSE minimum {best.objective:.2f} MPa at {best.wob_kg:.2f} kg /"
          f" {best.rpm:.0f} rpm (torque limit {LAB_WOB_RPM_TORQUE_LIMIT_NM} N.m); 5 % = "
          f"{1.05 * best.objective:.2f} MPa; warm start {args.warm_start}; overrides {overrides or 'none'}")
    gaps = []
    for seed in range(1, args.seeds + 1):
        t0 = time.perf_counter()
        w, r, t_opt, t_end, t_max, over, low = run(seed, args.warm_start, overrides, args.max_s)
        mse = lab_objective(CONCRETE_A, True, "mse", w, r)
        gap = 100.0 * (mse - best.objective) / best.objective
        gaps.append(gap)
        print(f"  seed {seed}: end of OPTIMIZE WOB0 {w:.2f} kg, RPM0 {r:.1f}: MSE {mse:.2f} MPa, gap {gap:.2f} %"
              f"  (lowest WOB0 of the last 100 s {low:.2f} kg;"
              f" {t_opt:.0f} s in OPTIMIZE, {t_end:.0f} s rig; 1 s torque max {t_max:.2f} N.m, above the limit"
              f" {over:.1f} % of OPTIMIZE)  [{time.perf_counter() - t0:.1f} s wall]", flush=True)
    print(f"  gap mean {np.mean(gaps):.2f} %, worst {max(gaps):.2f} % (bench goal: within 5 %)")


if __name__ == "__main__":
    main()
