"""The test support package is the one place for ports and processes (no copies in the suites)."""

from __future__ import annotations

import ast
import signal
import sys
from pathlib import Path

from tests.support.ports import free_port, loopback
from tests.support.procs import Proc

TESTS = Path(__file__).resolve().parent
#: Helpers that live in tests/support only.
SHARED = {"free_port", "loopback"}


def test_port_and_process_helpers_are_defined_once() -> None:
    copies = []
    for path in TESTS.rglob("*.py"):
        if path.parent.name == "support":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name in SHARED:
                copies.append(f"{path.relative_to(TESTS)}:{node.lineno} {node.name}")
            if isinstance(node, ast.ClassDef) and node.name in ("Proc", "RouterProcess"):
                copies.append(f"{path.relative_to(TESTS)}:{node.lineno} class {node.name}")
    assert copies == []


def test_free_port_is_bindable_loopback() -> None:
    import socket

    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
    assert loopback(port) == f"tcp/127.0.0.1:{port}"


def test_proc_waits_for_output_and_stops(tmp_path: Path) -> None:
    code = "import sys, time; print('ready at', 42, flush=True); time.sleep(30)"
    proc = Proc.spawn("sleeper", [sys.executable, "-c", code], tmp_path)
    try:
        assert proc.wait_for("ready", 20.0).strip() == "ready at 42"
        assert proc.alive and "ready at 42\n" in proc.lines
    finally:
        status = proc.stop(signal.SIGTERM, timeout_s=10.0)
    assert status == -signal.SIGTERM and not proc.alive
