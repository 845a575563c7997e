"""Monitor: the pure view's frames, and the CLI against a real Zenoh peer with --wall-duration."""

from __future__ import annotations

import io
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


def rich_text(view: MonitorView, now_s: float) -> tuple[str, str]:
    """What the coloured monitor shows, as plain text (rich's recording console)."""
    from rich.console import Console

    from gateway.telemetry.monitor_rich import render

    console = Console(record=True, width=120, file=io.StringIO(), color_system="truecolor")
    console.print(render(view.snapshot(now_s)))
    return console.export_text(styles=False, clear=False), console.export_text(styles=True)


def test_rich_view_puts_figures_units_trends_and_coloured_states_first() -> None:
    view = MonitorView("sim0")
    view.on_liveliness("alive/gateway", True)
    for seq in range(40):  # 10 s of meas, one trend point per 0.25 s
        view.on_payload("meas", "A", meas_payload(seq, wob_kg=20.0 + seq % 8), now_s=seq * 0.25)
    view.on_payload("state/gateway", "G", pack({"t": 1.0, "seq": 0, "state": "ESTOP", "reasons": ["estop:cmd"]}),
                    now_s=9.8)
    view.on_payload("state/controller", "C", pack({"t": 1.0, "seq": 0, "phase": "es", "wob0_kg": 24.0,
                                                   "rop_m_h": 1.8, "torque_limit_nm": 4.5,
                                                   "reactive_active": True}), now_s=9.8)
    text, styled = rich_text(view, 9.9)
    lines = text.splitlines()
    assert "rig sim0" in lines[0] and "gateway ALIVE" in lines[0]
    assert "ESTOP" in lines[1] and "estop:cmd" in lines[1] and "ES" in lines[1] and "reactive" in lines[1]
    wob = next(line for line in lines if line.strip().startswith("WOB "))
    assert "kg" in wob and any(c in wob for c in "▁▂▃▄▅▆▇█")
    assert "/ 4.50" in next(line for line in lines if line.strip().startswith("Torque"))
    assert "m/h" in text and "N·m" in text and "rpm" in text
    assert "\x1b[" in styled and "41m" in styled  # ESTOP on a red background
    # Gone quiet: readings go back to "-" and the keys say STALE.
    text, _ = rich_text(view, 30.0)
    assert "STALE" in text.splitlines()[1] and "ESTOP" not in text.splitlines()[1]
    assert next(line for line in text.splitlines() if line.strip().startswith("WOB ")).split()[1] == "-"


def test_sparkline_scales_between_min_and_max() -> None:
    from gateway.telemetry.monitor_rich import sparkline

    assert sparkline([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]) == "▁▂▃▄▅▆▇█"
    assert sparkline([5.0, 5.0]) == "▄▄" and sparkline([]) == ""


def test_rich_monitor_cli_redraws_and_plain_stays_for_logs(zenoh_config: Callable[..., zenoh.Config],
                                                           zenoh_endpoint: str,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    with zenoh.open(zenoh_config(listen=[zenoh_endpoint])) as peer:
        pub = peer.declare_publisher(KEYS.meas, encoding=ENCODING)
        done = threading.Event()

        def publish() -> None:
            for seq in range(200):
                if done.wait(0.02):
                    return
                pub.put(meas_payload(seq))

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            assert main(["monitor", "--wall-duration", "1.2", "-e", zenoh_endpoint, "--rich"]) == 0
            rich_out = capsys.readouterr().out
            assert main(["monitor", "--wall-duration", "0.6", "-e", zenoh_endpoint, "--plain"]) == 0
            plain_out = capsys.readouterr().out
        finally:
            done.set()
            thread.join(5.0)
    assert "WOB" in rich_out and "kg" in rich_out and "meas" in rich_out
    assert "---- " in plain_out and "wob_kg=" in plain_out and "\x1b[" not in plain_out
