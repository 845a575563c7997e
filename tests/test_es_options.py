"""Seeker options beyond the defaults: n-period window, sgn(sin) square wave, two-way gate, Article 1 lambda offset."""

from __future__ import annotations

import pytest

from controller.es import ReactiveReset, Sample, WobRpmSeeker, WobSeeker
from gateway.contract.errors import ConfigError


def _seeker(**overrides: object) -> WobSeeker:
    base: dict[str, object] = dict(dt_s=1.0, period_s=20.0, gain=1.0)
    base.update(overrides)
    return WobSeeker.article2_lab(20.0, **base)


def _step(seeker: WobSeeker, wob: float, torque: float = 1.0, rop_cm_min: float | None = None) -> float:
    rop = (0.3 * wob if rop_cm_min is None else rop_cm_min) * 0.6
    return seeker.step(Sample(wob=wob, rpm=200.0, torque=torque, rop=rop), 1.0).wob


def test_n_period_window_waits_n_periods_before_adapting() -> None:
    for n in (1, 3):
        s = _seeker(window_periods=n)
        assert s.window_samples == 20 * n
        wob, first = 20.0, None
        for k in range(1, 80):
            wob = _step(s, wob)
            if s.state.adapting and first is None:
                first = k
        assert first == 20 * n + 1
    assert WobRpmSeeker.article3(window_periods=2).window_samples == 240
    with pytest.raises(ConfigError):
        _seeker(window_periods=0)
    with pytest.raises(ConfigError):
        WobRpmSeeker.article3(window_periods=1.5)


def test_sgn_sin_square_wave_has_zeros_at_the_switching_instants() -> None:
    thesis, article1 = _seeker(square_wave="sgn_sin"), _seeker()
    d_thesis, d_a1 = [], []
    for _ in range(40):
        _step(thesis, 20.0)
        _step(article1, 20.0)
        d_thesis.append(thesis.state.excitation_wob)
        d_a1.append(article1.state.excitation_wob)
    zeros = [k + 1 for k, d in enumerate(d_thesis) if d == 0.0]
    assert zeros == [10, 20, 30, 40]  # t = P/2, P, 3P/2, 2P with P = 20 s, dt = 1 s
    assert 0.0 not in d_a1
    assert all(a == b for k, (a, b) in enumerate(zip(d_thesis, d_a1, strict=True)) if k + 1 not in zeros)
    with pytest.raises(ConfigError):
        _seeker(square_wave="triangle")


def _near_limit_decrease(**overrides: object) -> WobSeeker:
    """A plant whose J falls with WOB (the seeker wants to back off) at a torque close to the limit."""
    s = _seeker(torque_limit_nm=5.0, safety_factor=3.0, kp_kg_per_nm=0.0, ki_kg_per_nm_s=0.0, **overrides)
    wob = 20.0
    for _ in range(40):
        wob = _step(s, wob, torque=4.0 + 0.3 * (wob - 20.0), rop_cm_min=10.0 - 0.2 * wob)
    return s


def test_gate_both_directions_also_stops_a_decrease() -> None:
    one_way = _near_limit_decrease()
    assert one_way.state.adapt_wob < 0.0 and not one_way.state.predictive_active
    two_way = _near_limit_decrease(gate_both_directions=True)
    assert two_way.state.adapt_wob == 0.0 and two_way.state.predictive_active


def test_article1_presets_use_the_two_way_gate_and_the_lambda_offset() -> None:
    c = WobSeeker.article1().config
    assert c.gate_both_directions and c.reactive_offset and c.reactive_reset is ReactiveReset.NEVER
    assert WobRpmSeeker.article3().config.gate_both_directions
    assert not WobSeeker.article2_lab().config.gate_both_directions  # Article 2 Eq. 11: increases only


def test_reactive_offset_holds_the_integral_on_the_setpoint_not_on_wob0() -> None:
    def violate(offset: bool) -> tuple[WobSeeker, list[float]]:
        s = _seeker(torque_limit_nm=5.0, kp_kg_per_nm=0.5, ki_kg_per_nm_s=0.25, reactive_avg_s=0.0,
                    reactive_reset=ReactiveReset.NEVER, reactive_offset=offset, gain=0.0, amplitude_kg=0.0)
        sps = [_step(s, 20.0, torque=t) for t in [1.0] * 3 + [7.0] * 2 + [1.0] * 3]
        return s, sps

    decrement, sp_dec = violate(False)
    offset, sp_off = violate(True)
    # Decrement form: each violating step takes lambda off WOB0 for good (0.5*2 + 0.25*2 = 1.5, then 0.5*2 + 0.25*4).
    assert decrement.wob0 == pytest.approx(20.0 - 1.5 - 2.0)
    # Offset form (Article 1): WOB0 is untouched; after recovery the setpoint keeps Ki*Psi*dt = 0.25*4 = 1 kg off.
    assert offset.wob0 == pytest.approx(20.0)
    assert sp_off[3] == pytest.approx(20.0 - 1.5) and sp_off[4] == pytest.approx(20.0 - 2.0)
    assert sp_off[-1] == pytest.approx(20.0 - 1.0)
    assert sp_dec[-1] == pytest.approx(20.0 - 3.5)
