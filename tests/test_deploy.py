"""deploy/: the cert script, the config renderer and templates, the shipped configs, the CAN
scripts, the systemd units, install.sh, and the router's systemd notify/watchdog protocol."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from gateway.router import SystemdNotifier, watchdog_interval_s
from tests.conftest import free_port
from tests.secure_rig import load_renderer

pytestmark = pytest.mark.timeout(60)

REPO = Path(__file__).resolve().parents[1]
DEPLOY = REPO / "deploy"
CERT_SCRIPT = DEPLOY / "tls" / "make-rig-certs.sh"
IDENTITIES = ("router", "gateway", "controller", "operator", "telemetry")
SERVICES = ("rigbus-router.service", "rigbus-gateway.service", "rigbus-controller.service")


renderer = load_renderer()


def run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, **kw)  # type: ignore[call-overload]


def openssl(*args: str) -> str:
    done = run(["openssl", *args])
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs") / "tls"
    done = run(["bash", str(CERT_SCRIPT), "rigT", str(out), "DNS:rig-edge.test", "IP:10.1.2.3"])
    assert done.returncode == 0, done.stderr
    return out


# --- make-rig-certs.sh -------------------------------------------------------------------
@pytest.mark.parametrize("identity", IDENTITIES)
def test_identity_certificate_is_signed_by_the_rig_ca_with_its_name(secrets: Path, identity: str) -> None:
    openssl("verify", "-CAfile", str(secrets / "ca.pem"), str(secrets / f"{identity}.pem"))
    text = openssl("x509", "-in", str(secrets / f"{identity}.pem"), "-noout", "-subject", "-ext",
                   "subjectAltName,extendedKeyUsage,basicConstraints")
    assert re.search(rf"subject=.*CN ?= ?{identity}\b", text)
    for san in (f"DNS:{identity}", "DNS:localhost", "IP Address:127.0.0.1", "DNS:rig-edge.test", "IP Address:10.1.2.3"):
        assert san in text
    assert "TLS Web Server Authentication" in text and "TLS Web Client Authentication" in text
    assert "CA:FALSE" in text
    # The leaf key matches the leaf certificate.
    cert_pub = openssl("x509", "-in", str(secrets / f"{identity}.pem"), "-noout", "-pubkey")
    key_pub = openssl("pkey", "-in", str(secrets / f"{identity}.key"), "-pubout")
    assert cert_pub == key_pub


def test_secrets_are_private_and_dictionary_matches_passwords(secrets: Path) -> None:
    assert (secrets.stat().st_mode & 0o777) == 0o700
    for path in [*secrets.glob("*.key"), *secrets.glob("*.password"), secrets / "usrpwd.txt"]:
        assert (path.stat().st_mode & 0o077) == 0, path
    lines = (secrets / "usrpwd.txt").read_text().splitlines()
    expected = [f"{i}:{(secrets / f'{i}.password').read_text()}" for i in IDENTITIES]
    assert lines == expected
    passwords = {(secrets / f"{i}.password").read_text() for i in IDENTITIES}
    assert len(passwords) == len(IDENTITIES) and all(len(p) >= 20 and ":" not in p for p in passwords)


def test_rerunning_the_cert_script_keeps_existing_identities(secrets: Path, tmp_path: Path) -> None:
    copy = tmp_path / "tls"
    shutil.copytree(secrets, copy)
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    (copy / "telemetry.pem").unlink()
    (copy / "telemetry.key").unlink()
    done = run(["bash", str(CERT_SCRIPT), "rigT", str(copy)])
    assert done.returncode == 0, done.stderr
    after = {p.name: p.read_bytes() for p in copy.iterdir()}
    assert after.keys() == before.keys()
    changed = {name for name in after if after[name] != before[name]}
    assert changed == {"telemetry.pem", "telemetry.key"}  # only the rotated identity is new
    openssl("verify", "-CAfile", str(copy / "ca.pem"), str(copy / "telemetry.pem"))


@pytest.mark.parametrize("args", [["bad id"], ["rig/1"], ["ok", "DNS:bad host"], ["ok", "URI:x"], []])
def test_cert_script_rejects_bad_arguments(tmp_path: Path, args: list[str]) -> None:
    argv = [args[0], str(tmp_path / "out"), *args[1:]] if args else []
    done = run(["bash", str(CERT_SCRIPT), *argv])
    assert done.returncode == 2
    assert not (tmp_path / "out" / "ca.pem").exists()


# --- templates and renderer --------------------------------------------------------------
def _rendered(secrets: Path, tmp_path: Path, **kw: object) -> dict[str, zenoh.Config]:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    dep = renderer.RigDeployment(rig_id="rigT", secrets_dir=secrets, router_listen=[endpoint],
                                 router_connect=[endpoint], **kw)
    renderer.write_all(dep, tmp_path)
    return {p.stem: zenoh.Config.from_file(str(p)) for p in tmp_path.glob("*.json5")}


def test_rendered_configs_are_valid_zenoh_configs(secrets: Path, tmp_path: Path) -> None:
    confs = _rendered(secrets, tmp_path)
    assert set(confs) == set(IDENTITIES)
    for name, conf in confs.items():
        assert json.loads(conf.get_json("mode")) == ("router" if name == "router" else "client")
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
        assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
        assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
        tls = json.loads(conf.get_json("transport/link/tls"))
        assert tls["enable_mtls"] is True and Path(tls["root_ca_certificate"]) == secrets / "ca.pem"
        assert (tmp_path / f"{name}.json5").stat().st_mode & 0o077 == 0
    for identity in ("gateway", "controller", "operator", "telemetry"):
        usrpwd = json.loads(confs[identity].get_json("transport/auth/usrpwd"))
        assert usrpwd["user"] == identity
        assert usrpwd["password"] == (secrets / f"{identity}.password").read_text()
        tls = json.loads(confs[identity].get_json("transport/link/tls"))
        assert tls["verify_name_on_connect"] is True
        assert Path(tls["connect_certificate"]) == secrets / f"{identity}.pem"


def _acl(conf: zenoh.Config) -> dict:
    return json.loads(conf.get_json("access_control"))


def _grants(acl: dict, subject: str, message: str, flow: str, key: str) -> bool:
    """Whether ``subject``'s policies allow ``message`` on a key expression intersecting ``key``."""
    rules = {r["id"]: r for r in acl["rules"]}
    for policy in acl["policies"]:
        if subject not in policy["subjects"]:
            continue
        for rule_id in policy["rules"]:
            rule = rules[rule_id]
            if (rule["permission"] == "allow" and message in rule["messages"] and flow in rule["flows"]
                    and any(zenoh.KeyExpr(k).intersects(zenoh.KeyExpr(key)) for k in rule["key_exprs"])):
                return True
    return False


