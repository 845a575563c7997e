"""The controller in the control room, the gateway on the rig: a cut of the link between them.

``rig1`` runs the simulated rig, the gateway and the rig router; ``control`` runs the control
router and the controller (``--start``). A 5 s cut while drilling must make the gateway safe-stop
on its own within the watchdog (0.5 s) plus one cycle and transport slack; after the heal the
controller resumes only through its documented path (it sees the gateway stopped, halts, re-tares
and re-tags), and no command sent before the cut moves the rig: the hoist does not go down again
until the controller is back in a tag phase. Judged from a subscriber on the rig host (it hears
the gateway directly, through the cut).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from tests.support.topology import Topology, can_make_namespaces, json_lines, remove_stale

pytestmark = [pytest.mark.network, pytest.mark.timeout(300)]

OK, WHY = can_make_namespaces()
PORT = 7447
WATCHDOG_S = 0.5
#: Wall slack over the watchdog on a loaded 2-core machine: one 20 ms cycle, the subscriber's
#: own delivery and scheduling.
SLACK_S = 0.3
#: The safe stop's HALT (safe_stop.halt_s, 0.1 s rig) plus two 20 ms status frames: the drive's
#: measured velocity may still be decelerating from the drilling rate that long.
HALT_SETTLE_S = 0.2

#: On the rig host: one JSON line per meas (wall time, rig t, state, hoist velocity) and per
#: state/controller (wall time, phase).
RIG_WATCHER = (
    "import json, sys, threading, time, zenoh, msgpack\n"
    "from gateway.contract.cli_options import make_config\n"
    "s = zenoh.open(make_config(mode='client', connect=[sys.argv[1]]))\n"
    "lock = threading.Lock()\n"
    "def out(row):\n"
    "    with lock:\n"
    "        print(json.dumps(row), flush=True)\n"
    "def meas(sample):\n"
    "    m = msgpack.unpackb(sample.payload.to_bytes())\n"
    "    out(['m', time.time(), m['t'], m['state'], m['hoist_vel_m_s']])\n"
    "def ctl(sample):\n"
    "    m = msgpack.unpackb(sample.payload.to_bytes())\n"
    "    out(['c', time.time(), m['phase']])\n"
    "subs = [s.declare_subscriber('rig/sim0/meas', meas), s.declare_subscriber('rig/sim0/state/controller', ctl)]\n"
    "print('READY', flush=True)\n"
    "time.sleep(float(sys.argv[2]))\n"
    "s.close()\n"
)


@pytest.mark.skipif(not OK, reason=f"cannot make network namespaces here: {WHY}")
def test_a_cut_between_controller_and_gateway_safe_stops_and_resumes_by_re_tagging(tmp_path: Path) -> None:
    remove_stale()
    py = sys.executable
    with Topology(tmp_path / "logs", hosts=("rig1", "control"), links=(("rig1", "control"),)) as topo:
        rig_addr = topo.addr("rig1", "control")
        rig_router = topo.start("rig1", "rig-router", [
            py, "-m", "gateway.router", "-l", f"tcp/{rig_addr}:{PORT}", "-l", f"tcp/127.0.0.1:{PORT}"])
        assert topo.wait_log(rig_router, "ready", 60), rig_router.log()
        topo.start("rig1", "simrig", [py, "-m", "simrig", "run", "--serve-can", "127.0.0.1:29537",
                                      "--speed", "1", "--duration", "600"])
        topo.start("rig1", "gateway", [
            py, "-m", "gateway", "run", "-i", "remote", "-c", "ws://127.0.0.1:29537/", "-m", "client",
            "-e", f"tcp/127.0.0.1:{PORT}", "--wall-duration", "250"])
        watcher = topo.start("rig1", "watcher", [py, "-c", RIG_WATCHER, f"tcp/127.0.0.1:{PORT}", "240"])
        control = topo.start("control", "control-router", [
            py, "-m", "gateway.router", "-l", f"tcp/127.0.0.1:{PORT}", "-e", f"tcp/{rig_addr}:{PORT}"])
        assert topo.wait_log(control, "ready", 60), control.log()
        controller = topo.start("control", "controller", [
            py, "-m", "controller", "run", "-m", "client", "-e", f"tcp/127.0.0.1:{PORT}", "--start",
            "--wall-duration", "230", "--log-level", "INFO"])
        assert topo.wait_log(watcher, "READY", 60), watcher.log()

        def phases_since(t_wall: float) -> list[str]:
            return [r[2] for r in json_lines(watcher.log(), "[") if r[0] == "c" and r[1] >= t_wall]

        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            rows = json_lines(watcher.log(), "[")
            ctl = [r for r in rows if r[0] == "c"]
            meas = [r for r in rows if r[0] == "m"]
            if ctl and ctl[-1][2] in ("excite", "optimize") and meas and meas[-1][3] == "ACTIVE":
                break
            assert controller.alive(), controller.log()[-3000:]
            time.sleep(0.5)
        else:
            pytest.fail(f"never drilling:\n{controller.log()[-3000:]}")
        t_cut = time.time()
        topo.cut("rig1", "control")
        time.sleep(5.0)
        topo.heal("rig1", "control")
        t_heal = time.time()
        ok = False
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            after = phases_since(t_heal)
            if "tag_bottom" in after and after[-1] in ("ramp_rpm", "ramp_wob", "excite", "optimize"):
                ok = True
                break
            time.sleep(0.5)
        rows = json_lines(watcher.log(), "[")
        log = controller.log()
    meas = [r for r in rows if r[0] == "m"]
    stop = next((r for r in meas if r[1] >= t_cut and r[3] == "SAFE_STOP"), None)
    assert stop is not None, "the gateway never safe-stopped after the cut"
    reaction_s = stop[1] - t_cut
    print(f"\ncontroller cut off: SAFE_STOP after {reaction_s:.2f} s wall (watchdog {WATCHDOG_S} s)")
    assert reaction_s <= WATCHDOG_S + SLACK_S
    assert ok, f"the controller did not resume by re-tagging after the heal: {phases_since(t_heal)}\n{log[-3000:]}"
    # No command sent before the cut moved the rig: from the end of the halt (the first SAFE_STOP
    # samples still show the drive decelerating from the drilling rate) until the controller is
    # back in a tag phase, the hoist never goes down (it only holds or lifts off).
    first_tag = next(r[1] for r in rows if r[0] == "c" and r[1] >= t_heal and r[2] == "tag_bottom")
    down = [r for r in meas if stop[1] + HALT_SETTLE_S <= r[1] < first_tag and r[4] > 1e-4]
    assert not down, f"the hoist went down {len(down)} times before the controller re-tagged, e.g. {down[:3]}"
