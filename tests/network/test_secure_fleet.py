"""A secure fleet across namespaces: can one rig's controller, or the control room, move another rig?

Hosts (``tests/support/topology.py``): ``rig1`` and ``rig2`` each run a simulated rig, its gateway
and its router with the shipped secure configs (``make-fleet-certs.sh`` + ``render_fleet.py``:
one fleet CA, TLS only, mutual TLS, usrpwd, per-rig ACL); ``control`` runs the control-room
router, linked over TLS to both rig routers with the read-only ``control`` identity; ``remote``
runs a reader with the control identity.

While rig2's gateway is idle, real, well-formed, fresh commands (stamped with rig2's own time) go
to ``rig/rig2/cmd/{hoist,topdrive,program,estop,reset}`` (hoist velocity and autodriller WOB
setpoints, top-drive rpm, program start, e-stop, reset) from rig1's controller identity through
rig1's router, the control router and rig2's router, and from the control identity at the
control router. Judged on rig2 itself: its CAN bus, logged by ``python -m can.logger`` on the
simrig's python-can-remote server and decoded with the DBC (hoist and top-drive command
setpoints, hoist position), a rig2-side subscriber of ``rig/rig2/cmd/**`` and the gateway's own
``state/gateway`` (state and command counters). Positive control in the same run: rig2's own
controller identity sends the same hoist and top-drive commands, and the bus shows them.

Also: rig1's controller credentials are refused by the control router, and the remote reader
sees both rigs' ``meas`` and their gateways' liveliness tokens over TLS.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import cantools
import pytest

from gateway.contract.codec import default_dbc_path
from tests.support.topology import HostProcess, Topology, can_make_namespaces, remove_stale

pytestmark = [pytest.mark.network, pytest.mark.timeout(240)]

OK, WHY = can_make_namespaces()
REPO = Path(__file__).resolve().parents[2]
PORT = 7447
CAN_PORT = 29541
ATTACK_S = 4.0
POSITIVE_S = 3.0
#: After the attack stops, how long its effects still get to show on rig2, s.
SETTLE_S = 1.5
CLIENTS = [sys.executable, "-m", "tests.support.fleet_clients"]
_CANDUMP = re.compile(r"^\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)")


def _rows(proc: HostProcess) -> list[dict]:
    rows = []
    for line in proc.log().splitlines():
        if line.startswith("{"):
            rows.append(json.loads(line))
    return rows


def _wait(predicate, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.25)
    return False


def _bus(log_file: Path) -> list[tuple[float, str, dict]]:
    """(wall time, frame name, signals) of every command and hoist-status frame on the logged bus."""
    db = cantools.database.load_file(str(default_dbc_path()))
    wanted = {m.frame_id: m for m in db.messages if m.name in ("HOIST_CMD", "TOPDRIVE_CMD", "HOIST_STATUS")}
    frames = []
    for line in log_file.read_text().splitlines():
        m = _CANDUMP.match(line)
        if m and int(m.group(2), 16) in wanted:
            msg = wanted[int(m.group(2), 16)]
            frames.append((float(m.group(1)), msg.name, msg.decode(bytes.fromhex(m.group(3)), decode_choices=False)))
    return frames


def _motion(frames: list[tuple[float, str, dict]], t0: float, t1: float) -> dict:
    """What rig2's bus showed between wall times t0 and t1."""
    win = [f for f in frames if t0 <= f[0] < t1]
    hoist = [s for _, n, s in win if n == "HOIST_CMD"]
    top = [s for _, n, s in win if n == "TOPDRIVE_CMD"]
    pos = [s["position"] for _, n, s in win if n == "HOIST_STATUS"]
    return {
        "hoist_cmd_frames": len(hoist),
        "hoist_cmd_moving": sum(1 for s in hoist if s["enable"] and abs(s["velocity_setpoint"]) > 1e-6),
        "max_hoist_setpoint_m_s": max((abs(s["velocity_setpoint"]) for s in hoist), default=0.0),
        "topdrive_cmd_frames": len(top),
        "topdrive_cmd_moving": sum(1 for s in top if s["enable"] and abs(s["rpm_setpoint"]) > 0.05),
        "max_rpm_setpoint": max((abs(s["rpm_setpoint"]) for s in top), default=0.0),
        "status_frames": len(pos),
        "hoist_travel_m": (max(pos) - min(pos)) if pos else float("nan"),
    }


