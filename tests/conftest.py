"""Shared fixtures: free loopback ports, Zenoh configs on loopback, unique virtual CAN channels."""

from __future__ import annotations

import uuid
from collections.abc import Callable

import pytest
import zenoh
from hypothesis import HealthCheck, settings

from gateway.contract.cli_options import make_config
from tests.support.ports import free_port

# Property tests judge behaviour, not speed: on a loaded 2-core CI machine input generation can be
# slow, which must not fail a run (the examples and their count stay the same).
settings.register_profile("rigbus", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("rigbus")


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def zenoh_endpoint() -> str:
    """A fresh ``tcp/127.0.0.1:<port>`` endpoint."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def zenoh_config() -> Callable[..., zenoh.Config]:
    """Factory for loopback-only Zenoh configs (multicast scouting off, 1 s lease)."""

    def factory(listen: list[str] | None = None, connect: list[str] | None = None, mode: str = "peer") -> zenoh.Config:
        return make_config(mode=mode, listen=listen or [], connect=connect or [])

    return factory


@pytest.fixture
def can_channel() -> str:
    """A unique python-can virtual channel name (no cross-talk between tests)."""
    return f"rigbus-test-{uuid.uuid4().hex[:12]}"