def test_router_acl_lets_only_the_controller_put_commands(secrets: Path, tmp_path: Path) -> None:
    acl = _acl(_rendered(secrets, tmp_path)["router"])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in acl["rules"])  # deny-by-default, allow-lists only
    subjects = {s["id"]: s for s in acl["subjects"]}
    for identity in ("gateway", "controller", "operator", "telemetry"):
        assert subjects[identity]["cert_common_names"] == [identity]
        assert subjects[identity]["usernames"] == [identity]
    cmd = "rig/rigT/cmd/**"
    assert not _grants(acl, "gateway", "put", "ingress", cmd)
    assert not _grants(acl, "telemetry", "put", "ingress", cmd)
    # Drives: the controller only. The program's start/stop: the operator only. E-stop and reset: both.
    for suffix, writers in (("hoist", {"controller"}), ("topdrive", {"controller"}), ("program", {"operator"}),
                            ("estop", {"controller", "operator"}), ("reset", {"controller", "operator"})):
        granted = {i for i in ("gateway", "controller", "operator", "telemetry")
                   if _grants(acl, i, "put", "ingress", f"rig/rigT/cmd/{suffix}")}
        assert granted == writers, suffix
    for message, key in (("query", "rig/rigT/tare"), ("liveliness_token", "rig/rigT/**"),
                         ("put", "rig/rigT/state/**"), ("put", "rig/rigT/meas"), ("delete", "rig/rigT/**")):
        assert not _grants(acl, "operator", message, "ingress", key), (message, key)
    assert _grants(acl, "operator", "declare_subscriber", "ingress", "rig/rigT/state/controller")
    assert not _grants(acl, "telemetry", "delete", "ingress", "rig/rigT/**")
    assert not _grants(acl, "telemetry", "query", "ingress", "rig/rigT/tare")
    assert not _grants(acl, "telemetry", "liveliness_token", "ingress", "rig/rigT/**")
    assert _grants(acl, "telemetry", "declare_subscriber", "ingress", "rig/rigT/**")
    # Another rig's keys are out of every identity's reach.
    for identity in ("gateway", "controller", "operator", "telemetry"):
        assert not _grants(acl, identity, "declare_subscriber", "ingress", "rig/other/**")


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rig_id": 'x", evil: "'}, "rig id"),
        ({"rig_id": "a/b"}, "rig id"),
        ({"router_listen": ["tcp/0.0.0.0:7447"]}, "TLS only"),
        ({"router_connect": ['tls/host:7447"]']}, "TLS only"),
        ({"connect_for": {"intruder": ["tls/h:1"]}}, "unknown identities"),
    ],
)
def test_renderer_rejects_unsafe_values(tmp_path: Path, kw: dict, match: str) -> None:
    args = {"rig_id": "rigT", "secrets_dir": tmp_path, **kw}
    with pytest.raises(renderer.RenderError, match=match):
        renderer.RigDeployment(**args)


