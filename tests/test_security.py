"""Security of the secure deploy configs: a real Python router on loopback with TLS/mTLS, usrpwd
and access control, real Zenoh client sessions with the rig's identities.

Shows: unauthenticated sessions are refused; the telemetry identity (and the gateway identity)
cannot put commands, spoof liveliness or tare, but can read; the controller can command.
"""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import pytest
import zenoh

from gateway.keys import RigKeys
from gateway.payload import HoistCommand, HoistMode, Measurement, pack, telemetry
from tests.conftest import free_port

pytestmark = [pytest.mark.security, pytest.mark.timeout(60)]

REPO = Path(__file__).resolve().parents[1]
CERT_SCRIPT = REPO / "deploy" / "tls" / "make-rig-certs.sh"
ROUTER_START_TIMEOUT_S = 20.0
DELIVERY_TIMEOUT_S = 5.0
#: After the controller's marker got through, how long denied traffic still gets to show up, s.
GRACE_S = 0.3
BLOCK = zenoh.CongestionControl.BLOCK


def load_renderer() -> ModuleType:
    """deploy/zenoh/render_configs.py (a stdlib script, not a package module), loaded once."""
    name = "rigbus_deploy_render_configs"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "deploy" / "zenoh" / "render_configs.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file executes
    spec.loader.exec_module(module)
    return module


def make_secrets(rig_id: str, out_dir: Path) -> Path:
    subprocess.run(["bash", str(CERT_SCRIPT), rig_id, str(out_dir)], check=True, capture_output=True, timeout=60)
    return out_dir


