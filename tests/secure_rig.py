"""Helpers of the security tests: the secure router process, rendered rig configs, recording
inboxes, child processes and a telemetry-identity view of the rig (no fixtures, no tests)."""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import pytest
import zenoh

from gateway.contract.keys import RigKeys
from gateway.contract.payloads import HoistCommand, HoistMode, Measurement, pack, telemetry
from tests.support.procs import Proc

REPO = Path(__file__).resolve().parents[1]
CERT_SCRIPT = REPO / "deploy" / "tls" / "make-rig-certs.sh"
ROUTER_START_TIMEOUT_S = 20.0
DELIVERY_TIMEOUT_S = 10.0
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


#: A router subprocess is a plain :class:`tests.support.procs.Proc` (its log is the router's stderr).
RouterProcess = Proc


def start_router(config_file: Path, *extra: str) -> Proc:
    router = Proc.spawn("router", [sys.executable, "-m", "gateway.router", "--zenoh-config", str(config_file), *extra])
    try:
        router.wait_log(" ready, listening on ", ROUTER_START_TIMEOUT_S)
    except AssertionError:
        router.stop(signal.SIGKILL)
        pytest.fail("router did not become ready:\n" + router.log())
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


class RigWatch:
    """A telemetry-identity reader of ``meas`` and ``state/gateway`` (the read-only role)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.meas: Measurement | None = None
        self.state: dict | None = None
        #: (rig time s, gateway state, safe-stop phase, block position m) per state snapshot.
        self.history: list[tuple[float, str, str, float]] = []

    def on_meas(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.meas = Measurement.from_payload(sample.payload.to_bytes())

    def on_state(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.state = telemetry(sample.payload.to_bytes())
            pos = self.meas.block_pos_m if self.meas is not None else float("nan")
            self.history.append((float(self.state["t"]), str(self.state["state"]), str(self.state["phase"]), pos))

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

    def transitions(self) -> list[tuple[float, str, str, float]]:
        """The history entries where the gateway state or safe-stop phase changed (diagnostics)."""
        with self.lock:
            return [h for i, h in enumerate(self.history) if i == 0 or h[1:3] != self.history[i - 1][1:3]]

    #: Hoist motion below which the rig counts as standing still, m per STILL_WINDOW_S.
    STILL_M = 2e-4
    STILL_WINDOW_S = 1.0

    def settle(self, timeout_s: float = 30.0) -> None:
        """Wait until the rig is at rest: gateway IDLE or its safe stop (halt, lift off, spin
        down) DONE, the hoist still over :attr:`STILL_WINDOW_S`, and two fresh ``state/gateway``
        snapshots that include all earlier traffic in their counters."""
        def finished() -> bool:
            assert self.state is not None and self.meas is not None
            return (self.state["state"] == "IDLE" or self.state["phase"] == "DONE") and \
                abs(self.meas.hoist_vel_m_s) < 1e-4

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.wait(finished, deadline - time.monotonic()):
                break
            with self.lock:
                assert self.state is not None
                seq0, pos0 = int(self.state["seq"]), self.block_pos_unlocked()
            time.sleep(self.STILL_WINDOW_S)
            with self.lock:
                assert self.state is not None
                fresh = int(self.state["seq"]) >= seq0 + 2
                still = abs(self.block_pos_unlocked() - pos0) < self.STILL_M
            if fresh and still and self.wait(finished, 0.05):
                return
        raise AssertionError(f"the rig did not come to rest: {self.state}\nhistory: {self.history[-20:]}")

    def block_pos_unlocked(self) -> float:
        assert self.meas is not None
        return self.meas.block_pos_m

    def block_pos_m(self) -> float:
        with self.lock:
            assert self.meas is not None
            return self.meas.block_pos_m

    def rig_time_s(self) -> float:
        with self.lock:
            assert self.meas is not None
            return self.meas.t
