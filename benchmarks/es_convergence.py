"""Benchmark: time to reach 95 % of the optimal objective, proposed least-squares ES vs classical ES.

Both seekers drive the same full-scale plant (Article 1: 8 1/2 in, 150 rpm, ``simrig.fullscale``)
with the same seeded sensor noise, amplitude, period and adaptation gain; each sees
``J = ROP_kf - mu*WOB`` with the ROP from the same Kalman filter on the noisy block position.
"Reached" = the plant's true static ``J`` at the seeker's base WOB first gets within 5 % of the
way from the start to the optimum (and stays there for the rest of the run). The ratio is
classical / proposed (> 1: the proposed ES is faster).

    .venv/bin/python benchmarks/es_convergence.py [--seeds 3] [--max-s 30000]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from controller.classical import ClassicalEs, ClassicalEsConfig
from controller.es import Sample, WobSeeker
from controller.estimators import RopKalmanFilter
from simrig.fullscale import ARTICLE1_LAW, ARTICLE1_NOISE, FullScaleConfig, FullScaleRig, SensorNoise

MU = 0.005  # m/h per kg (Article 1 Table 1)
RPM = 150.0
WOB0 = 2000.0
AMPLITUDE = 200.0
PERIOD = 240.0
GAIN = 250.0  # kg^2 h/m/s (Article 1 Table 2)
HOLD_S = 180
PLANT_DT = 0.1


def true_j(wob_kg: float) -> float:
    return ARTICLE1_LAW.rop_m_h(wob_kg, RPM) - MU * wob_kg


def run(kind: str, seed: int, noisy: bool, max_s: int) -> tuple[float, float]:
    """Seconds (after the hold) until the base WOB's true J stays within 95 %; and the final base WOB."""
    rig = FullScaleRig(FullScaleConfig(law=ARTICLE1_LAW, noise=ARTICLE1_NOISE if noisy else SensorNoise()),
                       np.random.default_rng(seed))  # fmt: skip
    kf = RopKalmanFilter(3e-5, 1e-2)
    if kind == "proposed":
        seeker = WobSeeker.article1(WOB0, noisy=True, gain=GAIN)
    else:
        classical = ClassicalEs(ClassicalEsConfig(u0=WOB0, amplitude=AMPLITUDE, period_s=PERIOD, gain=GAIN))
    j0, j_opt = true_j(WOB0), true_j(ARTICLE1_LAW.j_optimum_kg(RPM, MU))
    target = j0 + 0.95 * (j_opt - j0)
    wob_sp, base = 0.0, WOB0
    reached = math.nan
    for t in range(max_s):
        wob_sp = min(WOB0, WOB0 * t / 60.0) if t < HOLD_S else wob_sp
        for _ in range(int(round(1.0 / PLANT_DT))):
            m = rig.step(wob_sp, min(RPM, RPM * t / 30.0), PLANT_DT)
            rop = kf.update(-m.block_pos_m, PLANT_DT)
        if not noisy:
            rop = m.rop_true_m_h
        if t < HOLD_S:
            continue
        if kind == "proposed":
            sp = seeker.step(Sample(wob=m.wob_kg, rpm=m.rpm, torque=m.torque_nm, rop=rop), 1.0)
            wob_sp, base = sp.wob, sp.wob0
        else:
            wob_sp = classical.step(rop - MU * m.wob_kg, 1.0)
            base = classical.u_bar
        ok = true_j(base) >= target
        if ok and math.isnan(reached):
            reached = float(t - HOLD_S)
        elif not ok:
            reached = math.nan  # must stay reached
    return reached, base


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--max-s", type=int, default=30000)
    args = ap.parse_args()
    print(f"plant: Article 1 full-scale, optimum {ARTICLE1_LAW.j_optimum_kg(RPM, MU):.0f} kg; start {WOB0:.0f} kg;"
          f" A={AMPLITUDE:.0f} kg, P={PERIOD:.0f} s, gamma={GAIN:.0f}")  # fmt: skip
    for noisy in (False, True):
        seeds = [0] if not noisy else list(range(1, args.seeds + 1))
        for seed in seeds:
            t0 = time.perf_counter()
            tp, wp = run("proposed", seed, noisy, args.max_s)
            tc, wc = run("classical", seed, noisy, args.max_s)
            wall = time.perf_counter() - t0
            ratio = tc / tp if tp > 0 and math.isfinite(tc) else math.inf
            label = f"noisy seed {seed}" if noisy else "noise-free"
            print(f"{label:>14}: proposed {tp:8.0f} s (base {wp:6.0f} kg)  classical {tc:8.0f} s (base {wc:6.0f} kg)"
                  f"  ratio classical/proposed {ratio:5.2f}  [{wall:.1f} s wall]")  # fmt: skip


if __name__ == "__main__":
    main()
