"""Plot: a PNG of the stacked tracks, with full controller state and with meas only."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from gateway.contract.payloads import Measurement, pack
from gateway.telemetry.plot import DPI, FIGSIZE_IN, block_rop_m_h, load_series, plot_recording
from gateway.telemetry.recording import Record, RecordingHeader, RecordKind
from gateway.telemetry.writer import RecordingWriter

DT_S = 0.02


def write_run(path: Path, n: int, controller: bool, seed: int = 1) -> Path:
    """A synthetic drilling run: noisy WOB around a square-wave dither, steady ROP of 3.6 m/h."""
    rng = np.random.default_rng(seed)
    with RecordingWriter(path, RecordingHeader("sim0", 0.0)) as w:
        for i in range(n):
            t = i * DT_S
            wob0 = 20.0 + 0.1 * t
            wob = wob0 + (1.0 if (i // 100) % 2 else -1.0)
            m = Measurement(t=t, seq=i, wob_kg=wob + rng.normal(0, 2.0), wob_filt_kg=wob, hookload_kg=150 - wob,
                            block_pos_m=0.001 * t, hoist_vel_m_s=0.001, rpm=200.0, torque_nm=0.15 * wob,
                            flow_lpm=10.0, on_bottom=True)
            w.write(Record("rig/sim0/meas", RecordKind.PUT, t, m.to_payload()))
            if controller and i % 5 == 0:
                # The flat map controller.loop publishes (None where undefined).
                state = {"t": t, "seq": i // 5, "phase": "es", "reason": "", "wob0_kg": wob0, "rpm0": 200.0,
                         "wob_sp_kg": wob, "rpm_sp": 200.0, "rop_m_h": 3.6, "mse_mpa": 50.0 - t,
                         "objective": 3.6 - 0.1 * wob, "grad_wob": 0.05, "grad_rpm": None,
                         "grad_torque_wob": 0.15, "torque_avg_nm": 0.15 * wob0, "adapting": t > 1.0,
                         "predictive_active": t > 2.0, "reactive_active": False, "torque_limit_nm": 4.5}
                w.write(Record("rig/sim0/state/controller", RecordKind.PUT, t, pack(state)))
    return path


@pytest.mark.parametrize("controller", [True, False], ids=["with-controller", "meas-only"])
def test_plot_writes_a_png_of_the_expected_size(tmp_path: Path, controller: bool) -> None:
    src = write_run(tmp_path / "run.rbrec", 250, controller)
    png = tmp_path / "run.png"
    assert plot_recording(src, png) == 250
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = mpimg.imread(png)
    assert image.shape[:2] == (int(FIGSIZE_IN[1] * DPI), int(FIGSIZE_IN[0] * DPI))
    assert image[..., :3].std() > 0.05  # something was drawn


def test_with_controller_more_is_drawn_than_meas_only(tmp_path: Path) -> None:
    """The controller's tracks (WOB0, objective, gradients) add ink to the figure."""
    ink = []
    for controller in (False, True):
        png = tmp_path / f"{controller}.png"
        plot_recording(write_run(tmp_path / f"{controller}.rbrec", 250, controller), png)
        ink.append(float((mpimg.imread(png)[..., :3] < 0.9).mean()))
    assert ink[1] > ink[0] * 1.2


def test_empty_recording_plots_no_data(tmp_path: Path) -> None:
    src = write_run(tmp_path / "empty.rbrec", 0, False)
    assert plot_recording(src, tmp_path / "e.png") == 0
    assert (tmp_path / "e.png").stat().st_size > 1000


def test_load_series_aligns_columns_that_appear_late(tmp_path: Path) -> None:
    path = tmp_path / "late.rbrec"
    with RecordingWriter(path, RecordingHeader("sim0", 0.0)) as w:
        w.write(Record("rig/sim0/state/controller", RecordKind.PUT, 0.0, pack({"t": 0.0, "seq": 0})))
        w.write(Record("rig/sim0/state/controller", RecordKind.PUT, 1.0, pack({"t": 1.0, "seq": 1, "wob0": 5.0})))
        w.write(Record("rig/sim0/state/controller", RecordKind.PUT, 2.0, pack({"t": 2.0, "seq": 2})))
    _, ctl = load_series(path)
    assert ctl.t == [0.0, 1.0, 2.0]
    wob0 = ctl.numeric("wob0_kg")
    assert np.isnan(wob0[0]) and wob0[1] == 5.0 and np.isnan(wob0[2])
    assert ctl.numeric("missing") is None


def test_block_rop_is_the_windowed_derivative() -> None:
    t = np.arange(0, 5, DT_S)
    pos = 0.002 * t  # 2 mm/s = 7.2 m/h
    rop = block_rop_m_h(t, pos)
    assert np.isnan(rop[0])
    assert np.allclose(rop[1:], 7.2)
