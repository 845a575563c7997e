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

Also: rig1's controller credentials are refused by the control router; the remote reader sees
both rigs' ``meas`` and which process of which rig is up (liveliness) over TLS; and a 20 s cut of
rig1–control loses no ``meas`` in the control room's recording (recorder with the control
identity, recovering from the gateway's cache through the ACL). One topology for all three tests.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.support.canlog import bus_frames, motion
from tests.support.topology import HostProcess, Topology, can_make_namespaces, json_lines, remove_stale, wait_until

pytestmark = [pytest.mark.network, pytest.mark.timeout(180)]

OK, WHY = can_make_namespaces()
REPO = Path(__file__).resolve().parents[2]
PORT = 7447
CAN_PORT = 29541
ATTACK_S = 4.0
POSITIVE_S = 3.0
#: After the attack stops, how long its effects still get to show on rig2, s.
SETTLE_S = 1.5
#: The secure partition: rig1's link to the control room is down this long, s (the held-out check's).
CUT_S = 20.0
#: After the heal, how long the recorder gets to recover the cut from the gateway's cache, s.
RECOVER_S = 5.0
#: What the control room's liveliness query must list.
ALIVE = {"rig/rig1/alive/gateway", "rig/rig1/alive/controller", "rig/rig2/alive/gateway"}
CLIENTS = [sys.executable, "-m", "tests.support.fleet_clients"]


