"""Seekers driven through the public API (controller.es) against small test plants: semantics, safety, convergence.

The lab plant here is the test's own: models.md Section 2 concrete A (0.2 cm/min/kg phase I, 0.5
cm/min/kg phase II through 7 cm/min at 28 kg) with the Article 2 Eq. (17) founder layer; the
optimum of J = ROP - 0.1*WOB is then at 28 + 2.32/0.5 = 32.6 kg. Noise comes from seeded
generators; time advances in fixed steps.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.es import AprioriLimits, ReactiveReset, Sample, WobRpmSeeker, WobSeeker
from controller.reproduce.reference_seeker import reference_article3_seeker
from gateway.contract.errors import ConfigError, PayloadError

sys.path.insert(0, str(Path(__file__).parent))
import reference_article3 as ref  # noqa: E402

LAB_OPTIMUM_KG = 28.0 + (0.8 / 0.525) ** 2 / 0.5


def lab_rop_cm_min(wob_kg: float) -> float:
    rop = 0.2 * wob_kg if wob_kg < 70.0 / 3.0 else 7.0 + 0.5 * (wob_kg - 28.0)
    if rop > 7.0:
        rop -= 0.35 * (rop - 7.0) ** 1.5
    return max(rop, 0.0)


def run_lab(
    seeker: WobSeeker,
    seconds: float,
    *,
    dt: float = 0.02,
    seed: int = 1,
    ramp_s: float = 5.0,
    torque_jump: tuple[float, float] | None = None,
) -> list[float]:
    """50 Hz lab loop: first-order WOB actuator (0.3 s), noisy WOB/torque/ROP; returns the true torque trace.

    ``torque_jump=(t_s, nm_per_kg)`` changes the torque-per-kg from 7.2/50 at ``t_s`` (a harder,
    stickier layer).
    """
    rng = np.random.default_rng(seed)
    wob = sp = seeker.wob0
    torques = []
    for k in range(int(round(seconds / dt))):
        wob += (sp - wob) * dt / 0.3
        per_kg = torque_jump[1] if torque_jump is not None and k * dt >= torque_jump[0] else 7.2 / 50.0
        torque = per_kg * wob
        torques.append(torque)
        sample = Sample(
            wob=wob + rng.normal(0.0, 0.5),
            rpm=200.0,
            torque=torque + rng.normal(0.0, 0.2),
            rop=lab_rop_cm_min(wob) * 0.6 + rng.normal(0.0, 0.05),
        )
        if k * dt < ramp_s:
            seeker.observe(sample, dt)
        else:
            sp = seeker.step(sample, dt).wob
    return torques


def run_extended(seeker: WobRpmSeeker, n: int, *, torque_step_nm: float = 0.0, step_i: int = 2000) -> list[float]:
    """Article 3 plant (the oracle's transcription) with the documented observe/step mapping."""
    wob = rpm = 0.0
    wob_sp, rpm_sp = seeker.wob0, seeker.rpm0
    torques = []
    for i in range(1, n + 1):
        wob += (wob_sp - wob) / 4
        rpm += (rpm_sp - rpm) / 3
        rop, torque = ref.plant(wob, rpm, ref.ROCK_A)
        if i >= step_i:
            torque += torque_step_nm
        torques.append(torque)
        sample = Sample(wob=wob, rpm=rpm, torque=torque, rop=rop)
        if i <= 60:
            seeker.observe(sample, 1.0)
        else:
            sp = seeker.step(sample, 1.0)
            wob_sp, rpm_sp = sp.wob, sp.rpm
    return torques


# --- semantics -------------------------------------------------------------------------------


def test_observe_does_not_excite_or_adapt_and_step_excites_at_once() -> None:
    seeker = WobSeeker.article2_lab(wob0=15.0)
    sample = Sample(wob=15.0, rpm=200.0, torque=2.0, rop=1.8)
    for _ in range(100):
        seeker.observe(sample, 0.02)
    assert seeker.wob0 == 15.0 and seeker.state.steps == 0
    sp = seeker.step(sample, 0.02)
    assert (sp.wob, sp.wob0, sp.rpm, sp.rpm0) == (17.5, 15.0, 200.0, 200.0)
    assert seeker.state.excitation_wob == 2.5


def test_adaptation_starts_only_after_a_full_window_of_steps() -> None:
    seeker = WobRpmSeeker.article3(wob0=8000.0, rpm0=60.0)
    rng = np.random.default_rng(0)
    wob, rpm = 8000.0, 60.0
    for n in range(1, 200):
        sample = Sample(wob=wob, rpm=rpm, torque=8000.0 + rng.normal(), rop=12.0 + 1e-3 * (wob - 8000.0))
        sp = seeker.step(sample, 1.0)
        wob, rpm = sp.wob, sp.rpm
        assert seeker.state.adapting is (n > 120)
        if n <= 120:
            assert (sp.wob0, sp.rpm0) == (8000.0, 60.0)
    assert sp.wob0 != 8000.0


def test_square_waves_in_phase_with_half_rpm_period() -> None:
    seeker = WobRpmSeeker.article3()
    sample = Sample(wob=8000.0, rpm=60.0, torque=5000.0, rop=10.0)
    d = [(seeker.step(sample, 1.0), seeker.state) for _ in range(120)]
    wob_signs = [np.sign(s.excitation_wob) for _, s in d]
    rpm_signs = [np.sign(s.excitation_rpm) for _, s in d]
    assert wob_signs == [1.0] * 59 + [-1.0] * 60 + [1.0]
    assert rpm_signs == [1.0] * 29 + [-1.0] * 30 + [1.0] * 30 + [-1.0] * 30 + [1.0]
    assert {sp.wob - sp.wob0 for sp, _ in d} == {200.0, -200.0}


def test_sample_rejects_non_finite_values() -> None:
    with pytest.raises(PayloadError, match='"rop"'):
        Sample(wob=1.0, rpm=2.0, torque=3.0, rop=math.nan)
    with pytest.raises(PayloadError, match='"wob"'):
        Sample(wob=math.inf, rpm=2.0, torque=3.0, rop=1.0)


def test_bad_dt_and_unknown_option_raise_config_errors() -> None:
    seeker = WobSeeker.article2_lab()
    with pytest.raises(ConfigError, match="dt"):
        seeker.step(Sample(wob=15.0, rpm=200.0, torque=2.0, rop=1.8), 0.0)
    with pytest.raises(ConfigError, match="unknown"):
        WobRpmSeeker.article3(wob0=1.0, rpm0=1.0, no_such_option=3)
    with pytest.raises(ConfigError, match="period"):
        WobSeeker.article2_lab(period_s=0.05)


def test_zero_rop_sample_is_dropped_without_moving_the_base() -> None:
    seeker = WobRpmSeeker.article3()
    sp = seeker.step(Sample(wob=8000.0, rpm=60.0, torque=5000.0, rop=0.0), 1.0)
    assert seeker.state.rejected_samples == 1
    assert sp.wob0 == 8000.0 and math.isinf(seeker.state.objective)


def test_apriori_limits_bound_setpoints_and_base() -> None:
    seeker = WobSeeker.article2_lab(wob0=15.0, limits=AprioriLimits(wob_min_kg=0.0, wob_max_kg=22.0))
    run_lab(seeker, 400.0)
    assert seeker.wob0 <= 22.0 - 2.5
    assert seeker.state.apriori_active


# --- convergence -----------------------------------------------------------------------------


def test_lab_seeker_climbs_from_15_kg_to_the_optimum() -> None:
    seeker = WobSeeker.article2_lab(wob0=15.0)
    run_lab(seeker, 600.0)
    assert seeker.wob0 == pytest.approx(LAB_OPTIMUM_KG, abs=1.0)


def test_lab_seeker_backs_off_from_the_founder_region() -> None:
    seeker = WobSeeker.article2_lab(wob0=38.0)
    run_lab(seeker, 400.0, seed=2)
    assert seeker.wob0 == pytest.approx(LAB_OPTIMUM_KG, abs=1.0)
    assert seeker.state.g_wob == pytest.approx(0.0, abs=0.05)


def test_lab_seeker_copes_with_a_coarser_dt() -> None:
    seeker = WobSeeker.article2_lab(wob0=15.0, dt_s=0.1)
    assert seeker.window_samples == 400
    run_lab(seeker, 600.0, dt=0.1)
    assert seeker.wob0 == pytest.approx(LAB_OPTIMUM_KG, abs=1.0)


def test_lab_torque_limit_stops_adaptation_below_the_limit() -> None:
    seeker = WobSeeker.article2_lab(wob0=15.0, torque_limit_nm=4.5)
    torques = run_lab(seeker, 600.0)
    assert seeker.state.predictive_active
    assert 21.0 < seeker.wob0 < 28.0  # stopped short of the unconstrained 32.6 kg
    assert np.mean(torques[-5000:]) < 4.5


def test_lab_reactive_constraint_cuts_wob_after_a_torque_jump_and_resets() -> None:
    seeker = WobSeeker.article2_lab(wob0=20.0, torque_limit_nm=4.5)
    before: list[float] = []
    run_lab(seeker, 200.0)
    before.append(seeker.wob0)
    torques = run_lab(seeker, 200.0, ramp_s=0.0, torque_jump=(0.0, 0.25))
    # 0.25 N*m/kg: the limit is met at 18 kg, so the reactive loop must have pulled WOB_0 below it
    assert seeker.wob0 < min(before[0], 18.0)
    assert seeker.state.psi_nm == 0.0 and not seeker.state.reactive_active
    assert np.mean(torques[-2000:]) < 4.5 * 1.05


def test_article1_preset_reaches_the_optimum_on_a_concave_plant() -> None:
    """Article 1: 2000 kg (23 m/h) to the optimum 4700 kg (43 m/h) where dROP/dWOB = mu = 0.005."""
    b = 13.0 / 14.8e6
    a = 0.005 + 9400.0 * b
    seeker = WobSeeker.article1(wob0=2000.0)
    wob = sp = 2000.0
    for k in range(9000):
        wob += (sp - wob) / 10.0
        sample = Sample(wob=wob, rpm=150.0, torque=1.0 * wob, rop=a * wob - b * wob * wob)
        if k < 180:
            seeker.observe(sample, 1.0)
        else:
            sp = seeker.step(sample, 1.0).wob
    assert seeker.wob0 == pytest.approx(4700.0, abs=150.0)


def test_openlab_preset_reaches_the_optimum_at_0_1_s() -> None:
    """Article 2 OpenLab tuning (dt = 0.1 s, 1800-sample window); founder at 12 t: 30 m/h at 7 t, 64.5 m/h at 12 t."""

    def rop_m_h(w: float) -> float:
        return 30.0 + 34.5 / 5000.0 * (w - 7000.0) if w < 12000.0 else 64.5 + 0.001 * (w - 12000.0)

    seeker = WobSeeker.article2_openlab(wob0=7000.0)
    assert seeker.window_samples == 1800
    wob = sp = 7000.0
    for k in range(30000):
        wob += (sp - wob) * 0.1 / 5.0
        sample = Sample(wob=wob, rpm=100.0, torque=0.5 * wob, rop=rop_m_h(wob))
        if k < 600:
            seeker.observe(sample, 0.1)
        else:
            sp = seeker.step(sample, 0.1).wob
    # Article 2 Sim 1 ends at ~11,800 kg; on this noise-free kink it settles within A/2 of 12 t
    assert seeker.wob0 == pytest.approx(12000.0, abs=250.0)


def test_wob_rpm_product_default_converges_like_article3_sim1() -> None:
    seeker = WobRpmSeeker.article3(wob0=8000.0, rpm0=60.0)
    run_extended(seeker, 4000)
    assert seeker.wob0 == pytest.approx(13000.0, abs=300.0)
    assert seeker.rpm0 == pytest.approx(90.0, abs=2.0)


def test_wob_rpm_leaves_the_dysfunction_region_sim2() -> None:
    seeker = WobRpmSeeker.article3(wob0=13000.0, rpm0=160.0)
    run_extended(seeker, 6000)
    assert seeker.rpm0 == pytest.approx(90.0, abs=3.0)


def test_product_reactive_integral_resets_after_recovery_reference_does_not() -> None:
    product = WobRpmSeeker.article3(wob0=8000.0, rpm0=100.0, torque_limit_nm=10000.0)
    reference = reference_article3_seeker(8000.0, 100.0, torque_limit_nm=10000.0)
    torques = run_extended(product, 3500, torque_step_nm=1000.0)
    run_extended(reference, 3500, torque_step_nm=1000.0)
    assert product.config.reactive_reset is ReactiveReset.AFTER_RECOVERY
    assert not product.state.reactive_active and product.state.psi_nm == 0.0
    assert reference.state.psi_nm > 0.0
    assert np.mean(torques[-500:]) < 10000.0


def test_rop_limit_keeps_rop_near_threshold() -> None:
    seeker = WobRpmSeeker.article3(wob0=8000.0, rpm0=60.0, rop_limit_m_h=20.0)
    wob = rpm = 0.0
    wob_sp, rpm_sp = 8000.0, 60.0
    rops = []
    for i in range(1, 3001):
        wob += (wob_sp - wob) / 4
        rpm += (rpm_sp - rpm) / 3
        rop, torque = ref.plant(wob, rpm, ref.ROCK_A)
        rops.append(rop)
        sample = Sample(wob=wob, rpm=rpm, torque=torque, rop=rop)
        if i <= 60:
            seeker.observe(sample, 1.0)
        else:
            sp = seeker.step(sample, 1.0)
            wob_sp, rpm_sp = sp.wob, sp.rpm
    assert np.mean(rops[-500:]) == pytest.approx(20.0, abs=2.0)
    assert seeker.wob0 < 12000.0


def test_wob_rpm_tracks_formation_changes_sim5() -> None:
    """Sim 5: A, then B from 5 m, A again from 23 m; the optimum moves 12,900/89.5 -> 12,000/109 -> back."""
    seeker = WobRpmSeeker.article3(wob0=13000.0, rpm0=90.0)
    wob = rpm = depth_m = 0.0
    wob_sp, rpm_sp = 13000.0, 90.0
    rock = ref.ROCK_A
    at_b_end = None
    for i in range(1, 5001):
        if rock is ref.ROCK_A and at_b_end is None and depth_m > 5.0:
            rock = ref.ROCK_B
        elif rock is ref.ROCK_B and depth_m > 23.0:
            rock = ref.ROCK_A
            at_b_end = (seeker.wob0, seeker.rpm0)
        wob += (wob_sp - wob) / 4
        rpm += (rpm_sp - rpm) / 3
        rop, torque = ref.plant(wob, rpm, rock)
        depth_m += rop / 3600.0
        sample = Sample(wob=wob, rpm=rpm, torque=torque, rop=rop)
        if i <= 60:
            seeker.observe(sample, 1.0)
        else:
            sp = seeker.step(sample, 1.0)
            wob_sp, rpm_sp = sp.wob, sp.rpm
    assert at_b_end is not None
    assert at_b_end[0] == pytest.approx(12000.0, abs=300.0)
    assert at_b_end[1] == pytest.approx(109.0, abs=3.0)
    assert seeker.wob0 == pytest.approx(13000.0, abs=300.0)
    assert seeker.rpm0 == pytest.approx(90.0, abs=2.0)


@pytest.mark.parametrize(("avg_s", "reacts"), [(0.0, True), (5.0, False)])
def test_wob_rpm_reactive_torque_filter_ignores_a_single_spike(avg_s: float, reacts: bool) -> None:
    seeker = WobRpmSeeker.article3(wob0=8000.0, rpm0=60.0, torque_limit_nm=10000.0, reactive_avg_s=avg_s)
    calm = Sample(wob=8000.0, rpm=60.0, torque=9000.0, rop=12.0)
    for _ in range(10):
        seeker.step(calm, 1.0)
    sp = seeker.step(Sample(wob=8000.0, rpm=60.0, torque=12000.0, rop=12.0), 1.0)
    assert seeker.state.reactive_active is reacts
    assert (sp.wob0 < 8000.0) is reacts


def test_state_flags_report_rop_limit_and_predictive_gate() -> None:
    seeker = WobRpmSeeker.article3(wob0=8000.0, rpm0=60.0, rop_limit_m_h=20.0, torque_limit_nm=5000.0)
    seeker.step(Sample(wob=8000.0, rpm=60.0, torque=4000.0, rop=25.0), 1.0)
    st = seeker.state
    assert st.rop_limit_active and not st.reactive_active and st.steps == 1
    # objective carries the Eq. 13 penalty: 25 m/h is 25 % over the limit
    mse = WobRpmSeeker.article3(wob0=8000.0, rpm0=60.0).objective(Sample(wob=8000.0, rpm=60.0, torque=4000.0, rop=25.0))
    assert st.objective == pytest.approx(mse * 1.025)
    # T_avg = 4800 N*m and dT/dWOB = 0.55: projected 4800 + 200*0.55*2 = 5020 >= 5000 stops WOB increases,
    # while the raw torque (max 4910 N*m) never trips the reactive loop
    rng = np.random.default_rng(4)
    for n in range(200):
        wob = 8000.0 + 200.0 * (1 if n % 120 < 60 else -1)
        rpm = 60.0 + 2.0 * (1 if n % 60 < 30 else -1)
        torque = 0.55 * wob + 400.0 + rng.normal()
        seeker.step(Sample(wob=wob, rpm=rpm, torque=torque, rop=0.0025 * wob), 1.0)
    st = seeker.state
    assert st.adapting and st.g_wob < 0.0  # MSE falls with WOB: the seeker wants more WOB
    assert st.g_torque == pytest.approx(0.55, rel=0.05)
    assert st.predictive_active and not st.reactive_active
    assert st.adapt_wob == 0.0 and st.adapt_rpm != 0.0
