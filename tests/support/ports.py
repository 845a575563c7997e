"""Loopback ports and endpoints for tests (the only place that picks a free port)."""

from __future__ import annotations

import socket
import time


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback(port: int | None = None) -> str:
    """A ``tcp/127.0.0.1:<port>`` Zenoh endpoint (a free port unless ``port`` is given)."""
    return f"tcp/127.0.0.1:{port if port is not None else free_port()}"


def wait_port(port: int, timeout_s: float = 20.0) -> None:
    """Wait until something listens on 127.0.0.1:``port`` (bounded); AssertionError otherwise."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port} after {timeout_s:g} s")