def test_renderer_json_encodes_paths(tmp_path: Path) -> None:
    odd = tmp_path / 'dir with "quotes", and // comment'
    dep = renderer.RigDeployment(rig_id="rigT", secrets_dir=odd, with_passwords=False)
    text = renderer.render_client(dep, "controller")
    conf = zenoh.Config.from_json5(text)
    assert json.loads(conf.get_json("transport/link/tls/connect_certificate")) == str(odd / "controller.pem")


def test_renderer_cli_reports_missing_passwords(tmp_path: Path) -> None:
    done = run([sys.executable, str(DEPLOY / "zenoh" / "render_configs.py"), "--rig-id", "rigT",
                "--secrets-dir", str(tmp_path / "none"), "--out-dir", str(tmp_path / "out")])
    assert done.returncode == 2
    assert done.stderr.startswith("error: cannot read the password of")


def test_shipped_rig_configs_are_the_rendered_templates() -> None:
    """deploy/rig/zenoh/*.json5 are regenerated, never hand-edited (the command is in docs/deploy.md)."""
    dep = renderer.RigDeployment(
        rig_id="rig1", secrets_dir=Path("/etc/rigbus/tls"), router_listen=["tls/0.0.0.0:7447"],
        router_connect=["tls/localhost:7447"],
        connect_for={"telemetry": ["tls/rig-edge.local:7447"], "operator": ["tls/rig-edge.local:7447"]},
        with_passwords=False,
    )
    for name, text in renderer.render_all(dep).items():
        assert (DEPLOY / "rig" / "zenoh" / name).read_text() == text, name
    assert "CHANGE-ME" in (DEPLOY / "rig" / "zenoh" / "controller.json5").read_text()


def test_desk_config_is_loopback_peer_without_scouting() -> None:
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "desk.json5"))
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    endpoints = json.loads(conf.get_json("connect/endpoints")) + json.loads(conf.get_json("listen/endpoints"))
    assert endpoints and all(e.startswith("tcp/127.0.0.1:") for e in endpoints)


# --- CAN scripts -------------------------------------------------------------------------
CAN_SCRIPTS = sorted((DEPLOY / "can").glob("*.sh"))


