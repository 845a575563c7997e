"""The sequence both seekers share (controller.seeker_base): presets, and building blocks from the injected parts."""

from __future__ import annotations

from dataclasses import replace

import pytest

from controller.constraints import PredictiveGate, ReactivePI, ReactiveReset
from controller.es import WobRpmSeeker, WobSeeker
from controller.lsq import SlidingMoments
from controller.seeker_parts import PRODUCT_PARTS
from gateway.contract.errors import ConfigError


@pytest.mark.parametrize(
    ("preset", "name"),
    [
        (WobSeeker.article1, "WobSeeker"),
        (WobSeeker.article2_lab, "WobSeeker"),
        (WobSeeker.article2_openlab, "WobSeeker"),
        (WobRpmSeeker.article3, "WobRpmSeeker"),
    ],
)
def test_an_unknown_preset_option_is_a_config_error_naming_the_seeker(preset, name: str) -> None:
    with pytest.raises(ConfigError, match=f"unknown {name} option"):
        preset(no_such_option=1.0)


@pytest.mark.parametrize(
    ("make", "columns", "amplitude_kg"),
    [
        (lambda parts: WobSeeker(WobSeeker.article2_openlab(7000.0, torque_limit_nm=6000.0).config, parts), 3, 500.0),
        (lambda parts: WobRpmSeeker.article3(torque_limit_nm=6000.0, parts=parts), 4, 200.0),
    ],
)
def test_both_seekers_take_window_gate_and_reactive_pi_from_parts(make, columns: int, amplitude_kg: float) -> None:
    built: dict[str, list[tuple[object, ...]]] = {"window": [], "gate": [], "reactive": []}

    def window(n: int, samples: int) -> SlidingMoments:
        built["window"].append((n, samples))
        return SlidingMoments(n, samples)

    def gate(limit: float, amp: float, sf: float, only_increases: bool) -> PredictiveGate:
        built["gate"].append((limit, amp, sf, only_increases))
        return PredictiveGate(limit, amp, sf, only_increases)

    def reactive(limit: float, kp: float, ki: float, reset: ReactiveReset) -> ReactivePI:
        built["reactive"].append((limit, kp, ki, reset))
        return ReactivePI(limit, kp, ki, reset)

    seeker = make(replace(PRODUCT_PARTS, window=window, gate=gate, reactive=reactive))
    c = seeker.config
    assert built["window"] == [(columns, c.window_samples)]
    assert built["gate"] == [(6000.0, amplitude_kg, c.safety_factor, not c.gate_both_directions)]
    assert built["reactive"] == [(6000.0, c.kp_kg_per_nm, c.ki_kg_per_nm_s, c.reactive_reset)]
    seeker.reset()  # a reset starts a new window and a new reactive PI from the same parts
    assert len(built["window"]) == 2 and len(built["reactive"]) == 2 and len(built["gate"]) == 1
