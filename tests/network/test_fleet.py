"""A fleet: two rigs on their own hosts, one control-room router, one remote reader.

``rig1`` and ``rig2`` (namespaces) each run a simulated rig, its gateway (rig ids ``rig1`` and
``rig2``) and a rig router; the ``control`` router connects to both; on ``remote`` a client:

- a subscriber to ``rig/*/meas`` gets both rigs' measurements;
- a liveliness query ``rig/*/alive/**`` lists which process of which rig is up, and a gateway that
  is stopped disappears from it while the other rig carries on.

Desk configs (no access control): the per-rig ACL of the secure configs is tested on loopback in
the security suite.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from tests.support.topology import Topology, can_make_namespaces, json_lines, remove_stale, wait_until

pytestmark = [pytest.mark.network, pytest.mark.timeout(240)]

OK, WHY = can_make_namespaces()
PORT = 7447

#: The remote client: prints per-rig meas counts and the liveliness tokens it sees, as JSON lines.
REMOTE_CLIENT = (
    "import json, sys, time, zenoh, msgpack\n"
    "from gateway.contract.cli_options import make_config\n"
    "s = zenoh.open(make_config(mode='client', connect=[sys.argv[1]]))\n"
    "counts = {}\n"
    "def on(sample):\n"
    "    rig = str(sample.key_expr).split('/')[1]\n"
    "    counts[rig] = counts.get(rig, 0) + 1\n"
    "sub = s.declare_subscriber('rig/*/meas', on)\n"
    "print('READY', flush=True)\n"
    "end = time.monotonic() + float(sys.argv[2])\n"
    "while time.monotonic() < end:\n"
    "    tokens = sorted(str(r.ok.key_expr) for r in s.liveliness().get('rig/*/alive/**', timeout=2.0) if r.ok)\n"
    "    print(json.dumps({'t': time.time(), 'counts': counts, 'alive': tokens}), flush=True)\n"
    "    time.sleep(0.5)\n"
    "s.close()\n"
)


@pytest.mark.skipif(not OK, reason=f"cannot make network namespaces here: {WHY}")
def test_two_rigs_through_one_control_room(tmp_path: Path) -> None:
    remove_stale()
    py = sys.executable
    with Topology(tmp_path / "logs") as topo:
        control_addr = topo.addr("control", "remote")
        gateways = {}
        routers = []
        for rig in ("rig1", "rig2"):
            addr = topo.addr(rig, "control")
            routers.append(topo.start(rig, f"{rig}-router", [
                py, "-m", "gateway.router", "-l", f"tcp/{addr}:{PORT}", "-l", f"tcp/127.0.0.1:{PORT}"]))
            topo.start(rig, f"{rig}-simrig", [py, "-m", "simrig", "run", "--serve-can", "127.0.0.1:29536",
                                              "--speed", "1", "--duration", "600"])
        for router in routers:
            assert topo.wait_log(router, "ready", 60), router.log()
        control = topo.start("control", "control-router", [
            py, "-m", "gateway.router", "-l", f"tcp/{control_addr}:{PORT}",
            "-e", f"tcp/{topo.addr('rig1', 'control')}:{PORT}", "-e", f"tcp/{topo.addr('rig2', 'control')}:{PORT}"])
        assert topo.wait_log(control, "ready", 60), control.log()
        for rig in ("rig1", "rig2"):
            gateways[rig] = topo.start(rig, f"{rig}-gateway", [
                py, "-m", "gateway", "run", "-i", "remote", "-c", "ws://127.0.0.1:29536/", "-m", "client",
                "-e", f"tcp/127.0.0.1:{PORT}", "--rig-id", rig, "--wall-duration", "200"])
        remote = topo.start("remote", "remote-client", [py, "-c", REMOTE_CLIENT, f"tcp/{control_addr}:{PORT}", "90"])
        assert topo.wait_log(remote, "READY", 60), remote.log()

        def latest() -> dict:
            lines = json_lines(remote.log())
            return lines[-1] if lines else {"counts": {}, "alive": []}

        both_alive = {"rig/rig1/alive/gateway", "rig/rig2/alive/gateway"}
        assert wait_until(lambda: both_alive <= set(latest()["alive"]) and
                          all(latest()["counts"].get(r, 0) > 100 for r in ("rig1", "rig2")), 60), (
            f"remote saw {latest()}\n{gateways['rig1'].log()[-1500:]}\n{gateways['rig2'].log()[-1500:]}")
        before = latest()["counts"]
        time.sleep(2.0)
        after = latest()["counts"]
        for rig in ("rig1", "rig2"):
            assert after[rig] - before[rig] > 50, f"{rig}'s meas stopped reaching the remote host: {before} {after}"
        # A gateway that stops leaves the fleet's liveliness at once; the other rig is untouched.
        gateways["rig2"].stop(timeout_s=10)
        assert wait_until(lambda: "rig/rig2/alive/gateway" not in latest()["alive"], 15), latest()
        assert "rig/rig1/alive/gateway" in latest()["alive"]
        c1 = latest()["counts"]["rig1"]
        assert wait_until(lambda: latest()["counts"]["rig1"] > c1 + 50, 10), "rig1 stopped when rig2's gateway did"
        remote.stop()
