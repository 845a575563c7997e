"""2-D warm start (controller.warmstart2d via WarmStart), Kesten gains (controller.es_gain), settled LS samples.

Static, noise-free plants on fixed steps: the WOB+RPM seeker's MSE is made an exact bowl by
choosing the torque of each sample, so every guarantee is checked without a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from controller.es import Sample, WobRpmSeeker, WobSeeker
from controller.es_gain import KestenConfig, KestenGains
from controller.formation_guard import GuardConfig
from controller.warmstart import StepTestConfig, WarmStart
from controller.warmstart2d import Box, TrustRegionTest
from gateway.contract.errors import ConfigError

W_OPT, R_OPT = 11000.0, 85.0


def bowl(wob: float, rpm: float, shift: float = 0.0) -> float:
    """A tilted bowl (cross term: the best WOB depends on RPM), minimum 150 MPa at (11000, 85)."""
    dw, dr = (wob - W_OPT) / 1000.0, (rpm - R_OPT) / 10.0
    return 150.0 + shift + 1.0 * dw * dw + 1.0 * dr * dr + 0.8 * dw * dr


def sample_for(seeker: WobRpmSeeker, wob: float, rpm: float, mse: float, rop: float = 20.0) -> Sample:
    """The sample whose MSE (seeker's own formula) is ``mse``: solve for the torque."""
    area = seeker._area_mm2
    torque = (mse - wob * 9.81 / area) * rop * area / (rpm * 2.0 * math.pi / 60.0 * 3600.0)
    return Sample(wob=wob, rpm=rpm, torque=torque, rop=rop)


def small_test(**kw: object) -> StepTestConfig:
    base = dict(step_kg=1000.0, rpm_step=8.0, hold_s=3.0, settle_s=1.0, design="trust_region", max_points=30)
    base.update(kw)
    return StepTestConfig(**base)  # type: ignore[arg-type]


def run(warm: WarmStart, seeker: WobRpmSeeker, steps: int, shift_at: int | None = None) -> list[tuple[float, float]]:
    wob, rpm = warm.wob0, seeker.rpm0
    out = []
    for k in range(steps):
        shift = 20.0 if shift_at is not None and k >= shift_at else 0.0
        sp = warm.step(sample_for(seeker, wob, rpm, bowl(wob, rpm, shift)), 1.0)
        wob, rpm = sp.wob, sp.rpm
        out.append((wob, rpm))
    return out


def test_trust_region_finds_a_tilted_bowl_minimum_far_off_both_axes() -> None:
    seeker = WobRpmSeeker.article3(8000.0, 60.0)
    warm = WarmStart(seeker, small_test())
    run(warm, seeker, 200)
    assert not warm.testing
    assert warm.fitted_wob_kg == pytest.approx(W_OPT, abs=150.0)
    assert warm.fitted_rpm == pytest.approx(R_OPT, abs=1.5)
    # ES took over exactly at the fit, with its windows reset.
    assert seeker.state.steps > 0
    assert len(warm._tr.points) <= 30  # type: ignore[union-attr]


def test_trust_region_holds_points_without_dither_and_reports_not_adapting() -> None:
    seeker = WobRpmSeeker.article3(8000.0, 60.0)
    warm = WarmStart(seeker, small_test())
    wob, rpm = warm.wob0, 60.0
    seen = set()
    while warm.testing:
        sp = warm.step(sample_for(seeker, wob, rpm, bowl(wob, rpm)), 1.0)
        assert sp.wob == sp.wob0 and sp.rpm == sp.rpm0  # a held point, no square wave
        assert not warm.state.adapting
        seen.add((sp.wob, sp.rpm))
        wob, rpm = sp.wob, sp.rpm
    assert {(9000.0, 60.0), (8000.0, 68.0), (7000.0, 60.0), (8000.0, 52.0)} <= seen  # the axis design


def test_trust_region_never_holds_a_point_projected_over_the_torque_fraction() -> None:
    box = Box(0.0, 20000.0, 40.0, 160.0)
    limit = 10050.0  # cap 9045 kg: no design point sits exactly on it
    tr = TrustRegionTest(step_kg=1000.0, step_rpm=8.0, hold_s=3.0, settle_s=1.0, max_points=30,
                         torque_fraction=0.9, torque_limit_nm=limit, maximise=False, centre=(6000.0, 80.0), box=box)
    held = []
    target = tr.target
    while not tr.done:
        w, r = target
        held.append(w)
        # J keeps falling with WOB (the optimum lies past the torque limit); torque = WOB (N.m/kg 1.0)
        nxt = tr.step(200.0 - 0.001 * w + 0.01 * (r - 80.0) ** 2, torque_nm=1.0 * w, dt=1.0)
        target = nxt if nxt is not None else target
    assert max(held) < 0.9 * limit
    assert tr.result is not None and tr.result[0] < 0.9 * limit


def test_a_measured_torque_at_the_limit_drops_the_point_and_keeps_the_test_below_it() -> None:
    box = Box(0.0, 20000.0, 40.0, 160.0)
    tr = TrustRegionTest(step_kg=1000.0, step_rpm=8.0, hold_s=3.0, settle_s=1.0, max_points=30,
                         torque_fraction=1.0, torque_limit_nm=5000.0, maximise=False, centre=(6000.0, 80.0), box=box)
    target = tr.target
    run_over = longest_over = 0
    while not tr.done:
        w, r = target
        torque = 1000.0 if w < 7500.0 else 6000.0  # a torque jump the linear projection cannot see
        run_over = run_over + 1 if torque >= 5000.0 else 0
        longest_over = max(longest_over, run_over)
        nxt = tr.step(200.0 - 0.001 * w + 0.01 * (r - 80.0) ** 2, torque_nm=torque, dt=1.0)
        target = nxt if nxt is not None else target
    assert longest_over == 1  # a violating point is left at its first sample, never held
    assert all(p.wob_kg < 7500.0 for p in tr.points)
    assert tr.result is not None and tr.result[0] < 7500.0
    assert tr.stop_reason.startswith("torque limit")


def test_a_formation_change_under_es_reruns_the_2d_test_around_the_current_base() -> None:
    seeker = WobRpmSeeker.article3(8000.0, 60.0, formation_guard=GuardConfig())
    warm = WarmStart(seeker, small_test(reexcite=True))
    trace = run(warm, seeker, 200)
    assert not warm.testing
    wob, rpm = trace[-1]
    base = None
    for k in range(700):
        shift = 20.0 if k >= 500 else 0.0
        if k == 500:
            base = (seeker.wob0, seeker.rpm0)
        sp = warm.step(sample_for(seeker, wob, rpm, bowl(wob, rpm, shift)), 1.0)
        wob, rpm = sp.wob, sp.rpm
        if warm.testing:
            break
    assert warm.reexcitations == 1 and warm.testing
    assert base is not None and warm._tr is not None  # noqa: SLF001
    assert warm._tr.centre[0] == pytest.approx(base[0], abs=50.0)
    assert warm._tr.centre[1] == pytest.approx(base[1], abs=1.0)


def test_without_reexcite_a_formation_change_leaves_es_running() -> None:
    seeker = WobRpmSeeker.article3(8000.0, 60.0, formation_guard=GuardConfig())
    warm = WarmStart(seeker, small_test(reexcite=False))
    run(warm, seeker, 200)
    wob, rpm = seeker.wob0, seeker.rpm0
    for k in range(700):
        sp = warm.step(sample_for(seeker, wob, rpm, bowl(wob, rpm, 20.0 if k >= 500 else 0.0)), 1.0)
        wob, rpm = sp.wob, sp.rpm
    assert seeker.formation_changes == 1 and warm.reexcitations == 0 and not warm.testing


def test_trust_region_config_errors() -> None:
    with pytest.raises(ConfigError):
        StepTestConfig(design="grid")
    with pytest.raises(ConfigError):
        StepTestConfig(design="trust_region", rpm_step=0.0)
    with pytest.raises(ConfigError):
        WarmStart(WobSeeker.article2_lab(15.0), StepTestConfig(design="trust_region", rpm_step=5.0))


@dataclass(frozen=True)
class _Cfg:
    gain_wob_kg_s: float = 2.0
    gain_rpm_s: float = 0.02


class _FakeSeeker:
    def __init__(self) -> None:
        self.config = _Cfg()
        self.wob0 = 10000.0
        self.rpm0 = 80.0


def test_kesten_gain_falls_on_reversals_and_recovers_while_the_base_travels() -> None:
    s = _FakeSeeker()
    k = KestenGains(s, window_steps=10, config=KestenConfig(shrink=0.5, min_scale=0.25, initial_scale=1.0))
    for w in range(8):  # the base reverses every window (at the optimum)
        for _ in range(10):
            s.wob0 += 5.0 if w % 2 == 0 else -5.0
            k.update(s)
    assert k.scale["wob"] == 0.25 and s.config.gain_wob_kg_s == pytest.approx(0.5)
    assert k.scale["rpm"] == 1.0  # RPM never moved: no reversal, its gain is left alone
    for _ in range(60):  # now it travels one way: gain comes back, never above the configured one
        s.wob0 += 5.0
        k.update(s)
    assert k.scale["wob"] == 1.0 and s.config.gain_wob_kg_s == pytest.approx(2.0)


def test_settled_samples_remove_a_switch_transient_from_the_gradient() -> None:
    """A decaying pulse after each dither switch, signed like the switch (string compression seen
    in a block-position ROP), biases dJ/dWOB; skipping the first ``lsq_settle_s`` removes it."""

    def g_at_flat_optimum(settle_s: float) -> float:
        seeker = WobSeeker.article1(4700.0, gain=0.0, lsq_settle_s=settle_s)  # gain 0: the base stays
        wob, last_sp, since, sign = 4700.0, 4700.0, 1e9, 0.0
        for _ in range(1200):
            pulse = sign * 2.0 * math.exp(-since / 10.0)
            rop = 20.0 + pulse + 0.005 * wob  # J = ROP - 0.005 WOB is flat in WOB
            sp = seeker.step(Sample(wob=wob, rpm=150.0, torque=5000.0, rop=rop), 1.0)
            if sp.wob != last_sp:
                sign, since = (1.0 if sp.wob > last_sp else -1.0), 0.0
            since += 1.0
            wob = last_sp = sp.wob
        return seeker.state.g_wob

    assert g_at_flat_optimum(0.0) > 5e-4  # biased upward: the base would creep up
    assert abs(g_at_flat_optimum(60.0)) < 1e-4


def test_the_result_is_the_best_measured_point_never_an_extrapolated_model_minimum() -> None:
    box = Box(0.0, 20000.0, 40.0, 160.0)
    tr = TrustRegionTest(step_kg=1000.0, step_rpm=8.0, hold_s=3.0, settle_s=1.0, max_points=9,
                         torque_fraction=1.0, torque_limit_nm=math.inf, maximise=False, centre=(8000.0, 60.0), box=box)
    target = tr.target
    while not tr.done:
        w, r = target
        # A bowl plus a narrow pit the quadratic cannot see between the points.
        j = bowl(w, r) + (50.0 if abs(w - W_OPT) < 300.0 and abs(r - R_OPT) < 3.0 else 0.0)
        nxt = tr.step(j, torque_nm=0.0, dt=1.0)
        target = nxt if nxt is not None else target
    held = {(p.wob_kg, p.rpm): p.objective for p in tr.points}
    assert tr.result in held
    assert held[tr.result] == min(held.values())  # type: ignore[index]
