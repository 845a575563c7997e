"""Test hosts made of Linux network namespaces joined by veth pairs (the ``network`` tests).

:class:`Topology` creates namespaces (``rig1``, ``rig2``, ``control``, ``remote`` by default),
joins them with veth links carrying private /30 addresses that exist *inside those namespaces
only*, runs processes in them (``ip netns exec``), cuts and heals links (``ip link set … down``/
``up``; this kernel has no ``tc netem``) and always removes everything it made: processes,
links and namespaces, also when a test fails or the interpreter exits.

Namespace names get a per-run prefix so parallel runs and leftovers of a killed run never clash;
:func:`remove_stale` deletes namespaces a killed run left behind (same prefix family).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import shutil
import signal
import subprocess
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

#: Every namespace this harness creates starts with this (so cleanup can find leftovers).
PREFIX = "rbnet"
#: 10.213.<link>.0/30 per link: private addresses, used only inside the test namespaces.
SUBNET = "10.213"
DEFAULT_HOSTS = ("rig1", "rig2", "control", "remote")
DEFAULT_LINKS = (("rig1", "control"), ("rig2", "control"), ("control", "remote"))


def can_make_namespaces() -> tuple[bool, str]:
    """Whether this process may create network namespaces here, and why not."""
    if shutil.which("ip") is None:
        return False, "iproute2 (ip) is not installed"
    if os.geteuid() != 0:
        return False, "network namespaces need root"
    name = f"{PREFIX}probe{uuid.uuid4().hex[:6]}"
    probe = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if probe.returncode != 0:
        return False, f"ip netns add failed: {probe.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return True, ""


def remove_stale() -> None:
    """Delete namespaces left by a killed run of this harness."""
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    for line in out.splitlines():
        name = line.split()[0] if line.strip() else ""
        if name.startswith(PREFIX):
            _kill_namespace_processes(name)
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


def _kill_namespace_processes(ns: str) -> None:
    pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed: {result.stderr.strip()}")


@dataclass
class Link:
    """One veth pair between two hosts: device names and addresses on each side."""

    a: str
    b: str
    dev_a: str
    dev_b: str
    addr_a: str
    addr_b: str


@dataclass
class HostProcess:
    """A process started in a namespace; its output goes to ``log_path``."""

    name: str
    host: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    _log: IO[bytes] | None = None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT, then SIGKILL after ``timeout_s``; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.returncode


@dataclass
class Topology:
    """Namespaces + veth links + processes, removed on :meth:`close` (use as a context manager)."""

    log_dir: Path
    hosts: Sequence[str] = DEFAULT_HOSTS
    links: Sequence[tuple[str, str]] = DEFAULT_LINKS
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex[:5])
    _links: dict[frozenset[str], Link] = field(default_factory=dict)
    _procs: list[HostProcess] = field(default_factory=list)
    _made: list[str] = field(default_factory=list)

    def ns(self, host: str) -> str:
        """The namespace name of ``host``."""
        return f"{PREFIX}{self.run_id}-{host}"

    # --- lifecycle ----------------------------------------------------------------------------
    def __enter__(self) -> Topology:
        atexit.register(self.close)
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _build(self) -> None:
        for host in self.hosts:
            _ip("netns", "add", self.ns(host))
            self._made.append(self.ns(host))
            _ip("-n", self.ns(host), "link", "set", "lo", "up")
        for i, (a, b) in enumerate(self.links, start=1):
            dev_a, dev_b = f"v{i}{a[:4]}", f"v{i}{b[:4]}"
            # Create the pair in a's namespace directly: no device ever appears in the root namespace.
            _ip("-n", self.ns(a), "link", "add", dev_a, "type", "veth", "peer", "name", dev_b,
                "netns", self.ns(b))
            addr_a, addr_b = f"{SUBNET}.{i}.1", f"{SUBNET}.{i}.2"
            _ip("-n", self.ns(a), "addr", "add", f"{addr_a}/30", "dev", dev_a)
            _ip("-n", self.ns(b), "addr", "add", f"{addr_b}/30", "dev", dev_b)
            _ip("-n", self.ns(a), "link", "set", dev_a, "up")
            _ip("-n", self.ns(b), "link", "set", dev_b, "up")
            self._links[frozenset((a, b))] = Link(a, b, dev_a, dev_b, addr_a, addr_b)

    def close(self) -> None:
        """Stop every process, then delete every namespace (their veths go with them)."""
        for p in reversed(self._procs):
            with contextlib.suppress(Exception):
                p.stop(timeout_s=3.0)
        self._procs.clear()
        for ns in reversed(self._made):
            _kill_namespace_processes(ns)
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made.clear()
        atexit.unregister(self.close)

    # --- addressing and links -----------------------------------------------------------------
    def link(self, a: str, b: str) -> Link:
        return self._links[frozenset((a, b))]

    def addr(self, host: str, toward: str) -> str:
        """``host``'s address on its link to ``toward``."""
        link = self.link(host, toward)
        return link.addr_a if link.a == host else link.addr_b

    def cut(self, a: str, b: str) -> None:
        """Take the link down on both sides (established TCP connections then time out)."""
        link = self.link(a, b)
        _ip("-n", self.ns(link.a), "link", "set", link.dev_a, "down")
        _ip("-n", self.ns(link.b), "link", "set", link.dev_b, "down")

    def heal(self, a: str, b: str) -> None:
        link = self.link(a, b)
        _ip("-n", self.ns(link.a), "link", "set", link.dev_a, "up")
        _ip("-n", self.ns(link.b), "link", "set", link.dev_b, "up")

    # --- processes ----------------------------------------------------------------------------
    def start(self, host: str, name: str, argv: Sequence[str], env: dict[str, str] | None = None) -> HostProcess:
        """Run ``argv`` inside ``host``'s namespace (stdout+stderr to ``<log_dir>/<name>.log``)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "wb")  # noqa: SIM115 - closed by HostProcess.stop
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns(host), *argv], stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env={**os.environ, **(env or {})})
        hp = HostProcess(name, host, proc, log_path, log)
        self._procs.append(hp)
        return hp

    def wait_log(self, proc: HostProcess, text: str, timeout_s: float) -> bool:
        """Wait (bounded) until ``text`` appears in the process's log."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in proc.log():
                return True
            if not proc.alive():
                return False
            time.sleep(0.1)
        return False

    def namespaces(self) -> list[str]:
        return list(self._made)


def json_lines(log: str, opener: str = "{") -> list[Any]:
    """The JSON values a host process printed one per line (lines starting with ``opener``)."""
    return [json.loads(line) for line in log.splitlines() if line.startswith(opener)]


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.25) -> bool:
    """Poll ``predicate`` until it holds (True) or ``timeout_s`` of wall time passed (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return False
