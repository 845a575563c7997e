#!/usr/bin/env python3
"""Render the secure Zenoh configs of a fleet: N rig routers and one control-room router.

Usage (after ``deploy/tls/make-fleet-certs.sh FLEETDIR ...``)::

    python3 deploy/zenoh/render_fleet.py --fleet-dir FLEETDIR --out-dir OUT \\
        --rig rig1=tls/10.0.1.5:7447 --rig rig2=tls/10.0.2.5:7447 --control-listen tls/10.0.9.1:7447

writes, per rig, ``OUT/<rig id>/{router,gateway,controller,operator,telemetry}.json5`` (the rig
router listens on the given endpoint, where the control router dials it, and on
``tls/127.0.0.1:<same port>`` for the rig's own clients, which dial that) and,
for the control room, ``OUT/fleet/router.json5`` (listens on ``--control-listen``, connects to
every rig endpoint) and ``OUT/fleet/control.json5`` (the read-only control identity, for the
recorder and remote readers; it dials the first ``--control-listen`` endpoint unless
``--control-connect`` is given). Certificate paths point into FLEETDIR unless
``--runtime-secrets-dir`` names where each host keeps its own directory (e.g. /etc/rigbus/tls).
Standard library only; the rig configs come from ``render_configs.py`` with ``fleet=True``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

logger = logging.getLogger(__name__)

#: The control room's directory in FLEETDIR and its "rig id" in certificate CNs (control.fleet).
CONTROL_SITE = "fleet"


def _load_render_configs() -> ModuleType:
    """The sibling ``render_configs.py`` (this directory is not a package)."""
    name = "rigbus_deploy_render_configs"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parent / "render_configs.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


rc = _load_render_configs()
RenderError = rc.RenderError


def _port(endpoint: str) -> str:
    return endpoint.rsplit(":", 1)[1]


@dataclass
class FleetDeployment:
    """The fleet: where its secrets are, each rig's router endpoint, the control router's."""

    fleet_dir: Path
    #: rig id -> the endpoint the control router dials (the rig router listens there).
    rigs: Mapping[str, str]
    control_listen: Sequence[str]
    control_connect: Sequence[str] = ()
    runtime_secrets_dir: Path | None = None
    #: Host every rig router also listens on, and its own clients dial (port of its rig endpoint).
    rig_local_host: str = "127.0.0.1"
    _rig_deps: dict[str, object] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.rigs:
            raise RenderError("a fleet needs at least one --rig")
        if CONTROL_SITE in self.rigs:
            raise RenderError(f"rig id {CONTROL_SITE!r} is the control room's")
        if not self.control_listen:
            raise RenderError("the control router needs a --control-listen endpoint")
        for rig_id, endpoint in self.rigs.items():
            self._rig_deps[rig_id] = rc.RigDeployment(
                rig_id=rig_id, secrets_dir=self.fleet_dir / rig_id,
                router_listen=list(dict.fromkeys([endpoint, f"tls/{self.rig_local_host}:{_port(endpoint)}"])),
                router_connect=[f"tls/{self.rig_local_host}:{_port(endpoint)}"],
                runtime_secrets_dir=self.runtime_secrets_dir, fleet=True)
        # The control room as a "site" of its own (its endpoints validated like a rig's; the rig
        # endpoints it dials were validated above as the rig routers' listen endpoints).
        self._control = rc.RigDeployment(
            rig_id=CONTROL_SITE, secrets_dir=self.fleet_dir / CONTROL_SITE,
            router_listen=list(self.control_listen),
            router_connect=list(self.control_connect or self.control_listen[:1]),
            runtime_secrets_dir=self.runtime_secrets_dir)

    def render_control_router(self) -> str:
        dep = self._control
        return rc._template("control-router.json5.in").substitute(
            CONTROL_LISTEN=json.dumps(list(dep.router_listen)),
            RIG_ROUTERS=json.dumps(list(self.rigs.values())),
            CA_PEM=rc._secret_path(dep, "ca.pem"),
            ROUTER_PEM=rc._secret_path(dep, "router.pem"),
            ROUTER_KEY=rc._secret_path(dep, "router.key"),
            CONTROL_PEM=rc._secret_path(dep, "control.pem"),
            CONTROL_KEY=rc._secret_path(dep, "control.key"),
            PASSWORD=json.dumps(rc._password(dep, "control")),
            USRPWD_FILE=rc._secret_path(dep, "usrpwd.txt"),
        )

    def render(self) -> dict[str, dict[str, str]]:
        """``{directory: {file name: json5 text}}``: one directory per rig plus ``fleet``."""
        out = {rig_id: rc.render_all(dep) for rig_id, dep in self._rig_deps.items()}
        out[CONTROL_SITE] = {"router.json5": self.render_control_router(),
                             "control.json5": rc.render_identity_client(self._control, "control")}
        return out

    def write(self, out_dir: Path) -> list[Path]:
        written: list[Path] = []
        for sub, files in self.render().items():
            written += rc.write_files(files, out_dir / sub)
        return written


def _parse_rigs(items: Sequence[str]) -> dict[str, str]:
    rigs: dict[str, str] = {}
    for item in items:
        rig_id, sep, endpoint = item.partition("=")
        if not sep or rig_id in rigs:
            raise RenderError(f"--rig {item!r} must look like RIG_ID=tls/HOST:PORT, once per rig")
        rigs[rig_id] = endpoint
    return rigs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fleet-dir", required=True, type=Path, help="directory written by make-fleet-certs.sh")
    parser.add_argument("--out-dir", required=True, type=Path)
    parser.add_argument("--rig", action="append", default=[], metavar="RIG_ID=ENDPOINT",
                        help="a rig and the endpoint its router listens on for the control router (repeatable)")
    parser.add_argument("--control-listen", action="append", default=[], metavar="ENDPOINT",
                        help="control-room router listen endpoint (repeatable)")
    parser.add_argument("--control-connect", action="append", default=[], metavar="ENDPOINT",
                        help="endpoint control.json5 dials (default: the first --control-listen)")
    parser.add_argument("--runtime-secrets-dir", type=Path, default=None,
                        help="secrets directory as each host's services see it (default: FLEETDIR/<site>)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        fleet = FleetDeployment(args.fleet_dir, _parse_rigs(args.rig), args.control_listen,
                                args.control_connect, args.runtime_secrets_dir)
        fleet.write(args.out_dir)
    except RenderError as e:
        sys.stderr.write(f"error: {e}\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