@dataclass
class SecureFleet:
    """The running fleet: hosts, rendered configs and the long-running observers."""

    topo: Topology
    conf: Path
    env: dict[str, str]
    remote: HostProcess
    watch: HostProcess
    logger: HostProcess
    bus_log: Path
    tmp_path: Path

    def latest(self) -> dict:
        """The remote reader's newest view: meas counts per rig and liveliness tokens."""
        rows = [r for r in json_lines(self.remote.log()) if "counts" in r]
        return rows[-1] if rows else {"counts": {}, "alive": []}

    def states(self) -> list[dict]:
        return [r for r in json_lines(self.watch.log()) if "state" in r]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureFleet]:
    """Certificates, configs and every process of the secure fleet (one topology for the module)."""
    if not OK:
        pytest.skip(f"cannot make network namespaces here: {WHY}")
    remove_stale()
    tmp_path = tmp_path_factory.mktemp("secure-fleet")
    py = sys.executable
    env = {"PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with Topology(tmp_path / "logs") as topo:
        rig_ep = {rig: f"tls/{topo.addr(rig, 'control')}:{PORT}" for rig in ("rig1", "rig2")}
        control_addrs = [topo.addr("control", h) for h in ("remote", "rig1", "rig2")]
        fleet_dir, conf = tmp_path / "fleet", tmp_path / "zenoh"
        # The shipped tools, as docs/network.md tells an operator to run them.
        subprocess.run(["bash", str(REPO / "deploy/tls/make-fleet-certs.sh"), str(fleet_dir),
                        "--control", ",".join(f"IP:{a}" for a in control_addrs),
                        *[a for rig in ("rig1", "rig2") for a in ("--rig", f"{rig}=IP:{topo.addr(rig, 'control')}")]],
                       check=True, capture_output=True, timeout=60)
        subprocess.run([py, str(REPO / "deploy/zenoh/render_fleet.py"), "--fleet-dir", str(fleet_dir),
                        "--out-dir", str(conf),
                        *[a for rig, ep in rig_ep.items() for a in ("--rig", f"{rig}={ep}")],
                        *[a for addr in control_addrs for a in ("--control-listen", f"tls/{addr}:{PORT}")]],
                       check=True, capture_output=True, timeout=60)
        routers = [topo.start(rig, f"{rig}-router", [py, "-m", "gateway.router", "--zenoh-config",
                                                     str(conf / rig / "router.json5")]) for rig in ("rig1", "rig2")]
        for rig in ("rig1", "rig2"):
            topo.start(rig, f"{rig}-simrig", [py, "-m", "simrig", "run", "--serve-can", f"127.0.0.1:{CAN_PORT}",
                                              "--speed", "1", "--duration", "600"])
        for router in routers:
            assert topo.wait_log(router, "ready", 60), router.log()
        control = topo.start("control", "control-router", [py, "-m", "gateway.router", "--zenoh-config",
                                                           str(conf / "fleet" / "router.json5")])
        assert topo.wait_log(control, "ready", 60), control.log()
        for rig in ("rig1", "rig2"):
            topo.start(rig, f"{rig}-gateway", [
                py, "-m", "gateway", "run", "-i", "remote", "-c", f"ws://127.0.0.1:{CAN_PORT}/", "--rig-id", rig,
                "--zenoh-config", str(conf / rig / "gateway.json5"), "--wall-duration", "200"])
        # rig1's real controller, never started (WAIT_START): it only holds its liveliness token.
        topo.start("rig1", "rig1-controller", [py, "-m", "controller", "run", "--rig-id", "rig1", "--zenoh-config",
                                               str(conf / "rig1" / "controller.json5"), "--wall-duration", "200"])
        bus_log = tmp_path / "rig2-bus.log"
        logger = topo.start("rig2", "rig2-can-logger", [py, "-u", "-m", "can.logger", "-i", "remote", "-c",
                                                        f"ws://127.0.0.1:{CAN_PORT}/", "-f", str(bus_log)])
        watch = topo.start("rig2", "rig2-watch", [*CLIENTS, "watch", "--config", str(conf / "rig2" / "telemetry.json5"),
                                                  "--rig", "rig2", "--duration", "180"], env=env)
        remote = topo.start("remote", "remote-reader", [*CLIENTS, "remote", "--config",
                                                        str(conf / "fleet" / "control.json5"), "--duration", "180"],
                            env=env)
        f = SecureFleet(topo, conf, env, remote, watch, logger, bus_log, tmp_path)
        assert wait_until(lambda: set(f.latest()["alive"]) >= ALIVE and
                          all(f.latest()["counts"].get(r, 0) > 50 for r in ("rig1", "rig2")), 90), (
            f"the remote reader (control identity) saw {f.latest()}\n{remote.log()[-2000:]}\n{control.log()[-2000:]}")
        print(f"\nremote reader (control identity): meas per rig {f.latest()['counts']}, alive {f.latest()['alive']}")
        yield f


def test_the_control_room_reads_both_rigs_and_their_liveliness(fleet: SecureFleet) -> None:
    """Over TLS, with the read-only identity: rig/*/meas from both rigs; which process of which rig
    is up (both gateways, rig1's controller; rig2 runs none)."""
    view = fleet.latest()
    assert set(view["alive"]) >= ALIVE and "rig/rig2/alive/controller" not in view["alive"], view
    before = view["counts"]
    assert wait_until(lambda: all(fleet.latest()["counts"][r] > before[r] + 50 for r in ("rig1", "rig2")), 10), (
        before, fleet.latest())


def test_a_rig_cannot_be_moved_from_another_rig_or_the_control_room(fleet: SecureFleet) -> None:
    topo, conf, env, watch, logger = fleet.topo, fleet.conf, fleet.env, fleet.watch, fleet.logger
    bus_log, states = fleet.bus_log, fleet.states
    # Idle (first run), or at rest after a safe stop (a re-run, after this test's positive control).
    at_rest = wait_until(lambda: bool(states()) and states()[-1]["state"] in ("IDLE", "SAFE_STOP"), 30)
    assert at_rest, watch.log()[-2000:]
    assert wait_until(lambda: "Connected to RemoteBus" in logger.log() or bus_log.exists(), 20), logger.log()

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
        assert wait_until(lambda p=proc: not p.alive(), 60), f"{name} did not finish:\n{proc.log()}"
    t_attack_end = time.time()
    time.sleep(SETTLE_S)
    state_after_attack = states()[-1]

    # --- the positive control: rig2's own controller identity, the same hoist/top-drive commands.
    t_pos = time.time()
    own = topo.start("rig2", "rig2-own-controller", [
        *CLIENTS, "send", "--config", str(conf / "rig2" / "controller.json5"), "--rig", "rig2",
        "--keys", "hoist,topdrive", "--duration", str(POSITIVE_S)], env=env)
    assert wait_until(lambda: not own.alive(), 60), own.log()
    t_pos_end = time.time()
    time.sleep(SETTLE_S)
    logger.stop(timeout_s=10)
    watch_rows, attack_rows = json_lines(watch.log()), {n: json_lines(p.log()) for n, p in attackers.items()}
    own_rows = json_lines(own.log())
    frames = bus_frames(bus_log)

    # What the attackers did: their sessions opened, they sent fresh commands on every key.
    for name, rows in attack_rows.items():
        sent = next((r["sent"] for r in rows if "sent" in r), None)
        assert sent and all(n > 0 for n in sent.values()), f"{name} did not send: {rows}"
    probe = next(r for r in attack_rows["rig1 controller identity via rig1 router"] if "probe" in r)
    assert probe["opened"] is False, "the control router let rig1's controller credentials in"

    attack = motion(frames, t_attack, t_attack_end + SETTLE_S)
    positive = motion(frames, t_pos, t_pos_end + SETTLE_S)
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
              f"| gateway states (reasons) | {sorted({(r['state'], *r['reasons']) for r in attack_states})} | - |"]
    print("\n".join(lines))
    print(f"attempted: {[(n, next(r['sent'] for r in rows if 'sent' in r)) for n, rows in attack_rows.items()]}; "
          f"rig1 controller at the control router: {'refused' if not probe['opened'] else 'OPENED'}")

    # Nothing of the attack reached rig2 or moved it.
    assert attack["status_frames"] > 100 and attack["hoist_cmd_frames"] > 0, ("rig2's bus was not observed", attack)
    assert not cmds_during_attack, f"attack commands reached rig2's router: {cmds_during_attack[:5]}"
    assert attack["hoist_cmd_moving"] == 0 and attack["topdrive_cmd_moving"] == 0, attack
    assert attack["hoist_travel_m"] < 2e-4, attack
    # The gateway never left its state because of them: no command of theirs was accepted or
    # rejected (the counters), it never drove (ACTIVE), e-stopped or newly tripped its command
    # watchdog. On a starved machine it may safe-stop on its own (late status frames, drive comm
    # timeouts): not the attack's doing.
    assert not {r["state"] for r in attack_states} & {"ACTIVE", "ESTOP"}, attack_states
    assert not [r for r in attack_states if any((x == "watchdog" or x.startswith("estop"))
                                                 and x not in before["reasons"] for x in r["reasons"])], attack_states
    assert (state_after_attack["accepted"], state_after_attack["rejected"]) == (before["accepted"], before["rejected"])
    # The positive control: the same commands with rig2's own controller identity move rig2.
    assert next(r for r in own_rows if "sent" in r)["sent"]["hoist"] > 0, own_rows
    assert cmds_positive, "rig2's own controller commands never arrived"
    assert positive["hoist_cmd_moving"] > 10 and positive["topdrive_cmd_moving"] > 10, positive
    assert positive["hoist_travel_m"] > 5e-4, positive


