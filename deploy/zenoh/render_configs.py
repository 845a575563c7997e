#!/usr/bin/env python3
"""Render the secure Zenoh configs of one rig from ``deploy/zenoh/templates``.

Usage (on the rig edge computer, after ``deploy/tls/make-rig-certs.sh``)::

    python3 deploy/zenoh/render_configs.py --rig-id rig1 --secrets-dir /etc/rigbus/tls \\
        --out-dir /etc/rigbus/zenoh --router-listen tls/0.0.0.0:7447 \\
        --router-connect tls/localhost:7447 --connect-for telemetry=tls/rig-edge.local:7447

writes ``router.json5``, ``gateway.json5``, ``controller.json5``, ``operator.json5`` and
``telemetry.json5``. Every
placeholder is substituted with a JSON-encoded value (paths, endpoints, passwords), so no value
can break out of its string; the rig id is validated as one key chunk before it is substituted
into key expressions. Standard library only: an operator can run it with the system python3.
The tests render the same templates for loopback ports and temporary certificate directories.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import string
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

logger = logging.getLogger(__name__)

TEMPLATE_DIR = Path(__file__).resolve().parent / "templates"
#: The client identities (one client config each); the router is the fifth identity.
CLIENT_IDENTITIES = ("gateway", "controller", "operator", "telemetry")
#: Password written into configs rendered without secrets (the shipped examples).
PLACEHOLDER_PASSWORD = "CHANGE-ME-run-make-rig-certs"
# Same rule as gateway.contract.keys.validate_rig_id (this script must not import the package).
_RIG_ID_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
_ENDPOINT_RE = re.compile(r"^tls/[A-Za-z0-9.\-_\[\]:]+:\d{1,5}$")


class RenderError(ValueError):
    """A rig id, endpoint or secrets directory that cannot be rendered into a config."""


@dataclass
class RigDeployment:
    """What differs between rigs: id, where the secrets live, where the router listens."""

    rig_id: str
    secrets_dir: Path
    router_listen: Sequence[str] = ("tls/0.0.0.0:7447",)
    router_connect: Sequence[str] = ("tls/localhost:7447",)
    #: Per-identity override of ``router_connect`` (e.g. telemetry readers on another host).
    connect_for: Mapping[str, Sequence[str]] = field(default_factory=dict)
    #: Read ``<identity>.password`` from ``secrets_dir``; False writes a placeholder.
    with_passwords: bool = True
    #: Where the services will find the secrets at run time, if not ``secrets_dir`` (installing
    #: into a staging root reads ``<root>/etc/rigbus/tls`` but must name ``/etc/rigbus/tls``).
    runtime_secrets_dir: Path | None = None
    #: A rig of a fleet (``make-fleet-certs.sh``): certificate CNs are ``<identity>.<rig id>`` and
    #: the router admits the read-only ``control`` identity of the control room's router.
    fleet: bool = False

    def __post_init__(self) -> None:
        if not _RIG_ID_RE.match(self.rig_id):
            raise RenderError(f"rig id {self.rig_id!r} must be 1-64 characters of [A-Za-z0-9_-]")
        for endpoint in [*self.router_listen, *self.router_connect,
                         *(e for eps in self.connect_for.values() for e in eps)]:
            if not _ENDPOINT_RE.match(endpoint):
                raise RenderError(f"endpoint {endpoint!r} must be tls/<host>:<port> (secure configs are TLS only)")
        unknown = set(self.connect_for) - set(CLIENT_IDENTITIES)
        if unknown:
            raise RenderError(f"--connect-for names unknown identities {sorted(unknown)}; known: {CLIENT_IDENTITIES}")


def _template(name: str) -> string.Template:
    return string.Template((TEMPLATE_DIR / name).read_text(encoding="utf-8"))


def _password(dep: RigDeployment, identity: str) -> str:
    if not dep.with_passwords:
        return PLACEHOLDER_PASSWORD
    path = dep.secrets_dir / f"{identity}.password"
    try:
        password = path.read_text(encoding="utf-8").strip()
    except OSError as e:
        raise RenderError(f"cannot read the password of {identity} from {path}: {e}") from e
    if not password or ":" in password:
        raise RenderError(f"password file {path} must hold one non-empty password without ':'")
    return password


def _secret_path(dep: RigDeployment, name: str) -> str:
    return json.dumps(str((dep.runtime_secrets_dir or dep.secrets_dir) / name))


def cert_common_name(dep: RigDeployment, identity: str) -> str:
    """The CN the router's ACL expects on ``identity``'s certificate (as make-rig-certs.sh issues it)."""
    return f"{identity}.{dep.rig_id}" if dep.fleet else identity


def _fleet_acl(dep: RigDeployment) -> dict[str, str]:
    """The rule, subject and policy text that a fleet rig's router adds (empty for a lone rig)."""
    if not dep.fleet:
        return {"FLEET_RULES": "", "FLEET_SUBJECTS": "", "FLEET_POLICIES": ""}
    text = _template("router-fleet-acl.json5.in").substitute(RIG_ID=dep.rig_id)
    rules, rest = text.split("@@SUBJECTS@@\n")
    subjects, policies = rest.split("@@POLICIES@@\n")
    return {"FLEET_RULES": rules.rstrip("\n"), "FLEET_SUBJECTS": "\n" + subjects.rstrip("\n"),
            "FLEET_POLICIES": "\n" + policies.rstrip("\n")}


