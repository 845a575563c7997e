"""Building blocks of the seekers against hand-computed cases: square waves, saturation, smoothstep."""

from __future__ import annotations

import pytest

from controller.excitation import SineWave, SquareWave, reference_square, sgn_sin_square
from controller.saturation import sat, smoothstep


def test_reference_square_has_no_zeros_and_switches_at_half_period() -> None:
    values = [reference_square(i, 60, 120) for i in range(61, 301)]
    assert set(values) == {1, -1}
    # i = 61..119 -> +1 (59 samples), 120..179 -> -1, 180..239 -> +1
    assert values[:59] == [1] * 59
    assert values[59:119] == [-1] * 60
    assert values[119:179] == [1] * 60


def test_square_wave_matches_reference_square_at_integer_steps() -> None:
    wave = SquareWave(200.0, 120.0)
    for n in range(1, 1000):
        assert wave(float(n)) == 200.0 * reference_square(n + 60, 60, 120)


def test_square_wave_switches_on_the_nominal_sample_with_accumulated_float_time() -> None:
    """0.02 s has no exact binary form; 1000 accumulated steps must still switch at 20 s exactly."""
    wave = SquareWave(2.5, 40.0)
    t = 0.0
    signs = []
    for _ in range(4000):
        t += 0.02
        signs.append(wave.sign(t))
    # sample k (1-based) has t = 0.02 k: +1 for k < 1000, -1 for 1000 <= k < 2000, +1 from 2000
    assert signs[998] == 1 and signs[999] == -1
    assert signs[1998] == -1 and signs[1999] == 1
    assert signs.count(1) == signs.count(-1) == 2000


def test_sgn_sin_square_has_zeros_at_switching_instants() -> None:
    assert sgn_sin_square(0.0, 60.0) == 0.0
    assert sgn_sin_square(15.0, 60.0) == 1.0
    assert sgn_sin_square(45.0, 60.0) == -1.0


def test_sine_wave_unit_and_amplitude() -> None:
    wave = SineWave(3.0, 40.0)
    assert wave(10.0) == pytest.approx(3.0)
    assert wave.unit(30.0) == pytest.approx(-1.0)


@pytest.mark.parametrize(
    ("x", "width", "expected"),
    [(0.0, 0.002, 0.0), (0.001, 0.002, 0.5), (-0.001, 0.002, -0.5), (0.002, 0.002, 1.0), (-0.5, 0.002, -1.0),
     (-0.05, 0.1, -0.5), (1.0, 2.0, 0.5)],
)  # fmt: skip
def test_sat_hand_cases(x: float, width: float, expected: float) -> None:
    assert sat(x, width) == pytest.approx(expected)


def test_sat_figure_8_example() -> None:
    """Article 3 Fig. 8: sigma = 2, k = 1: a zero gradient gives -0.5, i.e. RPM increases by gamma/2."""
    assert sat(0.0 - 1.0, 2.0) == -0.5


def test_sat_rejects_non_positive_width() -> None:
    with pytest.raises(ValueError, match="width"):
        sat(1.0, 0.0)


@pytest.mark.parametrize(
    ("x", "expected"), [(-1.0, 0.0), (0.0, 0.0), (0.5, 0.5), (0.25, 0.15625), (1.0, 1.0), (3.0, 1.0)]
)
def test_smoothstep_hand_cases(x: float, expected: float) -> None:
    assert smoothstep(x) == pytest.approx(expected)
