"""Security of the secure deploy configs: a real Python router on loopback with TLS/mTLS, usrpwd
and access control, real Zenoh client sessions with the rig's identities, and end to end the
real gateway, simulated rig and controller processes behind it.

Shows: unauthenticated sessions are refused; the telemetry identity (and the gateway identity)
cannot put commands, spoof liveliness or tare, but can read; the controller can command the
drives; only the operator identity can start the program (cmd/program), and it can e-stop and
reset but not move a drive.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import HoistCommand, HoistMode, Measurement, pack, telemetry
from tests.conftest import free_port
from tests.secure_rig import (
    BLOCK,
    DELIVERY_TIMEOUT_S,
    GRACE_S,
    REPO,
    Inbox,
    Proc,
    RigWatch,
    SecureRig,
    hoist_payload,
    load_renderer,
    make_secrets,
    put_until_received,
    start_router,
)

pytestmark = [pytest.mark.security, pytest.mark.timeout(60)]


@pytest.fixture(scope="module")
def secure_rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureRig]:
    rig_id = f"sec{uuid.uuid4().hex[:8]}"
    base = tmp_path_factory.mktemp("secure-rig")
    secrets = make_secrets(rig_id, base / "tls")
    renderer = load_renderer()
    endpoint = f"tls/127.0.0.1:{free_port()}"
    dep = renderer.RigDeployment(rig_id=rig_id, secrets_dir=secrets, router_listen=[endpoint],
                                 router_connect=[endpoint])
    renderer.write_all(dep, base / "zenoh")
    router = start_router(base / "zenoh" / "router.json5")
    try:
        yield SecureRig(RigKeys(rig_id), secrets, base / "zenoh", endpoint, router)
    finally:
        router.stop()


def controller_marker(rig: SecureRig, inbox: Inbox) -> None:
    """Positive control: the controller identity's command reaches the gateway identity."""
    marker = f"ctl-{uuid.uuid4().hex}"
    with zenoh.open(rig.config("controller")) as ctl:
        assert put_until_received(ctl, rig.keys.cmd_hoist, hoist_payload(marker, 1), inbox, marker.encode()), (
            "the controller's command never reached the gateway")


@pytest.fixture
def gateway_inbox(secure_rig: SecureRig) -> Iterator[Inbox]:
    """A gateway-identity session subscribed to ``rig/<id>/cmd/**``, as the real gateway is."""
    inbox = Inbox()
    with zenoh.open(secure_rig.config("gateway")) as gw:
        subscriber = gw.declare_subscriber(secure_rig.keys.cmd_all, inbox.on_sample)
        controller_marker(secure_rig, inbox)  # routes are up before any negative check
        yield inbox
        subscriber.undeclare()


def test_controller_identity_can_command(secure_rig: SecureRig, gateway_inbox: Inbox) -> None:
    marker = b"ctl-topdrive-" + uuid.uuid4().hex.encode()
    with zenoh.open(secure_rig.config("controller")) as ctl:
        assert put_until_received(ctl, secure_rig.keys.cmd_topdrive, marker, gateway_inbox, marker)
    assert all(key.startswith(secure_rig.keys.root + "/cmd/") for key, _ in gateway_inbox.samples)


ATTACKER = r"""
import sys, time, zenoh
config_file, root, tag, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
block = zenoh.CongestionControl.BLOCK
with zenoh.open(zenoh.Config.from_file(config_file)) as s:
    pub = s.declare_publisher(root + "/cmd/hoist", congestion_control=block)
    for i in range(n):
        for suffix in ("cmd/hoist", "cmd/topdrive", "cmd/reset", "cmd/estop", "cmd/program"):
            s.put(root + "/" + suffix, tag.encode(), congestion_control=block)
        pub.put(tag.encode())
        s.delete(root + "/cmd/hoist")
        time.sleep(0.01)
print("sent", n)
"""


