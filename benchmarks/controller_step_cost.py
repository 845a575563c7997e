"""Benchmark: microseconds per seeker ``step`` (O(1) sliding least squares) vs a naive full-window numpy solve per step.

Run: ``.venv/bin/python benchmarks/controller_step_cost.py [--steps N]``. Both sides see the same
synthetic samples; the baseline is measured in the same run: per step it pushes into numpy ring
buffers and solves the window with ``numpy.linalg.lstsq`` (what a straight transcription of
Eq. 6/9 does), which is the cost the seekers' running sums avoid.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controller.es import Sample, WobRpmSeeker, WobSeeker
from controller.lsq import SlidingMoments, naive_lstsq


def _samples(n: int, seed: int, wob: float, rpm: float, torque_per_kg: float, rop: float) -> list[Sample]:
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    sq = np.where((k % 120) < 60, 1.0, -1.0)
    w = wob * (1.0 + 0.02 * sq) + rng.normal(scale=0.01 * wob, size=n)
    r = rpm + 0.02 * rpm * np.where((k % 60) < 30, 1.0, -1.0)
    return [
        Sample(wob=float(w[i]), rpm=float(r[i]), torque=float(torque_per_kg * w[i]), rop=float(rop * w[i] / wob))
        for i in range(n)
    ]


def time_seeker(seeker: WobSeeker | WobRpmSeeker, samples: list[Sample], dt: float) -> float:
    """Mean microseconds per ``step`` (after one warm-up window so adaptation and fits are active)."""
    warm = seeker.window_samples + 1
    for s in samples[:warm]:
        seeker.step(s, dt)
    t0 = time.perf_counter()
    for s in samples[warm:]:
        seeker.step(s, dt)
    return (time.perf_counter() - t0) / (len(samples) - warm) * 1e6


def time_naive(window: int, samples: list[Sample], two_inputs: bool) -> float:
    """Mean microseconds per step of the naive solve: numpy ring buffer + ``lstsq`` over the whole window."""
    cols = 4
    buf = np.zeros((window, cols))
    head = 0
    t0 = time.perf_counter()
    for s in samples:
        buf[head] = (s.wob, s.rpm, s.torque, s.rop)
        head = (head + 1) % window
        x = buf[:, :2] if two_inputs else buf[:, 0]
        naive_lstsq(x, buf[:, 3])
        naive_lstsq(buf[:, 0], buf[:, 2])
    return (time.perf_counter() - t0) / len(samples) * 1e6


def time_moments(window: int, samples: list[Sample], two_inputs: bool) -> float:
    """Mean microseconds per step of the O(1) solver alone: ``SlidingMoments.push`` + the same two fits."""
    moments = SlidingMoments(4, window)
    x_cols = (0, 1) if two_inputs else (0,)
    t0 = time.perf_counter()
    for s in samples:
        moments.push((s.wob, s.rpm, s.torque, s.rop))
        moments.slopes(3, x_cols)
        moments.slopes(2, (0,))
    return (time.perf_counter() - t0) / len(samples) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="timed steps per case")
    args = parser.parse_args()
    lab = WobSeeker.article2_lab(wob0=25.0)
    lab_samples = _samples(lab.window_samples + 1 + args.steps, 1, 25.0, 200.0, 0.144, 3.0)
    a3 = WobRpmSeeker.article3(wob0=13000.0, rpm0=90.0)
    a3_samples = _samples(a3.window_samples + 1 + args.steps, 2, 13000.0, 90.0, 0.9, 30.0)
    rows = [
        ("WobSeeker.article2_lab", lab.window_samples, time_seeker(lab, lab_samples, 0.02),
         time_naive(lab.window_samples, lab_samples[: args.steps], two_inputs=False)),
        ("WobRpmSeeker.article3", a3.window_samples, time_seeker(a3, a3_samples, 1.0),
         time_naive(a3.window_samples, a3_samples[: args.steps], two_inputs=True)),
    ]  # fmt: skip
    print("whole seeker step (objective, fits, constraints, setpoint) vs the naive window solve alone:")
    print(f"{'seeker':<24} {'window':>6} {'step us':>9} {'naive us':>9} {'naive/step':>10}")
    for name, window, step_us, naive_us in rows:
        print(f"{name:<24} {window:>6} {step_us:>9.1f} {naive_us:>9.1f} {naive_us / step_us:>10.1f}")
    print("solver alone (SlidingMoments push + 2 fits) vs naive, same samples:")
    print(f"{'window':>6} {'O(1) us':>9} {'naive us':>9} {'naive/O(1)':>10}")
    for window, two in ((lab.window_samples, False), (a3.window_samples, True), (10000, True)):
        data = lab_samples if not two else a3_samples
        fast = time_moments(window, data[: args.steps], two)
        naive = time_naive(window, data[: args.steps], two)
        print(f"{window:>6} {fast:>9.1f} {naive:>9.1f} {naive / fast:>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
