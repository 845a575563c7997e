"""A router without a config file listens on loopback only (tcp/127.0.0.1:7447), like peers do."""

from __future__ import annotations

import json

from gateway.contract.cli_options import make_config
from gateway.router import Router, RouterOptions


def listen_endpoints(conf) -> list[str]:  # type: ignore[no-untyped-def]
    return list(json.loads(conf.get_json("listen/endpoints")))


def test_router_without_config_listens_on_loopback_only() -> None:
    assert listen_endpoints(Router(RouterOptions()).config()) == ["tcp/127.0.0.1:7447"]
    assert listen_endpoints(make_config(mode="router")) == ["tcp/127.0.0.1:7447"]  # gateway run --mode router
    assert listen_endpoints(make_config()) == ["tcp/127.0.0.1:0"]  # peers, as before


def test_an_explicit_endpoint_still_wins() -> None:
    conf = Router(RouterOptions(listen=["tcp/127.0.0.1:17447"])).config()
    assert listen_endpoints(conf) == ["tcp/127.0.0.1:17447"]