@pytest.mark.parametrize("identity", ["telemetry", "gateway"])
def test_other_identities_cannot_put_commands(secure_rig: SecureRig, gateway_inbox: Inbox, identity: str) -> None:
    """A separate client process, written without rigbus code, floods cmd/** with a valid identity."""
    tag = f"attack-{identity}-{uuid.uuid4().hex}"
    done = subprocess.run(
        [sys.executable, "-c", ATTACKER, str(secure_rig.configs / f"{identity}.json5"), secure_rig.keys.root, tag,
         "50"], capture_output=True, text=True, timeout=30,
    )
    assert done.returncode == 0, done.stderr  # it was let in (authenticated) ...
    assert "sent 50" in done.stdout
    controller_marker(secure_rig, gateway_inbox)  # ... the path to the gateway works ...
    time.sleep(GRACE_S)
    assert gateway_inbox.containing(tag.encode()) == []  # ... and none of its commands arrived


@pytest.mark.parametrize(
    ("identity", "user"),
    [("telemetry", "controller"), ("controller", "telemetry")],
    ids=["telemetry-cert+controller-password", "controller-cert+telemetry-password"],
)
def test_crossed_credentials_cannot_command(
    secure_rig: SecureRig, gateway_inbox: Inbox, identity: str, user: str
) -> None:
    """The ACL subject needs certificate CN *and* user name: one stolen credential is not enough."""
    tag = f"crossed-{identity}-{uuid.uuid4().hex}".encode()
    credentials = {"user": user, "password": secure_rig.password(user)}
    conf = secure_rig.config(identity, **{"transport/auth/usrpwd": credentials})
    with zenoh.open(conf) as s:
        for i in range(30):
            s.put(secure_rig.keys.cmd_hoist, hoist_payload(tag.decode(), i + 1), congestion_control=BLOCK)
    controller_marker(secure_rig, gateway_inbox)
    time.sleep(GRACE_S)
    assert gateway_inbox.containing(tag) == []


@pytest.mark.parametrize(
    ("identity", "suffix", "arrives"),
    [("operator", "cmd/program", True), ("operator", "cmd/estop", True), ("operator", "cmd/reset", True),
     ("operator", "cmd/hoist", False), ("operator", "cmd/topdrive", False), ("controller", "cmd/program", False),
     ("telemetry", "cmd/program", False)],
)
def test_only_the_operator_starts_the_program(
    secure_rig: SecureRig, gateway_inbox: Inbox, identity: str, suffix: str, arrives: bool
) -> None:
    """cmd/program: the operator identity only (the controller cannot start itself); the operator
    may also e-stop and reset, but never drive the hoist or the top drive."""
    tag = f"{identity}-{suffix}-{uuid.uuid4().hex}".encode()
    key = f"{secure_rig.keys.root}/{suffix}"
    with zenoh.open(secure_rig.config(identity)) as s:
        if arrives:
            assert put_until_received(s, key, tag, gateway_inbox, tag), f"{identity} could not put {suffix}"
            return
        for _ in range(30):
            s.put(key, tag, congestion_control=BLOCK)
    controller_marker(secure_rig, gateway_inbox)
    time.sleep(GRACE_S)
    assert gateway_inbox.containing(tag) == []


def test_telemetry_in_peer_mode_cannot_command(secure_rig: SecureRig, gateway_inbox: Inbox) -> None:
    tag = f"peer-{uuid.uuid4().hex}".encode()
    with zenoh.open(secure_rig.config("telemetry", mode="peer")) as s:
        for i in range(30):
            s.put(secure_rig.keys.cmd_hoist, hoist_payload(tag.decode(), i + 1), congestion_control=BLOCK)
    controller_marker(secure_rig, gateway_inbox)
    time.sleep(GRACE_S)
    assert gateway_inbox.containing(tag) == []


def test_telemetry_identity_can_read_measurements(secure_rig: SecureRig) -> None:
    inbox = Inbox()
    with zenoh.open(secure_rig.config("telemetry")) as tel, zenoh.open(secure_rig.config("gateway")) as gw:
        subscriber = tel.declare_subscriber(secure_rig.keys.everything, inbox.on_sample)
        meas = Measurement(t=1.0, seq=7, wob_kg=12.5, hookload_kg=40.0, block_pos_m=0.5, hoist_vel_m_s=0.0,
                           rpm=200.0, torque_nm=3.0, flow_lpm=10.0, on_bottom=True)
        marker = meas.to_payload()
        assert put_until_received(gw, secure_rig.keys.meas, marker, inbox, marker)
        subscriber.undeclare()
    key, payload = inbox.containing(marker)[0]
    assert key == secure_rig.keys.meas
    assert Measurement.from_payload(payload).wob_kg == 12.5


