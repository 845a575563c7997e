"""Classical filter-based ES baseline (thesis Section 3.1) on static maps with fixed time steps."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from controller.classical import ClassicalEs, ClassicalEsConfig
from gateway.contract.errors import ConfigError


def _run(es: ClassicalEs, j_of_u: Callable[[float], float], steps: int, dt: float) -> float:
    u = es.config.u0
    for _ in range(steps):
        u = es.step(j_of_u(u), dt)
    return u


def test_classical_es_climbs_to_the_maximum_of_a_concave_map() -> None:
    es = ClassicalEs(ClassicalEsConfig(u0=5.0, amplitude=0.5, period_s=20.0, gain=0.002))
    _run(es, lambda u: -((u - 10.0) ** 2), 20000, 0.1)
    assert es.u_bar == pytest.approx(10.0, abs=0.3)


def test_classical_es_descends_when_minimising() -> None:
    es = ClassicalEs(ClassicalEsConfig(u0=14.0, amplitude=0.5, period_s=20.0, gain=0.002, maximise=False))
    _run(es, lambda u: (u - 10.0) ** 2, 20000, 0.1)
    assert es.u_bar == pytest.approx(10.0, abs=0.3)


def test_gradient_estimate_sign_and_scale_on_a_linear_map() -> None:
    """On J = 3u the demodulated, low-passed signal times 2/A approaches the slope 3 (Eq. 3.5)."""
    es = ClassicalEs(ClassicalEsConfig(u0=0.0, amplitude=1.0, period_s=10.0, gain=0.0, lpf_tau_s=50.0))
    _run(es, lambda u: 3.0 * u, 5000, 0.05)
    assert es.gradient == pytest.approx(3.0, rel=0.15)


def test_classical_es_rejects_bad_config_and_dt() -> None:
    with pytest.raises(ConfigError):
        ClassicalEsConfig(u0=0.0, amplitude=0.0, period_s=10.0, gain=1.0)
    es = ClassicalEs(ClassicalEsConfig(u0=0.0, amplitude=1.0, period_s=10.0, gain=1.0))
    with pytest.raises(ConfigError, match="dt"):
        es.step(1.0, -1.0)
