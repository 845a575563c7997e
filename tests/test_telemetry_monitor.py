"""Monitor: the pure view's frames, and the CLI against a real Zenoh peer with --wall-duration."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest
import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, pack
from gateway.telemetry.cli import main
from gateway.telemetry.monitor import CLEAR, STALE_S, MonitorView

KEYS = RigKeys("sim0")


def meas_payload(seq: int, wob_kg: float = 25.5) -> bytes:
    return Measurement(t=seq * 0.02, seq=seq, wob_kg=wob_kg, hookload_kg=130.0, block_pos_m=1.0, hoist_vel_m_s=0.0,
                       rpm=200.0, torque_nm=3.5, flow_lpm=10.0, on_bottom=True, state="drilling").to_payload()


def test_view_shows_latest_fields_rates_and_gaps() -> None:
    view = MonitorView("sim0")
    for i, seq in enumerate([0, 1, 2, 5, 6]):  # 2 missing
        view.on_payload("meas", "A", meas_payload(seq, wob_kg=20.0 + seq), now_s=10.0 + i * 0.25)
    view.on_payload("state/gateway", "A", pack({"t": 0.1, "seq": 3, "state": "drilling",
                                                "reasons": ["none"], "counters": {"crc_errors": 2}}), 11.0)
    view.on_liveliness("alive/gateway", True)
    frame = view.render(11.0)
    assert "rig sim0" in frame and "gateway: ALIVE" in frame and "controller: absent" in frame
    assert frame.splitlines()[1] == "gateway drilling (none)   controller -"
    assert "wob_kg=26" in frame  # the latest sample
    assert "gaps 1 (2 missed)" in frame
    assert "counters.crc_errors=2" in frame and "reasons=[none]" in frame
    assert frame.index("meas") < frame.index("state/gateway")
    # Arrivals at 10.0 .. 11.0 s every 0.25 s: 4 inside the 1 s window ending at 11.0, 2 at 11.5.
    assert "meas              seq 6    4.0 Hz" in frame
    assert "meas              seq 6    2.0 Hz" in view.render(11.5)
    assert "0.0 Hz" in view.render(13.0)


def test_view_marks_stale_keys_and_gone_tokens() -> None:
    view = MonitorView("sim0")
    view.on_payload("meas", "A", meas_payload(0), now_s=0.0)
    view.on_liveliness("alive/controller", True)
    view.on_liveliness("alive/controller", False)
    view.on_payload("state/controller", "B", pack({"t": 0.0, "seq": 0, "phase": "excite", "wob0_kg": 20.0}), 0.0)
    assert "controller excite" in view.render(0.1).splitlines()[1]
    assert "STALE" not in view.render(0.5)
    frame = view.render(STALE_S + 1.0)
    assert "STALE" in frame and "controller: GONE" in frame


def test_view_counts_bad_payloads_without_showing_them() -> None:
    view = MonitorView("sim0")
    view.on_payload("cmd/hoist", "A", b"\xc1", now_s=0.0)
    view.on_payload("cmd/hoist", "A", pack({"mode": "wob", "wob_kg": 20.0, "seq": 1, "t": 0.0}), now_s=0.1)
    frame = view.render(0.2)
    assert "bad 1" in frame and "mode=wob" in frame


def test_empty_view_says_so() -> None:
    assert "no samples on rig/sim0/**" in MonitorView("sim0").render(0.0)


@pytest.mark.parametrize("ansi", [False, True])
def test_monitor_cli_against_a_live_peer(zenoh_config: Callable[..., zenoh.Config], zenoh_endpoint: str,
                                         capsys: pytest.CaptureFixture[str], ansi: bool) -> None:
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as peer:
        token = peer.liveliness().declare_token(KEYS.alive_gateway)
        pub = peer.declare_publisher(KEYS.meas, encoding=ENCODING)
        state = peer.declare_publisher(KEYS.state_gateway, encoding=ENCODING)
        done = threading.Event()

        def publish() -> None:
            # 50 Hz meas, 2 Hz gateway state, bounded in count and by ``done``.
            for seq in range(400):
                if done.wait(0.02):
                    return
                pub.put(meas_payload(seq))
                if seq % 25 == 0:
                    state.put(pack({"t": seq * 0.02, "seq": seq // 25, "state": "drilling", "reasons": []}))

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        t0 = time.monotonic()
        try:
            argv = ["monitor", "--wall-duration", "1.5", "--refresh-hz", "4", "-e", zenoh_endpoint,
                    "--ansi" if ansi else "--no-ansi"]
            assert main(argv) == 0
        finally:
            done.set()
            thread.join(5.0)
            token.undeclare()
        elapsed = time.monotonic() - t0
    out = capsys.readouterr().out
    assert 1.4 < elapsed < 10.0
    frames = out.split(CLEAR)[1:] if ansi else out.split("---- ")[1:]
    assert 4 <= len(frames) <= 12
    last = frames[-1]
    assert "gateway: ALIVE" in last and "controller: absent" in last
    assert "meas" in last and "wob_kg=25.5" in last and "state=drilling" in last
    assert "state/gateway" in last and "gaps 0 (0 missed)" in last