def _query(session: zenoh.Session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, timeout=1.0) if r.ok is not None]


def test_telemetry_can_query_config_but_not_tare(secure_rig: SecureRig) -> None:
    tares: list[str] = []

    def on_tare(query: zenoh.Query) -> None:
        tares.append(str(query.selector))
        query.reply(secure_rig.keys.tare, pack({"ok": True}))

    with zenoh.open(secure_rig.config("gateway")) as gw:
        config_reply = pack({"rig_id": secure_rig.keys.rig_id})
        queryables = [
            gw.declare_queryable(secure_rig.keys.config_gateway,
                                 lambda q: q.reply(secure_rig.keys.config_gateway, config_reply)),
            gw.declare_queryable(secure_rig.keys.tare, on_tare),
        ]
        with zenoh.open(secure_rig.config("telemetry")) as tel, zenoh.open(secure_rig.config("controller")) as ctl:
            replies: list[bytes] = []
            deadline = time.monotonic() + DELIVERY_TIMEOUT_S
            while not replies and time.monotonic() < deadline:  # queryable declarations propagate first
                replies = _query(tel, secure_rig.keys.config_gateway)
            assert [telemetry(r)["rig_id"] for r in replies] == [secure_rig.keys.rig_id]
            assert _query(tel, secure_rig.keys.tare) == []
            assert tares == []  # the query never reached the gateway
            assert len(_query(ctl, secure_rig.keys.tare)) == 1
            assert len(tares) == 1
        for queryable in queryables:
            queryable.undeclare()


def test_telemetry_cannot_spoof_controller_liveliness(secure_rig: SecureRig) -> None:
    """A telemetry session declaring ``alive/controller`` must not look like a live controller."""
    alive = Inbox()
    with zenoh.open(secure_rig.config("gateway")) as gw, zenoh.open(secure_rig.config("telemetry")) as tel:
        subscriber = gw.liveliness().declare_subscriber(secure_rig.keys.alive_all, alive.on_sample)
        # Keep every entity referenced: a dropped token is undeclared at once.
        spoofed = tel.liveliness().declare_token(secure_rig.keys.alive_controller)
        # Positive control: a token the ACL allows (a second gateway session's) does show up.
        with zenoh.open(secure_rig.config("gateway")) as gw2:
            token = gw2.liveliness().declare_token(secure_rig.keys.alive_gateway)
            assert alive.wait_for_key(secure_rig.keys.alive_gateway, DELIVERY_TIMEOUT_S)
            time.sleep(GRACE_S)
            assert secure_rig.keys.alive_controller not in alive.keys_seen()
            tokens = [str(r.ok.key_expr) for r in gw.liveliness().get(secure_rig.keys.alive_all, timeout=1.0)
                      if r.ok is not None]
            assert tokens == [secure_rig.keys.alive_gateway]
            del token, spoofed, subscriber


def _unauthenticated_configs(rig: SecureRig, rogue: Path) -> dict[str, zenoh.Config]:
    plain = zenoh.Config()
    plain.insert_json5("mode", '"client"')
    plain.insert_json5("connect/endpoints", json.dumps([rig.endpoint.replace("tls/", "tcp/")]))
    plain.insert_json5("scouting/multicast/enabled", "false")
    no_password = {"user": None, "password": None}
    return {
        "plain-tcp": plain,
        "tls-without-client-certificate": rig.config(
            "telemetry", **{"transport/link/tls/enable_mtls": False, "transport/link/tls/connect_certificate": None,
                            "transport/link/tls/connect_private_key": None}),
        "certificate-without-password": rig.config("controller", **{"transport/auth/usrpwd": no_password}),
        "certificate-with-wrong-password": rig.config(
            "controller", **{"transport/auth/usrpwd/password": rig.password("controller") + "x"}),
        "certificate-from-another-ca": rig.config(
            "controller", **{"transport/link/tls/connect_certificate": str(rogue / "controller.pem"),
                             "transport/link/tls/connect_private_key": str(rogue / "controller.key")}),
    }