@dataclass
class RouterProcess:
    """A ``python -m gateway.router`` subprocess and its captured log."""

    proc: subprocess.Popen[str]
    log: list[str] = field(default_factory=list)
    ready: threading.Event = field(default_factory=threading.Event)

    def pump(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.log.append(line)
            if " ready, listening on " in line:
                self.ready.set()

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


def start_router(config_file: Path, *extra: str) -> RouterProcess:
    proc = subprocess.Popen(
        [sys.executable, "-m", "gateway.router", "--zenoh-config", str(config_file), *extra],
        cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    router = RouterProcess(proc)
    threading.Thread(target=router.pump, daemon=True).start()
    if not router.ready.wait(ROUTER_START_TIMEOUT_S):
        router.stop(signal.SIGKILL)
        pytest.fail("router did not become ready:\n" + "".join(router.log))
    return router


@dataclass
class SecureRig:
    """Rendered secure configs of one rig, with its router running on a loopback port."""

    keys: RigKeys
    secrets: Path
    configs: Path
    endpoint: str
    router: RouterProcess

    def config(self, identity: str, **overrides: object) -> zenoh.Config:
        """The rendered client config of ``identity``, with json5 ``overrides`` (key path -> value)."""
        conf = zenoh.Config.from_file(str(self.configs / f"{identity}.json5"))
        for key, value in overrides.items():
            conf.insert_json5(key.replace("__", "/"), json.dumps(value))
        return conf

    def password(self, identity: str) -> str:
        return (self.secrets / f"{identity}.password").read_text().strip()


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


class Inbox:
    """Thread-safe record of (key, payload) samples with an event per expected payload."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.samples: list[tuple[str, bytes]] = []
        self._waiters: dict[bytes, threading.Event] = {}

    def on_sample(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        with self._lock:
            self.samples.append((str(sample.key_expr), payload))
            for marker, event in self._waiters.items():
                if marker in payload:
                    event.set()

    def expect(self, marker: bytes) -> threading.Event:
        with self._lock:
            event = self._waiters.setdefault(marker, threading.Event())
            if any(marker in p for _, p in self.samples):
                event.set()
        return event

    def keys_seen(self) -> set[str]:
        with self._lock:
            return {k for k, _ in self.samples}

    def wait_for_key(self, key: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if key in self.keys_seen():
                return True
            time.sleep(0.01)
        return False

    def containing(self, marker: bytes) -> list[tuple[str, bytes]]:
        with self._lock:
            return [(k, p) for k, p in self.samples if marker in p]


def hoist_payload(tag: str, seq: int) -> bytes:
    """A valid hoist command whose ``t`` is unique; ``tag`` travels in an extra field."""
    cmd = HoistCommand(HoistMode.VELOCITY, seq=seq, t=float(seq), velocity_m_s=0.01)
    return cmd.to_payload() + pack({"tag": tag})  # second map: the tag survives any decoding


def put_until_received(session: zenoh.Session, key: str, payload: bytes, inbox: Inbox, marker: bytes) -> bool:
    """Re-send (the first put after discovery can be lost) until ``marker`` arrives; bounded."""
    event = inbox.expect(marker)
    deadline = time.monotonic() + DELIVERY_TIMEOUT_S
    while time.monotonic() < deadline:
        session.put(key, payload, congestion_control=BLOCK)
        if event.wait(0.05):
            return True
    return False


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
        for suffix in ("cmd/hoist", "cmd/topdrive", "cmd/reset", "cmd/estop"):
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
        assert router.stop(sig) == 0, "".join(router.log)
        assert any("router stopped" in line for line in router.log)


def test_router_reports_a_bad_config_file(tmp_path: Path) -> None:
    bad = tmp_path / "router.json5"
    bad.write_text('{ mode: "router", no_such_key: 1 }')
    done = subprocess.run([sys.executable, "-m", "gateway.router", "--zenoh-config", str(bad)], cwd=REPO,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 1
    assert done.stderr.startswith("error: ") and "router.json5" in done.stderr


# --- end to end: real gateway and simulated rig behind the secure router ---------------------
@dataclass
class Proc:
    """A child process with its output collected by a thread (no pipe can fill up)."""

    name: str
    proc: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)

    @classmethod
    def start(cls, name: str, argv: list[str]) -> Proc:
        proc = subprocess.Popen(argv, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        child = cls(name, proc)
        threading.Thread(target=child._pump, daemon=True).start()
        return child

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for(self, pattern: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if pattern in line:
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{self.name} never printed {pattern!r}:\n" + "".join(self.lines))

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


class RigWatch:
    """A telemetry-identity reader of ``meas`` and ``state/gateway`` (the read-only role)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.meas: Measurement | None = None
        self.state: dict | None = None

    def on_meas(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.meas = Measurement.from_payload(sample.payload.to_bytes())

    def on_state(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.state = telemetry(sample.payload.to_bytes())

    def wait(self, what: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if what():
                    return True
            time.sleep(0.02)
        return False

    def accepted_unlocked(self) -> int:
        """Commands the gateway accepted (call with ``lock`` held, as :meth:`wait` does)."""
        assert self.state is not None
        return sum(self.state["counters"]["commands_accepted"].values())

    def accepted(self) -> int:
        with self.lock:
            return self.accepted_unlocked()

    def handled(self) -> int:
        """Commands the gateway saw at all (accepted or rejected)."""
        with self.lock:
            assert self.state is not None
            return self.accepted_unlocked() + int(self.state["counters"]["commands_rejected_total"])

    def settle(self, timeout_s: float = 15.0) -> None:
        """Wait until the rig is at rest (no hoist motion, gateway not ACTIVE: an earlier command
        has timed out) and two fresh ``state/gateway`` snapshots include all earlier traffic."""
        def at_rest() -> bool:  # IDLE, or a safe stop (halt, lift off, spin down) that is DONE
            assert self.state is not None and self.meas is not None
            finished = self.state["state"] == "IDLE" or self.state["phase"] == "DONE"
            return finished and abs(self.meas.hoist_vel_m_s) < 1e-4
        assert self.wait(at_rest, timeout_s), self.state
        with self.lock:
            assert self.state is not None
            seq0 = int(self.state["seq"])
        assert self.wait(lambda: self.state is not None and int(self.state["seq"]) >= seq0 + 2, timeout_s)
        assert self.wait(at_rest, timeout_s), self.state

    def block_pos_m(self) -> float:
        with self.lock:
            assert self.meas is not None
            return self.meas.block_pos_m

    def rig_time_s(self) -> float:
        with self.lock:
            assert self.meas is not None
            return self.meas.t


@dataclass
class LiveRig:
    rig: SecureRig
    watch: RigWatch
    gateway: Proc
    simrig: Proc


@pytest.fixture(scope="module")
def live_rig(secure_rig: SecureRig) -> Iterator[LiveRig]:
    """simrig (python-can-remote on 127.0.0.1) + the real gateway with the gateway identity."""
    simrig = Proc.start("simrig", [sys.executable, "-m", "simrig", "run", "--serve-can", "127.0.0.1:0"])
    gateway: Proc | None = None
    try:
        line = simrig.wait_for("ws://", 20.0)
        url = next(word for word in line.split() if word.startswith("ws://"))
        gateway = Proc.start("gateway", [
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
    assert abs(watch.block_pos_m() - pos0) < 1e-3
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


#: Wall time the real controller process runs in the end-to-end test, s.
CONTROLLER_RUN_S = 6.0


def run_controller(rig: SecureRig, identity: str) -> subprocess.CompletedProcess[str]:
    """The real ``python -m controller run`` with ``identity``'s secure config; bounded."""
    return subprocess.run(
        [sys.executable, "-m", "controller", "run", "--rig-id", rig.keys.rig_id, "--zenoh-config",
         str(rig.configs / f"{identity}.json5"), "-e", rig.endpoint, "--duration", str(CONTROLLER_RUN_S)],
        cwd=REPO, capture_output=True, text=True, timeout=CONTROLLER_RUN_S + 30,
    )


@pytest.mark.timeout(120)
def test_e2e_real_controller_moves_the_rig_only_with_its_identity(live_rig: LiveRig) -> None:
    """The real controller program, once with the telemetry identity (it gets in, but neither its
    tare nor any command reaches the gateway), once with its own (it tags bottom: the hoist moves)."""
    watch = live_rig.watch
    watch.settle()
    handled0, pos0 = watch.handled(), watch.block_pos_m()
    impostor = run_controller(live_rig.rig, "telemetry")
    assert "controller finished" in impostor.stderr and "Traceback" not in impostor.stderr, impostor.stderr[-2000:]
    watch.settle()
    assert watch.handled() == handled0, watch.state
    assert abs(watch.block_pos_m() - pos0) < 1e-3
    accepted0, pos1 = watch.accepted(), watch.block_pos_m()
    real = run_controller(live_rig.rig, "controller")
    assert "controller finished" in real.stderr and "Traceback" not in real.stderr, real.stderr[-2000:]
    assert watch.wait(lambda: watch.accepted_unlocked() > accepted0 + 50, 5.0), watch.state
    assert watch.block_pos_m() - pos1 > 2e-3, (pos1, watch.meas)