@pytest.mark.parametrize("script", [*CAN_SCRIPTS, CERT_SCRIPT, DEPLOY / "install.sh"], ids=lambda p: p.name)
def test_shell_scripts_parse_and_are_executable(script: Path) -> None:
    assert run(["bash", "-n", str(script)]).returncode == 0
    assert os.access(script, os.X_OK)
    assert script.read_text().startswith("#!/usr/bin/env bash\n")
    assert "set -euo pipefail" in script.read_text()
    if shutil.which("shellcheck"):
        done = run(["shellcheck", "-x", str(script)])
        assert done.returncode == 0, done.stdout


def test_setup_can_dry_run_configures_bitrate_restart_and_queue() -> None:
    done = run(["bash", str(DEPLOY / "can" / "setup-can.sh"), "--dry-run"], env={**os.environ, "CAN_BITRATE": ""})
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "ip link set can0 down",
        "ip link set can0 type can bitrate 1000000 restart-ms 100",
        "ip link set can0 txqueuelen 128",
        "ip link set can0 up",
    ]
    env = {**os.environ, "CAN_BITRATE": "500000", "CAN_RESTART_MS": "250", "CAN_TXQUEUELEN": "64"}
    done = run(["bash", str(DEPLOY / "can" / "setup-can.sh"), "--dry-run", "can1"], env=env)
    assert "ip link set can1 type can bitrate 500000 restart-ms 250" in done.stdout
    assert "ip link set can1 txqueuelen 64" in done.stdout


def test_can_env_file_matches_the_script_defaults() -> None:
    env = dict(line.split("=", 1) for line in (DEPLOY / "rig" / "can.env").read_text().splitlines()
               if line and not line.startswith("#"))
    assert env == {"CAN_INTERFACE": "can0", "CAN_BITRATE": "1000000", "CAN_RESTART_MS": "100", "CAN_TXQUEUELEN": "128"}
    link = (DEPLOY / "can" / "80-rigbus-can0.link").read_text()
    assert f"TransmitQueueLength={env['CAN_TXQUEUELEN']}" in link


@pytest.mark.parametrize(
    ("args", "env"),
    [(["bad;iface"], {}), ([], {"CAN_BITRATE": "fast"}), ([], {"CAN_BITRATE": "2000000"}),
     ([], {"CAN_TXQUEUELEN": "-1"}), (["--bogus"], {})],
)
def test_setup_can_rejects_bad_settings(args: list[str], env: dict[str, str]) -> None:
    done = run(["bash", str(DEPLOY / "can" / "setup-can.sh"), "--dry-run", *args], env={**os.environ, **env})
    assert done.returncode == 2
    assert done.stdout == ""


def test_setup_vcan_dry_run_loads_module_and_creates_interface() -> None:
    done = run(["bash", str(DEPLOY / "can" / "setup-vcan.sh"), "--dry-run"])
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "modprobe vcan", "ip link add dev vcan0 type vcan", "ip link set vcan0 txqueuelen 128", "ip link set vcan0 up",
    ]


# --- systemd units -----------------------------------------------------------------------
def _unit(name: str) -> dict[str, list[str]]:
    """``{"Section.Key": [values]}`` of a unit file (systemd allows repeated keys)."""
    result: dict[str, list[str]] = {}
    section = ""
    for raw in (DEPLOY / "systemd" / name).read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        result.setdefault(f"{section}.{key}", []).append(value)
    return result


@pytest.mark.parametrize("name", SERVICES)
def test_service_units_are_hardened_and_restart(name: str) -> None:
    unit = _unit(name)
    assert unit["Service.User"] == ["rigbus"]
    assert unit["Service.Restart"] == ["on-failure"]
    assert "network-online.target" in " ".join(unit["Unit.After"])
    assert unit["Service.NoNewPrivileges"] == ["yes"] and unit["Service.ProtectSystem"] == ["strict"]
    assert unit["Service.CapabilityBoundingSet"] == [""]
    env_file = unit["Service.EnvironmentFile"][0].lstrip("-")
    variable = re.search(r"\$(RIGBUS_\w+_ARGS)", unit["Service.ExecStart"][0])
    assert variable, "flags come from the EnvironmentFile"
    shipped = (DEPLOY / "rig" / Path(env_file).name).read_text()
    assert re.search(rf"^{variable.group(1)}=", shipped, re.M)
    zenoh_config = re.search(r"--zenoh-config (\S+)", unit["Service.ExecStart"][0])
    assert zenoh_config and (DEPLOY / "rig" / "zenoh" / Path(zenoh_config.group(1)).name).exists()