def render_router(dep: RigDeployment) -> str:
    """The router's json5 text."""
    return _template("router.json5.in").substitute(
        RIG_ID=dep.rig_id,
        **{f"CN_{i.upper()}": json.dumps([cert_common_name(dep, i)]) for i in CLIENT_IDENTITIES},
        **_fleet_acl(dep),
        ROUTER_LISTEN=json.dumps(list(dep.router_listen)),
        CA_PEM=_secret_path(dep, "ca.pem"),
        ROUTER_PEM=_secret_path(dep, "router.pem"),
        ROUTER_KEY=_secret_path(dep, "router.key"),
        USRPWD_FILE=_secret_path(dep, "usrpwd.txt"),
    )


def render_client(dep: RigDeployment, identity: str) -> str:
    """The json5 text of client ``identity`` (gateway, controller, operator or telemetry)."""
    if identity not in CLIENT_IDENTITIES:
        raise RenderError(f"identity {identity!r} is not one of {CLIENT_IDENTITIES}")
    return render_identity_client(dep, identity)


def render_identity_client(dep: RigDeployment, identity: str) -> str:
    """Client config of any identity with ``<identity>.{pem,key,password}`` in the secrets dir."""
    return _template("client.json5.in").substitute(
        RIG_ID=dep.rig_id,
        IDENTITY=identity,
        ROUTER_CONNECT=json.dumps(list(dep.connect_for.get(identity, dep.router_connect))),
        CA_PEM=_secret_path(dep, "ca.pem"),
        CERT_PEM=_secret_path(dep, f"{identity}.pem"),
        KEY_PEM=_secret_path(dep, f"{identity}.key"),
        USER=json.dumps(identity),
        PASSWORD=json.dumps(_password(dep, identity)),
    )


def render_all(dep: RigDeployment) -> dict[str, str]:
    """``{file name: json5 text}`` for the router and every client identity."""
    files = {"router.json5": render_router(dep)}
    for identity in CLIENT_IDENTITIES:
        files[f"{identity}.json5"] = render_client(dep, identity)
    return files


def write_all(dep: RigDeployment, out_dir: Path) -> list[Path]:
    """Render and write every config into ``out_dir`` (files 0600: clients hold passwords)."""
    return write_files(render_all(dep), out_dir)


def write_files(files: Mapping[str, str], out_dir: Path) -> list[Path]:
    """Write ``{file name: text}`` into ``out_dir``, each file 0600."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in files.items():
        path = out_dir / name
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(path, 0o600)
        written.append(path)
        logger.info("wrote %s", path)
    return written


def _parse_connect_for(items: Sequence[str]) -> dict[str, list[str]]:
    result: dict[str, list[str]] = {}
    for item in items:
        identity, sep, endpoint = item.partition("=")
        if not sep:
            raise RenderError(f"--connect-for {item!r} must look like IDENTITY=ENDPOINT")
        result.setdefault(identity, []).append(endpoint)
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig-id", required=True)
    parser.add_argument("--secrets-dir", required=True, type=Path,
                        help="directory written by make-rig-certs.sh (paths are put into the configs as given)")
    parser.add_argument("--runtime-secrets-dir", type=Path, default=None,
                        help="secrets directory as the services see it, if not --secrets-dir")
    parser.add_argument("--out-dir", required=True, type=Path)
    parser.add_argument("--router-listen", action="append", default=[], metavar="ENDPOINT",
                        help="router listen endpoint (repeatable; default tls/0.0.0.0:7447)")
    parser.add_argument("--router-connect", action="append", default=[], metavar="ENDPOINT",
                        help="endpoint the clients connect to (repeatable; default tls/localhost:7447)")
    parser.add_argument("--connect-for", action="append", default=[], metavar="IDENTITY=ENDPOINT",
                        help="per-identity connect endpoint, e.g. telemetry=tls/rig-edge.local:7447")
    parser.add_argument("--no-passwords", action="store_true",
                        help=f"write the placeholder password {PLACEHOLDER_PASSWORD!r} (for examples)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        dep = RigDeployment(
            rig_id=args.rig_id,
            secrets_dir=args.secrets_dir,
            router_listen=args.router_listen or ("tls/0.0.0.0:7447",),
            router_connect=args.router_connect or ("tls/localhost:7447",),
            connect_for=_parse_connect_for(args.connect_for),
            with_passwords=not args.no_passwords,
            runtime_secrets_dir=args.runtime_secrets_dir,
        )
        write_all(dep, args.out_dir)
    except RenderError as e:
        sys.stderr.write(f"error: {e}\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
