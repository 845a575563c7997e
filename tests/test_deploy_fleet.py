"""deploy/ for a fleet: make-fleet-certs.sh (one fleet CA, CN <identity>.<site>), render_fleet.py
(rig routers + control-room router + the read-only control identity) and the fleet ACL's
structure. The fleet running across namespaces is tests/network/test_secure_fleet.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from tests.test_deploy import _acl, _grants, openssl, run

pytestmark = pytest.mark.timeout(60)

REPO = Path(__file__).resolve().parents[1]
FLEET_SCRIPT = REPO / "deploy" / "tls" / "make-fleet-certs.sh"
RENDER_FLEET = REPO / "deploy" / "zenoh" / "render_fleet.py"
RIG_IDENTITIES = ("router", "gateway", "controller", "operator", "telemetry")
RIGS = {"rigA": "tls/10.9.1.1:7447", "rigB": "tls/10.9.2.1:7447"}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fleet") / "fleet"
    done = run(["bash", str(FLEET_SCRIPT), str(out), "--control", "IP:10.9.3.1,DNS:control.test",
                "--rig", "rigA=IP:10.9.1.1", "--rig", "rigB=IP:10.9.2.1"])
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def rendered(fleet: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fleet-zenoh")
    done = run([sys.executable, str(RENDER_FLEET), "--fleet-dir", str(fleet), "--out-dir", str(out),
                *[a for rig, ep in RIGS.items() for a in ("--rig", f"{rig}={ep}")],
                "--control-listen", "tls/10.9.3.1:7447"])
    assert done.returncode == 0, done.stderr
    return out


def _subject(pem: Path) -> str:
    return openssl("x509", "-in", str(pem), "-noout", "-subject", "-nameopt", "RFC2253")


def test_one_fleet_ca_signs_every_identity_with_a_site_qualified_name(fleet: Path) -> None:
    for rig in RIGS:
        assert not (fleet / rig / "ca.key").exists()  # the fleet CA's key stays in FLEETDIR only
        assert (fleet / rig / "ca.pem").read_bytes() == (fleet / "ca.pem").read_bytes()
        for identity in RIG_IDENTITIES:
            pem = fleet / rig / f"{identity}.pem"
            openssl("verify", "-CAfile", str(fleet / "ca.pem"), str(pem))
            assert f"CN={identity}.{rig}" in _subject(pem)
    assert "CN=control.fleet" in _subject(fleet / "fleet" / "control.pem")
    assert "IP Address:10.9.2.1" in openssl("x509", "-in", str(fleet / "rigB" / "router.pem"), "-noout", "-text")
    # Each rig's dictionary holds its own identities and the control identity, nobody else's.
    control_pw = (fleet / "fleet" / "control.password").read_text()
    users = dict(line.split(":", 1) for line in (fleet / "rigA" / "usrpwd.txt").read_text().splitlines())
    assert users == {**{i: (fleet / "rigA" / f"{i}.password").read_text() for i in RIG_IDENTITIES},
                     "control": control_pw}
    assert users["controller"] != (fleet / "rigB" / "controller.password").read_text()


def test_fleet_script_rejects_bad_arguments(tmp_path: Path) -> None:
    for args in (["--rig", "fleet=IP:1.2.3.4"], [], ["--rig", "bad/id"], ["--nope", "x"]):
        done = run(["bash", str(FLEET_SCRIPT), str(tmp_path / "f"), "--control", "IP:10.0.0.1", *args])
        assert done.returncode != 0 and "error" in done.stderr, (args, done.stderr)


def test_rendered_fleet_configs_are_valid_and_wired(rendered: Path, fleet: Path) -> None:
    for path in rendered.glob("*/*.json5"):
        zenoh.Config.from_file(str(path))
        assert path.stat().st_mode & 0o077 == 0
    control = zenoh.Config.from_file(str(rendered / "fleet" / "router.json5"))
    assert json.loads(control.get_json("connect/endpoints")) == list(RIGS.values())
    tls = json.loads(control.get_json("transport/link/tls"))
    assert Path(tls["connect_certificate"]) == fleet / "fleet" / "control.pem" and tls["enable_mtls"]
    usrpwd = json.loads(control.get_json("transport/auth/usrpwd"))
    assert usrpwd["user"] == "control" and usrpwd["password"] == (fleet / "fleet" / "control.password").read_text()
    rig = zenoh.Config.from_file(str(rendered / "rigB" / "router.json5"))
    assert json.loads(rig.get_json("listen/endpoints")) == ["tls/10.9.2.1:7447", "tls/127.0.0.1:7447"]
    gw = zenoh.Config.from_file(str(rendered / "rigB" / "gateway.json5"))
    assert json.loads(gw.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]


def test_fleet_acl_keeps_the_control_room_read_only(rendered: Path) -> None:
    acl = _acl(zenoh.Config.from_file(str(rendered / "rigB" / "router.json5")))
    assert acl["default_permission"] == "deny" and all(r["permission"] == "allow" for r in acl["rules"])
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["controller"]["cert_common_names"] == ["controller.rigB"]
    control = subjects["control"]
    assert (control["cert_common_names"], control["usernames"]) == (["control.fleet"], ["control"])
    for key in ("rig/rigB/cmd/hoist", "rig/rigB/cmd/program", "rig/rigB/cmd/estop", "rig/rigB/cmd/reset",
                "rig/rigB/meas", "rig/rigB/alive/controller", "rig/rigA/cmd/hoist"):
        for message in ("put", "delete", "liveliness_token", "declare_queryable", "reply"):
            assert not _grants(acl, "control", message, "ingress", key), (message, key)
    assert not _grants(acl, "control", "query", "ingress", "rig/rigB/tare")
    assert _grants(acl, "control", "declare_subscriber", "ingress", "rig/*/meas")
    assert _grants(acl, "control", "query", "ingress", "rig/rigB/meas/@adv/pub/x/1/_")
    assert _grants(acl, "control", "put", "egress", "rig/rigB/meas")
    assert not _grants(acl, "control", "put", "egress", "rig/rigA/meas")
    # This rig's controller commands this rig, never another.
    assert _grants(acl, "controller", "put", "ingress", "rig/rigB/cmd/hoist")
    assert not _grants(acl, "controller", "put", "ingress", "rig/rigA/cmd/hoist")


def test_render_fleet_reports_bad_input_in_one_line(fleet: Path, tmp_path: Path) -> None:
    for args in (["--rig", "fleet=tls/10.0.0.1:7447"], ["--rig", "rigA=tcp/10.0.0.1:7447"], []):
        done = subprocess.run([sys.executable, str(RENDER_FLEET), "--fleet-dir", str(fleet), "--out-dir",
                               str(tmp_path / "o"), "--control-listen", "tls/10.0.0.2:7447", *args],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and done.stderr.startswith("error: ") and "Traceback" not in done.stderr, (
            args, done.stderr)