UNAUTHENTICATED = ["plain-tcp", "tls-without-client-certificate", "certificate-without-password",
                   "certificate-with-wrong-password", "certificate-from-another-ca"]


@pytest.fixture(scope="module")
def rogue_secrets(secure_rig: SecureRig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Certificates of the same rig id made by someone else's CA."""
    return make_secrets(secure_rig.keys.rig_id, tmp_path_factory.mktemp("rogue") / "tls")


@pytest.mark.parametrize("case", UNAUTHENTICATED)
def test_unauthenticated_session_is_refused(
    secure_rig: SecureRig, gateway_inbox: Inbox, rogue_secrets: Path, case: str
) -> None:
    conf = _unauthenticated_configs(secure_rig, rogue_secrets)[case]
    with pytest.raises(zenoh.ZError), zenoh.open(conf) as s:
        s.put(secure_rig.keys.cmd_hoist, hoist_payload(case, 1), congestion_control=BLOCK)
    controller_marker(secure_rig, gateway_inbox)
    assert gateway_inbox.containing(case.encode()) == []


@pytest.fixture(scope="module")
def open_rig(secure_rig: SecureRig, tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureRig]:
    """The same rig and identities behind a router whose access control allows everything."""
    text = (secure_rig.configs / "router.json5").read_text()
    endpoint = f"tls/127.0.0.1:{free_port()}"
    allow = text.replace('default_permission: "deny"', 'default_permission: "allow"')
    allow = allow.replace(json.dumps([secure_rig.endpoint]), json.dumps([endpoint]))
    assert allow.count('"allow"') > text.count('"allow"') and endpoint in allow
    configs = tmp_path_factory.mktemp("open-rig")
    (configs / "router.json5").write_text(allow)
    for identity in ("gateway", "controller", "telemetry"):
        client = (secure_rig.configs / f"{identity}.json5").read_text()
        (configs / f"{identity}.json5").write_text(client.replace(secure_rig.endpoint, endpoint))
    router = start_router(configs / "router.json5")
    try:
        yield SecureRig(secure_rig.keys, secure_rig.secrets, configs, endpoint, router)
    finally:
        router.stop()


def test_control_without_access_control_telemetry_commands_arrive(open_rig: SecureRig) -> None:
    """The attack of test_other_identities_cannot_put_commands does reach the gateway when the ACL
    is opened up: what stops it on the secure router is the access control, not the test."""
    inbox = Inbox()
    tag = f"attack-open-{uuid.uuid4().hex}"
    with zenoh.open(open_rig.config("gateway")) as gw:
        subscriber = gw.declare_subscriber(open_rig.keys.cmd_all, inbox.on_sample)
        controller_marker(open_rig, inbox)
        done = subprocess.run(
            [sys.executable, "-c", ATTACKER, str(open_rig.configs / "telemetry.json5"), open_rig.keys.root, tag, "20"],
            capture_output=True, text=True, timeout=30,
        )
        assert done.returncode == 0, done.stderr
        controller_marker(open_rig, inbox)
        time.sleep(GRACE_S)
        subscriber.undeclare()
    assert len(inbox.containing(tag.encode())) >= 20


def test_router_stops_cleanly_on_signal(secure_rig: SecureRig) -> None:
    for sig in (signal.SIGTERM, signal.SIGINT):
        endpoint = f"tls/127.0.0.1:{free_port()}"
        router = start_router(secure_rig.configs / "router.json5", "--listen", endpoint)
        assert router.stop(sig) == 0, router.log()
        assert any("router stopped" in line for line in router.lines)


def test_router_reports_a_bad_config_file(tmp_path: Path) -> None:
    bad = tmp_path / "router.json5"
    bad.write_text('{ mode: "router", no_such_key: 1 }')
    done = subprocess.run([sys.executable, "-m", "gateway.router", "--zenoh-config", str(bad)], cwd=REPO,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 1
    assert done.stderr.startswith("error: ") and "router.json5" in done.stderr


# --- end to end: real gateway and simulated rig behind the secure router ---------------------
@dataclass
class LiveRig:
    rig: SecureRig
    watch: RigWatch
    gateway: Proc
    simrig: Proc


@pytest.fixture(scope="module")
def live_rig(secure_rig: SecureRig) -> Iterator[LiveRig]:
    """simrig (python-can-remote on 127.0.0.1) + the real gateway with the gateway identity."""
    simrig = Proc.spawn("simrig", [sys.executable, "-m", "simrig", "run", "--serve-can", "127.0.0.1:0"])
    gateway: Proc | None = None
    try:
        line = simrig.wait_for("ws://", 20.0)
        url = next(word for word in line.split() if word.startswith("ws://"))
        gateway = Proc.spawn("gateway", [
            sys.executable, "-m", "gateway", "run", "-v", "-i", "remote", "-c", url,
            "--rig-id", secure_rig.keys.rig_id, "--zenoh-config", str(secure_rig.configs / "gateway.json5"),
        ])
        watch = RigWatch()
        with zenoh.open(secure_rig.config("telemetry")) as tel:
            subs = [tel.declare_subscriber(secure_rig.keys.meas, watch.on_meas),
                    tel.declare_subscriber(secure_rig.keys.state_gateway, watch.on_state)]
            # The telemetry identity reads the rig through the secure router.
            assert watch.wait(lambda: watch.meas is not None and watch.state is not None, 30.0), (
                "no meas/state from the gateway:\n" + "".join(gateway.lines))
            yield LiveRig(secure_rig, watch, gateway, simrig)
            for sub in subs:
                sub.undeclare()
    finally:
        if gateway is not None:
            gateway.stop()
        simrig.stop()


#: Hoist speed commanded in the end-to-end tests, m/s (down). Small, well inside the limits.
E2E_VELOCITY_M_S = 0.02
E2E_SEND_S = 1.5


def drive_hoist(session: zenoh.Session, rig: LiveRig, seq0: int) -> int:
    """Send velocity commands stamped with the rig's own time, like a controller does; bounded."""
    seq = seq0
    deadline = time.monotonic() + E2E_SEND_S
    while time.monotonic() < deadline:
        seq += 1
        cmd = HoistCommand(HoistMode.VELOCITY, seq=seq, t=rig.watch.rig_time_s(), velocity_m_s=E2E_VELOCITY_M_S)
        session.put(rig.rig.keys.cmd_hoist, cmd.to_payload(), congestion_control=BLOCK)
        time.sleep(0.02)
    return seq


@pytest.mark.timeout(120)
def test_e2e_only_the_controller_identity_moves_the_hoist(live_rig: LiveRig, rogue_secrets: Path) -> None:
    watch = live_rig.watch
    watch.settle()
    handled0, pos0 = watch.handled(), watch.block_pos_m()
    seq = int(time.time() * 1000)  # above anything the gateway accepted before
    # Unauthenticated sessions never get as far as sending.
    for conf in _unauthenticated_configs(live_rig.rig, rogue_secrets).values():
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf).close()  # reached only if it opened: then "DID NOT RAISE"
    # The telemetry identity is let in, and sends what a controller would.
    with zenoh.open(live_rig.rig.config("telemetry")) as tel:
        seq = drive_hoist(tel, live_rig, seq)
    # Two state/gateway periods later, the gateway has still seen nothing and the hoist stood still.
    t_after = watch.rig_time_s()
    assert watch.wait(lambda: watch.meas is not None and watch.meas.t > t_after + 1.0, 10.0)
    watch.settle()
    assert watch.handled() == handled0, watch.state
    # The commands asked for downward motion (+); only the gateway's own safety reactions (a safe
    # stop lifts off, e.g. when a starved simrig's status frames come late) may move it, upward.
    assert watch.block_pos_m() - pos0 < 1e-3, watch.transitions()
    # The controller identity, same commands: accepted, and the hoist moves down.
    accepted0, pos1 = watch.accepted(), watch.block_pos_m()
    with zenoh.open(live_rig.rig.config("controller")) as ctl:
        seq = drive_hoist(ctl, live_rig, seq)
    assert watch.wait(lambda: watch.accepted_unlocked() > accepted0, 5.0), watch.state
    assert watch.block_pos_m() - pos1 > 0.25 * E2E_VELOCITY_M_S * E2E_SEND_S, (pos1, watch.meas)


def test_e2e_only_the_controller_identity_can_tare(live_rig: LiveRig) -> None:
    """Tare re-zeroes the load cell: an action, so the telemetry identity's query never arrives."""
    keys = live_rig.rig.keys
    with zenoh.open(live_rig.rig.config("telemetry")) as tel:
        config: list[bytes] = []
        deadline = time.monotonic() + DELIVERY_TIMEOUT_S
        while not config and time.monotonic() < deadline:  # reading the configuration is fine
            config = _query(tel, keys.config_gateway)
        assert [telemetry(c)["rig_id"] for c in config] == [keys.rig_id]
        assert _query(tel, keys.tare) == []  # the gateway's queryables are known by now
    with zenoh.open(live_rig.rig.config("controller")) as ctl:
        replies = _query(ctl, keys.tare)
    assert len(replies) == 1 and "ok" in telemetry(replies[0])


#: Longest wait for the real controller to move the hoist, s (it starts, tares, then tags bottom).
CONTROLLER_MOVE_TIMEOUT_S = 60.0
#: The impostor runs at least this long, s, and IMPOSTOR_FACTOR times as long as the real one needed.
IMPOSTOR_MIN_S = 5.0
IMPOSTOR_FACTOR = 1.5


#: How long a controller that nobody started is watched for motion, s.
NOT_STARTED_WINDOW_S = 3.0


def start_controller(rig: SecureRig, identity: str, *extra: str) -> Proc:
    """The real ``python -m controller run`` with ``identity``'s secure config (stopped by the test)."""
    return Proc.spawn(f"controller[{identity}]", [
        sys.executable, "-m", "controller", "run", "--rig-id", rig.keys.rig_id,
        "--zenoh-config", str(rig.configs / f"{identity}.json5"), "-e", rig.endpoint,
        "--wall-duration", str(CONTROLLER_MOVE_TIMEOUT_S + 60), *extra,  # a bound even if the test dies
    ])


def operator_program(rig: SecureRig, identity: str, action: str, timeout_s: float) -> subprocess.CompletedProcess:
    """``python -m controller program ACTION`` with ``identity``'s secure config."""
    return subprocess.run(
        [sys.executable, "-m", "controller", "program", action, "--rig-id", rig.keys.rig_id,
         "--zenoh-config", str(rig.configs / f"{identity}.json5"), "--timeout", str(timeout_s)],
        cwd=REPO, capture_output=True, text=True, timeout=timeout_s + 30,
    )


def controller_phases(rig: SecureRig) -> tuple[zenoh.Session, zenoh.Subscriber, list[str]]:
    """A telemetry session recording the phases of ``state/controller`` (close the session after use)."""
    phases: list[str] = []
    session = zenoh.open(rig.config("telemetry"))
    sub = session.declare_subscriber(rig.keys.state_controller,
                                     lambda s: phases.append(str(telemetry(s.payload.to_bytes())["phase"])))
    return session, sub, phases


@pytest.mark.timeout(240)
def test_e2e_real_controller_moves_the_rig_only_with_its_identity(live_rig: LiveRig) -> None:
    """The real controller started without ``--start`` waits in WAIT_START and sends nothing, also
    when the telemetry identity publishes ``start``; once the operator identity does, the program
    tags bottom (the hoist moves down). The same program with the telemetry identity and
    ``--start`` gets in but, for longer than that took, moves nothing: neither its tare nor any
    command reaches the gateway."""
    watch = live_rig.watch
    watch.settle()
    handled0, pos0 = watch.handled(), watch.block_pos_m()
    tel, sub, phases = controller_phases(live_rig.rig)
    real = start_controller(live_rig.rig, "controller")
    try:
        assert watch.wait(lambda: "wait_start" in phases, CONTROLLER_MOVE_TIMEOUT_S), "".join(real.lines)[-2000:]
        time.sleep(NOT_STARTED_WINDOW_S)
        refused = operator_program(live_rig.rig, "telemetry", "start", timeout_s=NOT_STARTED_WINDOW_S)
        assert refused.returncode == 1 and "did not confirm start" in refused.stderr, refused.stderr
        assert "Traceback" not in refused.stderr
        # Nothing reached the gateway (no command, no tare) and nothing moved.
        assert watch.handled() == handled0 and abs(watch.block_pos_m() - pos0) < 1e-3, watch.transitions()
        assert set(phases) == {"wait_start"}, phases
        accepted0 = watch.accepted()
        t0 = time.monotonic()
        started = operator_program(live_rig.rig, "operator", "start", timeout_s=30.0)
        assert started.returncode == 0, started.stderr
        moved = watch.wait(lambda: watch.accepted_unlocked() > accepted0 + 50
                           and watch.block_pos_unlocked() - pos0 > 2e-3, CONTROLLER_MOVE_TIMEOUT_S)
        needed_s = time.monotonic() - t0
    finally:
        real.stop(timeout_s=20.0)
        sub.undeclare()
        tel.close()
    output = "".join(real.lines)
    assert moved, (watch.state, output[-2000:])
    assert "Traceback" not in output, output[-2000:]

    watch.settle()
    handled1, pos1 = watch.handled(), watch.block_pos_m()
    impostor = start_controller(live_rig.rig, "telemetry", "--start")
    try:
        # The commands would move the hoist down (+); only the gateway's own safety reactions (a
        # safe stop lifts off, e.g. when a starved simrig's status frames come late) may move it, up.
        window_s = max(IMPOSTOR_MIN_S, IMPOSTOR_FACTOR * needed_s)
        moved = watch.wait(lambda: watch.block_pos_unlocked() - pos1 > 1e-3, window_s)
        alive = impostor.alive  # it ran the whole window (it was let in)
    finally:
        impostor.stop(timeout_s=20.0)
    output = "".join(impostor.lines)
    assert not moved, watch.transitions()
    assert alive and "Traceback" not in output, output[-2000:]
    watch.settle()
    assert watch.handled() == handled1, watch.state


def test_e2e_telemetry_tools_record_with_the_telemetry_identity(live_rig: LiveRig, tmp_path: Path) -> None:
    """The read-only role is enough for the recorder: it records the rig's meas through the router."""
    out = tmp_path / "rig.rec"
    rig = live_rig.rig
    done = subprocess.run(
        [sys.executable, "-m", "gateway.telemetry", "record", "--rig-id", rig.keys.rig_id,
         "--zenoh-config", str(rig.configs / "telemetry.json5"), "--out", str(out), "--wall-duration", "2"],
        cwd=REPO, capture_output=True, text=True, timeout=30,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    csv = tmp_path / "rig.csv"
    done = subprocess.run([sys.executable, "-m", "gateway.telemetry", "export", "--csv", str(csv), str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = csv.read_text().splitlines()
    assert "block_pos_m" in rows[0] and len(rows) > 20  # ~50 Hz meas for 2 s


def test_clients_verify_the_router_certificate_name(secure_rig: SecureRig) -> None:
    """A router reached under an address its certificate does not name (a man in the middle with
    a rig-CA certificate for another host) is refused; names in the SAN are accepted."""
    port = free_port()
    named, unnamed = f"tls/127.0.0.1:{port}", f"tls/127.0.0.2:{port}"  # both loopback
    router = start_router(secure_rig.configs / "router.json5", "--listen", named, "--listen", unnamed)
    try:
        for endpoint in (named, f"tls/localhost:{port}"):
            zenoh.open(secure_rig.config("controller", **{"connect/endpoints": [endpoint]})).close()
        with pytest.raises(zenoh.ZError):
            zenoh.open(secure_rig.config("controller", **{"connect/endpoints": [unnamed]})).close()
        # Control: the same address is reachable when the client skips name verification.
        zenoh.open(secure_rig.config("controller", **{"connect/endpoints": [unnamed],
                                                      "transport/link/tls/verify_name_on_connect": False})).close()
    finally:
        router.stop()
