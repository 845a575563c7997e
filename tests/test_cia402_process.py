"""Done-when of issue #12, as processes: ``simrig run --drives cia402`` + ``gateway run --drives cia402``.

A contract-only client holds 20 kg WOB at 200 rpm in concrete A; a held-out CANopen master (a
``canopen.RemoteNode`` over python-can-remote, the shipped EDS) reads statusword 0x6041, mode
display 0x6061 and velocity actual 0x606C of nodes 2 and 3 by SDO while it drills. Then the gateway
is SIGKILLed and the master times both drives to quick stop / not operation enabled and velocity
actual 0: within the consumer heartbeat time (0x1016, 250 ms by default) + 100 ms. A restarted
gateway boots and enables them again. Loopback only.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import canopen
import numpy as np
import pytest

from gateway.contract.p402 import State402, decode_statusword
from gateway.drives.config import Cia402Config
from simrig.cia402_rig import eds_path
from tests.support.ports import free_port, wait_port
from tests.support.rig_client import RigClient, gateway_args, spawn_python

pytestmark = pytest.mark.slow


def test_cia402_drives_hold_20_kg_read_by_a_second_master_and_stop_when_the_gateway_dies(tmp_path: Path) -> None:
    can_port, z_port = free_port(), free_port()
    can_url = f"ws://127.0.0.1:{can_port}/"
    endpoint = f"tcp/127.0.0.1:{z_port}"
    sim = spawn_python(["-m", "simrig", "run", "--drives", "cia402", "--serve-can", f"127.0.0.1:{can_port}",
                 "--speed", "1", "--seed", "7"], tmp_path / "simrig.log")
    gw = client = network = None
    try:
        wait_port(can_port)
        gw = spawn_python(gateway_args(can_url, endpoint, "--drives", "cia402"), tmp_path / "gateway.log")
        wait_port(z_port)
        client = RigClient(endpoint)
        client.run_until(lambda: len(client.meas) > 25 and client.meas[-1].state == "IDLE", rig_s=1e9)
        network = canopen.Network()
        network.connect(interface="remote", channel=can_url)
        master = {n: network.add_node(n, str(eds_path(name))) for n, name in ((2, "hoist"), (3, "topdrive"))}

        hold = client.drill_and_hold(20.0, 200.0, active_s=16.0, tag_rig_s=60.0)
        reads: list[dict[str, int]] = []
        t_reads = client.t
        while len(reads) < 5:  # the second master reads by SDO while the gateway drills
            hold()
            reads.append({f"{n}:{i:04X}": int(master[n].sdo[i].raw) for n in (2, 3) for i in (0x6041, 0x6061, 0x606C)})
            time.sleep(0.05)
        assert all(m.state == "ACTIVE" for m in client.meas if m.t >= t_reads)
        window = [m for m in client.meas if m.t > client.t - 6.0]
        wob = np.array([m.wob_filt_kg for m in window])
        assert abs(wob - 20.0).max() < 2.0, (wob.min(), wob.max())
        assert all(abs(m.rpm - 200.0) < 5.0 for m in window)
        for r in reads:
            assert decode_statusword(r["2:6041"]) is State402.OPERATION_ENABLED
            assert decode_statusword(r["3:6041"]) is State402.OPERATION_ENABLED
            assert r["2:6061"] == r["3:6061"] == 3
            assert abs(r["3:606C"] / 10.0 - 200.0) < 10.0  # 0.1 rpm units

        # SIGKILL: no goodbye frames, no heartbeat. The master times the drives.
        gw.send(signal.SIGKILL)
        t_kill = time.monotonic()
        stopped_s: dict[int, float] = {}
        while len(stopped_s) < 2 and time.monotonic() - t_kill < 5.0:
            for n in (2, 3):
                state, velocity = decode_statusword(master[n].sdo[0x6041].raw), master[n].sdo[0x606C].raw
                if n not in stopped_s and state is not State402.OPERATION_ENABLED and velocity == 0:
                    stopped_s[n] = time.monotonic() - t_kill
        consumer_s = Cia402Config().consumer_heartbeat_ms / 1000.0
        print(f"\ncia402: drives stopped {stopped_s} s after the gateway SIGKILL (consumer heartbeat {consumer_s} s)")
        assert set(stopped_s) == {2, 3}
        assert max(stopped_s.values()) <= consumer_s + 0.1, stopped_s
        assert decode_statusword(master[2].sdo[0x6041].raw) in (State402.QUICK_STOP_ACTIVE, State402.SWITCH_ON_DISABLED)

        # A restarted gateway boots the drives again (NMT reset communication, SDO configuration) and
        # enables them; nothing moves until a fresh command.
        gw.stop()
        gw = spawn_python(gateway_args(can_url, endpoint, "--drives", "cia402"), tmp_path / "gateway2.log")

        def drives_enabled() -> bool:
            st = client.last_state() if client.states else {}
            d = st.get("drives", {})
            return st.get("state") == "IDLE" and all(d.get(a, {}).get("state") == "OPERATION_ENABLED"
                                                     for a in ("hoist", "topdrive"))

        deadline = time.monotonic() + 30.0
        while not drives_enabled() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert drives_enabled(), client.last_state() if client.states else "no state/gateway"
        assert all(decode_statusword(master[n].sdo[0x6041].raw) is State402.OPERATION_ENABLED for n in (2, 3))
    finally:
        if network is not None:
            network.disconnect()
        if client is not None:
            client.close()
        if gw is not None:
            gw.stop(timeout_s=10.0)
        sim.stop(timeout_s=10.0)
    assert "EMCY 0x8130" in sim.log()  # the drives reported the heartbeat loss
