"""Formation-change guard (controller.formation_guard): the residual test and what the seekers do with it."""

from __future__ import annotations

import numpy as np
import pytest

from controller.es import Sample, WobSeeker
from controller.formation_guard import FormationGuard, GuardConfig
from controller.reproduce import article3
from gateway.contract.errors import ConfigError


def test_noise_never_triggers_and_a_step_triggers_after_the_consecutive_count() -> None:
    rng = np.random.default_rng(4)
    guard = FormationGuard(GuardConfig(k_sigma=8.0, rel_floor=0.0, consecutive=3), window_samples=50)
    assert not any(guard.update(float(r), 10.0) for r in rng.normal(0.0, 1.0, 5000))
    assert guard.detections == 0
    # The response steps by 20 sigma: suspect at once, detected at the third residual.
    assert not guard.update(20.0, 10.0) and guard.suspect
    assert not guard.update(21.0, 10.0) and guard.suspect
    assert guard.update(22.0, 10.0) and guard.detections == 1 and not guard.suspect


def test_alternating_outliers_are_not_a_formation_change() -> None:
    guard = FormationGuard(GuardConfig(consecutive=3, rel_floor=0.0), window_samples=20)
    for _ in range(40):
        guard.update(0.1, 1.0)
    assert not any(guard.update(s * 50.0, 1.0) for s in (1, -1, 1, -1, 1, -1))


def test_bad_guard_config_is_a_config_error() -> None:
    with pytest.raises(ConfigError):
        GuardConfig(consecutive=0)


def _lab_run(guard: GuardConfig | None, steps: int = 1600, change_at: int = 800) -> tuple[WobSeeker, list[float]]:
    """A static noisy plant J = ROP - 0.1*WOB whose ROP curve softens (lower ROP, optimum further up) mid-run."""
    rng = np.random.default_rng(7)
    seeker = WobSeeker.article2_lab(20.0, dt_s=0.5, gain=0.3, formation_guard=guard)
    wob, bases = 20.0, []
    for k in range(steps):
        if k < change_at:
            rop_cm_min = 0.3 * wob  # dJ/dWOB = +0.2
        else:
            rop_cm_min = 0.3 * wob - 4.0  # harder rock: 4 cm/min less, same slope
        sp = seeker.step(Sample(wob=wob, rpm=200.0, torque=1.0, rop=(rop_cm_min + rng.normal(0, 0.05)) * 0.6), 0.5)
        wob = sp.wob
        bases.append(sp.wob0)
    return seeker, bases


def test_wob_seeker_guard_drops_the_mixed_window_and_never_steps_the_wrong_way() -> None:
    plain, plain_bases = _lab_run(None)
    guarded, bases = _lab_run(GuardConfig())
    change = 800
    # Without the guard the window straddling the step yields a negative gradient: WOB0 goes down.
    assert min(plain_bases[change:change + 80]) < plain_bases[change - 1] - 0.5
    assert guarded.formation_changes == 1
    assert min(bases[change:change + 80]) >= bases[change - 1] - 1e-9
    assert bases[-1] > bases[change - 1]  # and it climbs again on the new rock


def test_sim5_with_the_guard_takes_no_wrong_way_step_into_formation_b() -> None:
    plain = article3.run(5, duration_s=900)
    guarded = article3.run(5, duration_s=900, guard=True)
    entry = article3._switch_times(plain)[0]
    assert entry == article3._switch_times(guarded)[0]
    assert article3._rise(plain.trace, "WOB_0", entry, 60) > 100.0  # the article's wrong-way step
    t, w = guarded.trace.column("time"), guarded.trace.column("WOB_0")
    after = w[(t >= entry) & (t <= entry + 300)]
    assert after.max() <= w[t == entry][0] + 1e-6
    # Before the change the guard changes nothing: the runs are identical.
    before = t < entry
    assert np.array_equal(plain.trace.column("WOB_0")[before], w[before])


def test_formation_guard_option_reaches_the_seeker_and_the_bench(tmp_path: object) -> None:
    import argparse
    from pathlib import Path

    from controller.run_cli import add_run_parser, config_from_args
    from controller.runconfig import build_program, config_from_dict
    from simrig.bench import BenchOptions, add_bench_parser, commands

    assert build_program(config_from_dict({"seeker": {"formation_guard": True}})).seeker.config.formation_guard
    assert build_program(config_from_dict({})).seeker.config.formation_guard is None
    parser = argparse.ArgumentParser()
    add_run_parser(parser.add_subparsers())
    assert config_from_args(parser.parse_args(["run", "--formation-guard"])).seeker.formation_guard
    bench = argparse.ArgumentParser()
    add_bench_parser(bench.add_subparsers())
    assert bench.parse_args(["bench", "--formation-guard"]).formation_guard
    ctl = commands(BenchOptions(formation_guard=True), Path(str(tmp_path)), can_port=1)["controller"]
    assert "--formation-guard" in ctl