def test_controller_unit_never_starts_a_program_by_itself() -> None:
    """IEC 60204-1 §7.5: a boot, power cut or Restart=on-failure must not start drilling. The unit
    and its shipped EnvironmentFile never pass --start, so the controller waits in WAIT_START for
    an operator's cmd/program start after every (re)start."""
    unit = _unit("rigbus-controller.service")
    env = (DEPLOY / "rig" / "controller.env").read_text()
    args = " ".join(re.findall(r'^RIGBUS_CONTROLLER_ARGS="([^"]*)"', env, re.M))
    assert "--start" not in unit["Service.ExecStart"][0].split() and "--start" not in args.split()
    assert unit["Service.Restart"] == ["on-failure"]  # restarts happen, and each one waits again


def test_gateway_unit_survives_a_can_unplug_and_names_no_interface() -> None:
    """A USB-CAN unplug stops only the CAN unit; the interface is named once, in can.env."""
    unit = _unit("rigbus-gateway.service")
    deps = " ".join(unit.get("Unit.Requires", []) + unit.get("Unit.BindsTo", []) + unit.get("Unit.Requisite", []))
    assert "can" not in deps, "the gateway must not be stopped with the CAN interface"
    assert "can0" not in (DEPLOY / "systemd" / "rigbus-gateway.service").read_text()
    assert "-c ${CAN_INTERFACE}" in unit["Service.ExecStart"][0]
    assert "-/etc/rigbus/can.env" in unit["Service.EnvironmentFile"]
    assert re.search(r"^CAN_INTERFACE=can0$", (DEPLOY / "rig" / "can.env").read_text(), re.M)
    assert "AF_CAN" in unit["Service.RestrictAddressFamilies"][0]
    # $STATE_DIRECTORY is where the gateway persists its e-stop latch (writable under ProtectSystem=strict).
    assert unit["Service.StateDirectory"] == ["rigbus"]
    can = _unit("rigbus-can@.service")
    assert can["Service.CapabilityBoundingSet"] == ["CAP_NET_ADMIN"]
    assert "setup-can.sh %i" in can["Service.ExecStart"][0]
    assert can["Unit.BindsTo"] == ["sys-subsystem-net-devices-%i.device"]
    assert "can0" not in " ".join(_unit("rigbus.target").get("Unit.Wants", []))
    rule = [line for line in (DEPLOY / "can" / "90-rigbus-can.rules").read_text().splitlines()
            if line and not line.startswith("#")]
    assert rule == ['ACTION=="add", SUBSYSTEM=="net", KERNEL=="can[0-9]*", TAG+="systemd", '
                    'ENV{SYSTEMD_WANTS}+="rigbus-can@%k.service"']


def test_setup_can_takes_the_interface_from_can_env() -> None:
    done = run(["bash", str(DEPLOY / "can" / "setup-can.sh"), "--dry-run"],
               env={**os.environ, "CAN_INTERFACE": "can7"})
    assert done.returncode == 0, done.stderr
    assert "ip link set can7 up" in done.stdout


def test_router_unit_uses_notify_and_watchdog() -> None:
    unit = _unit("rigbus-router.service")
    assert unit["Service.Type"] == ["notify"] and unit["Service.WatchdogSec"]
    assert "-m gateway.router" in unit["Service.ExecStart"][0]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify_finds_only_the_missing_install(tmp_path: Path) -> None:
    """systemd's own parser: unknown keys or bad values are reported; only /opt/rigbus is absent here."""
    for unit in (DEPLOY / "systemd").glob("rigbus*"):
        shutil.copy(unit, tmp_path / unit.name)
    names = [*SERVICES, "rigbus-can@can0.service", "rigbus.target"]
    done = run(["systemd-analyze", "verify", "--man=no", *(f"./{n}" for n in names)], cwd=tmp_path)
    problems = [line for line in (done.stdout + done.stderr).splitlines()
                if line and not re.search(r"Command /opt/rigbus/\S+ is not executable", line)]
    assert problems == []