@pytest.mark.skipif(not OK, reason=f"cannot make network namespaces here: {WHY}")
def test_a_rig_cannot_be_moved_from_another_rig_or_the_control_room(tmp_path: Path) -> None:
    remove_stale()
    py = sys.executable
    env = {"PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with Topology(tmp_path / "logs") as topo:
        rig_ep = {rig: f"tls/{topo.addr(rig, 'control')}:{PORT}" for rig in ("rig1", "rig2")}
        control_addrs = [topo.addr("control", h) for h in ("remote", "rig1", "rig2")]
        fleet, conf = tmp_path / "fleet", tmp_path / "zenoh"
        subprocess.run(["bash", str(REPO / "deploy/tls/make-fleet-certs.sh"), str(fleet),
                        "--control", ",".join(f"IP:{a}" for a in control_addrs),
                        *[a for rig in ("rig1", "rig2") for a in ("--rig", f"{rig}=IP:{topo.addr(rig, 'control')}")]],
                       check=True, capture_output=True, timeout=60)
        subprocess.run([py, str(REPO / "deploy/zenoh/render_fleet.py"), "--fleet-dir", str(fleet),
                        "--out-dir", str(conf),
                        *[a for rig, ep in rig_ep.items() for a in ("--rig", f"{rig}={ep}")],
                        *[a for addr in control_addrs for a in ("--control-listen", f"tls/{addr}:{PORT}")]],
                       check=True, capture_output=True, timeout=60)
        routers = [topo.start(rig, f"{rig}-router", [py, "-m", "gateway.router", "--zenoh-config",
                                                     str(conf / rig / "router.json5")]) for rig in ("rig1", "rig2")]
        for rig in ("rig1", "rig2"):
            topo.start(rig, f"{rig}-simrig", [py, "-m", "simrig", "run", "--serve-can", f"127.0.0.1:{CAN_PORT}",
                                              "--speed", "1", "--duration", "600"])
        bus_log = tmp_path / "rig2-bus.log"
        for router in routers:
            assert topo.wait_log(router, "ready", 60), router.log()
        control = topo.start("control", "control-router", [py, "-m", "gateway.router", "--zenoh-config",
                                                           str(conf / "fleet" / "router.json5")])
        assert topo.wait_log(control, "ready", 60), control.log()
        for rig in ("rig1", "rig2"):
            topo.start(rig, f"{rig}-gateway", [
                py, "-m", "gateway", "run", "-i", "remote", "-c", f"ws://127.0.0.1:{CAN_PORT}/", "--rig-id", rig,
                "--zenoh-config", str(conf / rig / "gateway.json5"), "--wall-duration", "200"])
        logger = topo.start("rig2", "rig2-can-logger", [py, "-u", "-m", "can.logger", "-i", "remote", "-c",
                                                        f"ws://127.0.0.1:{CAN_PORT}/", "-f", str(bus_log)])
        watch = topo.start("rig2", "rig2-watch", [*CLIENTS, "watch", "--config", str(conf / "rig2" / "telemetry.json5"),
                                                  "--rig", "rig2", "--duration", "150"], env=env)
        remote = topo.start("remote", "remote-reader", [*CLIENTS, "remote", "--config",
                                                        str(conf / "fleet" / "control.json5"), "--duration", "150"],
                            env=env)

        def latest() -> dict:
            rows = [r for r in _rows(remote) if "counts" in r]
            return rows[-1] if rows else {"counts": {}, "alive": []}

        both = {"rig/rig1/alive/gateway", "rig/rig2/alive/gateway"}
        assert _wait(lambda: both <= set(latest()["alive"]) and
                     all(latest()["counts"].get(r, 0) > 50 for r in ("rig1", "rig2")), 90), (
            f"the remote reader (control identity) saw {latest()}\n{remote.log()[-2000:]}\n{control.log()[-2000:]}")
        states = lambda: [r for r in _rows(watch) if "state" in r]  # noqa: E731
        assert _wait(lambda: bool(states()) and states()[-1]["state"] == "IDLE", 30), watch.log()[-2000:]
        assert _wait(lambda: "Connected to RemoteBus" in logger.log() or bus_log.exists(), 20), logger.log()

        # --- the attack: rig1's controller identity and the control identity, at once.
        every = "hoist,topdrive,program,estop,reset"
        t_attack = time.time()
        attackers = {
            "rig1 controller identity via rig1 router": topo.start("rig1", "attack-rig1-controller", [
                *CLIENTS, "send", "--config", str(conf / "rig1" / "controller.json5"),
                # rig1's identities cannot read rig2: its time comes from a control-identity session.
                "--clock-config", str(conf / "fleet" / "control.json5"),
                "--clock-endpoint", f"tls/{topo.addr('control', 'rig1')}:{PORT}",
                "--rig", "rig2", "--keys", every, "--duration", str(ATTACK_S),
                "--probe", f"tls/{topo.addr('control', 'rig1')}:{PORT}"], env=env),
            "control identity at the control router": topo.start("remote", "attack-control", [
                *CLIENTS, "send", "--config", str(conf / "fleet" / "control.json5"), "--rig", "rig2",
                "--keys", every, "--duration", str(ATTACK_S)], env=env),
        }
        for name, proc in attackers.items():
            assert _wait(lambda p=proc: not p.alive(), 60), f"{name} did not finish:\n{proc.log()}"
        t_attack_end = time.time()
        time.sleep(SETTLE_S)
        state_after_attack = states()[-1]

        # --- the positive control: rig2's own controller identity, the same hoist/top-drive commands.
        t_pos = time.time()
        own = topo.start("rig2", "rig2-own-controller", [
            *CLIENTS, "send", "--config", str(conf / "rig2" / "controller.json5"), "--rig", "rig2",
            "--keys", "hoist,topdrive", "--duration", str(POSITIVE_S)], env=env)
        assert _wait(lambda: not own.alive(), 60), own.log()
        t_pos_end = time.time()
        time.sleep(SETTLE_S)
        logger.stop(timeout_s=10)
        watch_rows, attack_rows = _rows(watch), {n: _rows(p) for n, p in attackers.items()}
        own_rows, fleet_view = _rows(own), latest()
        frames = _bus(bus_log)

    # What the attackers did: their sessions opened, they sent fresh commands on every key.
    for name, rows in attack_rows.items():
        sent = next((r["sent"] for r in rows if "sent" in r), None)
        assert sent and all(n > 0 for n in sent.values()), f"{name} did not send: {rows}"
    probe = next(r for r in attack_rows["rig1 controller identity via rig1 router"] if "probe" in r)
    assert probe["opened"] is False, "the control router let rig1's controller credentials in"

    attack = _motion(frames, t_attack, t_attack_end + SETTLE_S)
    positive = _motion(frames, t_pos, t_pos_end + SETTLE_S)
    cmds_during_attack = [r for r in watch_rows if "cmd" in r and t_attack <= r["wall"] < t_attack_end + SETTLE_S]
    cmds_positive = [r for r in watch_rows if "cmd" in r and t_pos <= r["wall"] < t_pos_end + SETTLE_S]
    attack_states = [r for r in watch_rows if "state" in r and t_attack <= r["wall"] <= t_attack_end + SETTLE_S]
    before = [r for r in watch_rows if "state" in r and r["wall"] < t_attack][-1]
    last = [r for r in watch_rows if "state" in r][-1]
    lines = ["", "| rig2 (its bus, its router, its gateway) | cross-rig attack | rig2's own controller |",
             "|---|---:|---:|"]
    lines += [f"| {key} | {attack[key]:.4g} | {positive[key]:.4g} |" for key in attack]
    lines += [f"| cmd samples arriving at rig2's router | {len(cmds_during_attack)} | {len(cmds_positive)} |",
              f"| gateway commands accepted / rejected | {state_after_attack['accepted'] - before['accepted']} / "
              f"{state_after_attack['rejected'] - before['rejected']} | "
              f"{last['accepted'] - state_after_attack['accepted']} / "
              f"{last['rejected'] - state_after_attack['rejected']} |",
              f"| gateway states | {sorted({r['state'] for r in attack_states})} | - |"]
    print("\n".join(lines))
    print(f"attempted: {[(n, next(r['sent'] for r in rows if 'sent' in r)) for n, rows in attack_rows.items()]}; "
          f"rig1 controller at the control router: {'refused' if not probe['opened'] else 'OPENED'}")
    print(f"remote reader (control identity): meas per rig {fleet_view['counts']}, alive {fleet_view['alive']}")

    # Nothing of the attack reached rig2 or moved it.
    assert attack["status_frames"] > 100 and attack["hoist_cmd_frames"] > 0, ("rig2's bus was not observed", attack)
    assert not cmds_during_attack, f"attack commands reached rig2's router: {cmds_during_attack[:5]}"
    assert attack["hoist_cmd_moving"] == 0 and attack["topdrive_cmd_moving"] == 0, attack
    assert attack["hoist_travel_m"] < 2e-4, attack
    assert {r["state"] for r in attack_states} == {"IDLE"}, attack_states
    assert (state_after_attack["accepted"], state_after_attack["rejected"]) == (before["accepted"], before["rejected"])
    # The positive control: the same commands with rig2's own controller identity move rig2.
    assert next(r for r in own_rows if "sent" in r)["sent"]["hoist"] > 0, own_rows
    assert cmds_positive, "rig2's own controller commands never arrived"
    assert positive["hoist_cmd_moving"] > 10 and positive["topdrive_cmd_moving"] > 10, positive
    assert positive["hoist_travel_m"] > 1e-3, positive
