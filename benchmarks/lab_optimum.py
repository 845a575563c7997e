"""Benchmark: each plant's objective optimum by brute force vs where the seeker settles.

* lab rig (Article 2, concrete A, founder layer on, 200 rpm): argmax of J = ROP_sim - 0.1*WOB on a
  0.01 kg grid vs the mean WOB_0 over the last 60 s of Experiment 1 (50 Hz, Kalman ROP), per seed;
* extended model (Article 3, formation A): argmin of MSE on a 10 kg x 0.1 rpm grid vs the end of
  Simulation 1 (the reference procedure, deterministic);
* full-scale rig (Article 1): argmax of J = ROP - 0.005*WOB vs the end of Simulation 1 / 3.

    .venv/bin/python benchmarks/lab_optimum.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controller.reproduce import article1, article2, article3
from controller.reproduce.lab_blocks import lab_j_optimum_kg
from controller.reproduce.trace import mean_between, value_at
from simrig.extended import FORMATION_A, bit_response
from simrig.fullscale import ARTICLE1_LAW


def lab(seeds: int) -> None:
    t0 = time.perf_counter()
    optimum = lab_j_optimum_kg()
    brute_s = time.perf_counter() - t0
    print(f"lab rig, concrete A: brute-force J-optimum {optimum:.2f} kg ({brute_s * 1e3:.0f} ms); thesis text 28 kg")
    settled = []
    for seed in range(1, seeds + 1):
        t0 = time.perf_counter()
        r = article2.run(1, seed=seed)
        end = float(r.trace.column("time")[-1])
        w = mean_between(r.trace, "WOB_0", end - 60, end + 1)
        settled.append(w)
        print(f"  Experiment 1 seed {seed}: WOB_0 settles at {w:.2f} kg (error {w - optimum:+.2f} kg)"
              f"  [{time.perf_counter() - t0:.1f} s wall for {end:.0f} s of 50 Hz rig time]")  # fmt: skip
    print(f"  mean over seeds {np.mean(settled):.2f} kg, error {np.mean(settled) - optimum:+.2f} kg")


def extended() -> None:
    t0 = time.perf_counter()
    wobs = np.arange(11000.0, 15000.0, 10.0)
    rpms = np.arange(80.0, 100.0, 0.1)
    best = min((bit_response(FORMATION_A, w, r).mse_mpa, w, r) for w in wobs for r in rpms)
    brute_s = time.perf_counter() - t0
    run = article3.run(1)
    w_end, r_end = value_at(run.trace, "WOB_0", 4000), value_at(run.trace, "RPM_0", 4000)
    mse_end = bit_response(FORMATION_A, w_end, r_end).mse_mpa
    print(f"extended model, formation A: brute-force MSE minimum {best[0]:.2f} MPa at {best[1]:.0f} kg"
          f" / {best[2]:.1f} rpm ({brute_s:.1f} s); thesis 12,900 kg / 89.5 rpm")  # fmt: skip
    print(f"  Sim 1 settles at {w_end:.0f} kg / {r_end:.2f} rpm, MSE there {mse_end:.2f} MPa"
          f" (+{mse_end - best[0]:.2f} MPa; the k terms stop it slightly inside the dysfunction zone)")  # fmt: skip


def fullscale() -> None:
    optimum = ARTICLE1_LAW.j_optimum_kg(150.0, 0.005)
    print(f"full-scale rig (Article 1): brute-force J-optimum {optimum:.0f} kg; thesis 4700 kg")
    for n in (1, 3):
        r = article1.run(n, seed=1)
        end = float(r.trace.column("time")[-1])
        w = value_at(r.trace, "WOB_0", end)
        print(f"  Simulation {n}: WOB_0 at the end of the third stand {w:.0f} kg (error {w - optimum:+.0f} kg)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    lab(args.seeds)
    extended()
    fullscale()


if __name__ == "__main__":
    main()