# --- install.sh --------------------------------------------------------------------------
def test_install_stages_units_secrets_and_configs(tmp_path: Path) -> None:
    root = tmp_path / "root"
    argv = ["bash", str(DEPLOY / "install.sh"), "--rig-id", "rigI", "--destdir", str(root), "--no-python",
            "--san", "DNS:rig-edge.test", "--can-interface", "can1"]
    done = run(argv, env={**os.environ, "PYTHON": sys.executable})
    assert done.returncode == 0, done.stderr
    assert re.search(r"^CAN_INTERFACE=can1$", (root / "etc/rigbus/can.env").read_text(), re.M)
    rules = root / "etc/udev/rules.d/90-rigbus-can.rules"
    assert rules.read_text() == (DEPLOY / "can" / "90-rigbus-can.rules").read_text()
    for unit in ("rigbus-router.service", "rigbus-gateway.service", "rigbus-controller.service",
                 "rigbus-can@.service", "rigbus.target"):
        assert (root / "etc/systemd/system" / unit).read_text() == (DEPLOY / "systemd" / unit).read_text()
    assert os.access(root / "opt/rigbus/deploy/can/setup-can.sh", os.X_OK)
    for identity in IDENTITIES:
        openssl("verify", "-CAfile", str(root / "etc/rigbus/tls/ca.pem"), str(root / f"etc/rigbus/tls/{identity}.pem"))
    conf = zenoh.Config.from_file(str(root / "etc/rigbus/zenoh/controller.json5"))
    assert json.loads(conf.get_json("transport/link/tls/connect_certificate")) == "/etc/rigbus/tls/controller.pem"
    password = json.loads(conf.get_json("transport/auth/usrpwd/password"))
    assert password == (root / "etc/rigbus/tls/controller.password").read_text()
    for toml in (DEPLOY / "rig").glob("*.toml"):  # the example site files get this rig's id
        staged = (root / "etc/rigbus" / toml.name).read_text()
        assert re.findall(r'^rig_id = "([^"]*)"', staged, re.M) == ["rigI"], toml.name
    router = json.loads(zenoh.Config.from_file(str(root / "etc/rigbus/zenoh/router.json5")).get_json("access_control"))
    assert router["rules"] and "rig/rigI/cmd/hoist" in json.dumps(router["rules"])
    # Re-running keeps the operator's edits and the rig's secrets.
    (root / "etc/rigbus/gateway.env").write_text("RIGBUS_GATEWAY_ARGS=edited\n")
    before = (root / "etc/rigbus/tls/controller.key").read_bytes()
    done = run(argv, env={**os.environ, "PYTHON": sys.executable})
    assert done.returncode == 0, done.stderr
    assert (root / "etc/rigbus/gateway.env").read_text() == "RIGBUS_GATEWAY_ARGS=edited\n"
    assert (root / "etc/rigbus/tls/controller.key").read_bytes() == before


def test_install_states_what_it_needs(tmp_path: Path) -> None:
    """A missing prerequisite is one error line naming what to install, before anything is written."""
    fake_bin = tmp_path / "bin"
    fake_bin.mkdir()
    for tool in ("bash", "install", "sed", "mktemp", "id", "dirname", "basename"):
        (fake_bin / tool).symlink_to(shutil.which(tool))
    root = tmp_path / "root"
    done = run(["bash", str(DEPLOY / "install.sh"), "--rig-id", "rigI", "--destdir", str(root), "--no-python"],
               env={"PATH": str(fake_bin), "PYTHON": sys.executable})
    assert done.returncode == 2 and done.stderr.strip() == "error: openssl is not installed (apt-get install openssl)"
    assert not root.exists()
    bad = run(["bash", str(DEPLOY / "install.sh"), "--rig-id", "rigI", "--destdir", str(root), "--no-python",
               "--can-interface", "can 0; rm"], env={**os.environ, "PYTHON": sys.executable})
    assert bad.returncode == 2 and bad.stderr.startswith("error: CAN interface name")


