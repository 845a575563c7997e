"""The reference procedure's seeker (controller.reproduce.reference_seeker) reproduces models.md Section 1 to ~1e-9.

It is the product's WobRpmSeeker with the reference's parts; the oracle is tests/reference_article3.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from controller.es import Sample
from controller.reproduce.reference_seeker import reference_article3_seeker

sys.path.insert(0, str(Path(__file__).parent))
import reference_article3 as ref  # noqa: E402


def drive(wob_sp0: float, rpm_sp0: float, n: int, **kw: float) -> dict[str, np.ndarray]:
    """The documented harness mapping: observe() for i = 1..60, step() from i = 61, setpoint applied at i+1."""
    overrides: dict[str, float] = {}
    if "rop_lim" in kw:
        overrides["rop_limit_m_h"] = kw["rop_lim"]
    if "t_lim" in kw:
        overrides["torque_limit_nm"] = kw["t_lim"]
    seeker = reference_article3_seeker(wob_sp0, rpm_sp0, **overrides)
    wob = rpm = 0.0
    wob_sp, rpm_sp = wob_sp0, rpm_sp0
    out: dict[str, list[float]] = {k: [] for k in ("wob", "wob_sp", "rpm_sp", "wob0", "rpm0", "g_wob", "g_rpm")}
    for i in range(1, n + 1):
        wob += (wob_sp - wob) / 4
        rpm += (rpm_sp - rpm) / 3
        rop, torque = ref.plant(wob, rpm, ref.ROCK_A)
        if "step_i" in kw and i >= kw["step_i"]:
            torque += kw["step_nm"]
        sample = Sample(wob=wob, rpm=rpm, torque=torque, rop=rop)
        if i <= 60:
            seeker.observe(sample, 1.0)
        else:
            sp = seeker.step(sample, 1.0)
            wob_sp, rpm_sp = sp.wob, sp.rpm
            assert (sp.wob0, sp.rpm0) == (seeker.wob0, seeker.rpm0)
        st = seeker.state
        for k, v in (("wob", wob), ("wob_sp", wob_sp), ("rpm_sp", rpm_sp), ("wob0", seeker.wob0),
                     ("rpm0", seeker.rpm0), ("g_wob", st.g_wob), ("g_rpm", st.g_rpm)):  # fmt: skip
            out[k].append(v)
    return {k: np.asarray(v) for k, v in out.items()}


def _assert_match(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    for key in ("wob", "wob_sp", "rpm_sp", "wob0", "rpm0"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=0.0, err_msg=key)
    for key in ("g_wob", "g_rpm"):
        scale = np.max(np.abs(want[key]))
        np.testing.assert_allclose(got[key], want[key], rtol=0.0, atol=1e-7 * scale, err_msg=key)


def test_sim1_matches_reference_and_converges_near_13000_kg_90_rpm() -> None:
    want = ref.run(8000.0, 60.0, 4000)
    got = drive(8000.0, 60.0, 4000)
    _assert_match(got, want)
    assert got["wob0"][-1] == pytest.approx(13000.0, abs=300.0)  # Article 3: ~13,000 kg, 90 rpm
    assert got["rpm0"][-1] == pytest.approx(90.0, abs=2.0)
    # no adaptation before i = 181, excitation from i = 61
    assert np.all(got["wob0"][:180] == 8000.0)
    assert got["wob_sp"][59] == 8000.0 and got["wob_sp"][60] == 8200.0


def test_sim4_torque_step_matches_reference() -> None:
    kw = {"t_lim": 10000.0, "step_i": 2000, "step_nm": 1000.0}
    want = ref.run(8000.0, 100.0, 3500, **kw)
    got = drive(8000.0, 100.0, 3500, **kw)
    _assert_match(got, want)
    # the torque step makes the reactive loop cut the WOB base
    assert got["wob0"][2100] < got["wob0"][1998]


def test_sim3_rop_limit_matches_reference() -> None:
    want = ref.run(8000.0, 60.0, 3000, rop_lim=20.0)
    got = drive(8000.0, 60.0, 3000, rop_lim=20.0)
    _assert_match(got, want)