def _meas_seqs(path: Path, rig_id: str) -> list[tuple[int, int]]:
    """(seq, log time ns) of every meas in an MCAP recording, read with the mcap library."""
    out = []
    with open(path, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=[f"rig/{rig_id}/meas"],
                                                                        log_time_order=False):
            out.append((int(json.loads(message.data)["seq"]), message.log_time))
    return out


def test_a_partition_under_the_secure_configs_loses_no_meas(fleet: SecureFleet) -> None:
    """Cut rig1–control for CUT_S: the control room's recorder (control identity, an advanced
    subscriber) recovers every meas of the cut from rig1's gateway cache through both routers."""
    topo = fleet.topo
    # Its own recorder per attempt (a re-run starts from a fresh file).
    recording = fleet.tmp_path / f"control-rig1-{time.monotonic_ns()}.mcap"
    recorder = topo.start("control", recording.stem, [
        sys.executable, "-m", "gateway.telemetry", "record", "--out", str(recording), "--zenoh-config",
        str(fleet.conf / "fleet" / "control.json5"), "--rig-id", "rig1", "--quiet", "--history", "5000"])
    assert wait_until(lambda: recording.exists() and recording.stat().st_size > 0, 30), recorder.log()
    time.sleep(3.0)  # live rig1 meas flowing into the file before the cut
    rig1_count = lambda: fleet.latest()["counts"].get("rig1", 0)  # noqa: E731
    before = rig1_count()
    t_cut = time.time()
    topo.cut("rig1", "control")
    time.sleep(CUT_S)
    topo.heal("rig1", "control")
    t_heal = time.time()
    resumed = wait_until(lambda: rig1_count() > before + 25, 15)
    time.sleep(RECOVER_S)  # the recorder's heartbeat notices the gap and queries the cache
    recorder.stop(timeout_s=15)
    assert resumed, f"live rig1 meas never came back to the remote host: {fleet.latest()}"
    rec = _meas_seqs(recording, "rig1")
    assert rec, "the control-room recording holds no rig1 meas:\n" + recorder.log()[-2000:]
    seqs = sorted({s for s, _ in rec})
    missing = sorted(set(range(seqs[0], seqs[-1] + 1)) - set(seqs))
    heal_ns, cut_ns = int(t_heal * 1e9), int(t_cut * 1e9)
    live_before = max(s for s, log_ns in rec if log_ns < cut_ns)
    late = [s for s, log_ns in rec if log_ns >= heal_ns and s > live_before]
    first_after = min((s for s, log_ns in rec if log_ns >= heal_ns), default=None)
    print(f"\nsecure partition rig1–control {CUT_S:.0f} s: recorded seq {seqs[0]}..{seqs[-1]} "
          f"({len(seqs)} samples), written after the heal {len(late)} (first {first_after}), missing {len(missing)}")
    assert not missing, f"{len(missing)} rig1 meas seq missing from the control-room recording, e.g. {missing[:10]}"
    assert seqs[-1] - live_before > CUT_S * 40, "the recording does not span the cut"