# --- router: systemd notify protocol -----------------------------------------------------
def test_watchdog_interval_is_half_of_watchdog_usec() -> None:
    assert watchdog_interval_s({"WATCHDOG_USEC": "10000000"}) == 5.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "1"}) is None  # not for us
    assert watchdog_interval_s({}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "junk"}) is None


def test_notifier_without_socket_is_a_no_op() -> None:
    notifier = SystemdNotifier(address="")
    assert not notifier.enabled
    notifier.notify("READY=1")  # must not raise


def test_router_notifies_ready_watchdog_and_stopping(tmp_path: Path) -> None:
    sock_path = tmp_path / "notify.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(sock_path))
        sock.settimeout(20.0)
        env = {**os.environ, "NOTIFY_SOCKET": str(sock_path), "WATCHDOG_USEC": "200000"}
        env.pop("WATCHDOG_PID", None)
        proc = subprocess.Popen(
            [sys.executable, "-m", "gateway.router", "--listen", f"tcp/127.0.0.1:{free_port()}"],
            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
        try:
            messages = [sock.recv(4096).decode() for _ in range(3)]
            assert messages[0].startswith("READY=1")
            assert messages[1:] == ["WATCHDOG=1", "WATCHDOG=1"]  # every WATCHDOG_USEC/2
            proc.send_signal(signal.SIGTERM)
            while (message := sock.recv(4096).decode()) == "WATCHDOG=1":
                pass
            assert message == "STOPPING=1"
            assert proc.wait(10) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
            if proc.stderr:
                proc.stderr.close()


@pytest.mark.parametrize("name", SERVICES)
def test_unit_command_lines_match_the_clis(name: str) -> None:
    """Every option the unit and its shipped EnvironmentFile pass exists in the program's --help."""
    unit = _unit(name)
    exec_start = unit["Service.ExecStart"][0].split()
    assert exec_start[:2] == ["/opt/rigbus/venv/bin/python", "-m"]
    argv = [a for a in exec_start[2:] if not a.startswith("$")]
    program = [a for a in argv if not a.startswith("-") and not a.startswith("/")][:2]
    if program[0] == "gateway.router":
        program = program[:1]
    env_text = (DEPLOY / "rig" / Path(unit["Service.EnvironmentFile"][0].lstrip("-")).name).read_text()
    env_args = " ".join(re.findall(r'^RIGBUS_\w+_ARGS="([^"]*)"', env_text, re.M)).split()
    done = run([sys.executable, "-m", *program, "--help"], cwd=REPO)
    assert done.returncode == 0, done.stderr
    for option in [a for a in [*argv, *env_args] if a.startswith("-") and a != "-m"]:
        assert re.search(rf"(^|[\s,\[]){re.escape(option)}\b", done.stdout), f"{option} not in {program} --help"


def test_every_contract_key_has_a_writer_in_the_acl(secrets: Path, tmp_path: Path) -> None:
    """A key added to gateway/contract/keys.py without a rule in the router template would be silently
    dropped on a secure rig: each concrete key must be writable (put, served or a token) by someone."""
    from gateway.contract.keys import RigKeys

    acl = _acl(_rendered(secrets, tmp_path)["router"])
    keys = RigKeys("rigT")
    concrete = {name: getattr(keys, name) for name in dir(RigKeys)
                if isinstance(getattr(RigKeys, name), property) and "*" not in getattr(keys, name)
                and name != "root"}
    assert len(concrete) >= 10
    for name, key in concrete.items():
        writers = [identity for identity in ("gateway", "controller", "operator")
                   for message in ("put", "declare_queryable", "liveliness_token")
                   if _grants(acl, identity, message, "ingress", key)]
        assert writers, f"no identity may write {name} ({key})"
        assert not _grants(acl, "telemetry", "put", "ingress", key)
