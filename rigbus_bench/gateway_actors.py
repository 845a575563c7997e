"""Actors of the gateway benchmark: the fake rig, the controller, the sink processes, process helpers.

Used by :mod:`rigbus_bench.gateway_bench`; nothing here measures by itself.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import can
import numpy as np
import zenoh

from gateway.contract.codec import RigCodec, TxCounter
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, HoistCommand, HoistMode, Measurement
from rigbus_bench.gateway_sink import READY_ID, STOP_ID

#: Frames of one simulated rig step, the last one triggers the gateway's cycle.
STEP_FRAMES = ("RIG_CLOCK", "INTERLOCKS", "HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


@contextmanager
def process(args: list[str]) -> Iterator[subprocess.Popen[bytes]]:
    proc = subprocess.Popen([sys.executable, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def stats_ms(samples_s: list[float]) -> dict[str, float]:
    a = np.asarray(samples_s) * 1000.0
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "n": 0}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "n": int(a.size)}


class BenchRig:
    """This process as the rig: sends rig steps on its own bus client (background or on demand)."""

    def __init__(self, bus: can.BusABC, codec: RigCodec) -> None:
        self.bus, self.codec, self.tx = bus, codec, TxCounter()
        self.t_s = 0.0
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def step(self, hookload_kg: float = 30.0) -> float:
        """Send one rig step; returns perf_counter right after its last frame was sent."""
        with self.lock:
            self.t_s += 0.02
            values = {
                "RIG_CLOCK": {"time": round(self.t_s, 3), "speed": 1.0},
                "INTERLOCKS": {"upper_limit": 0, "lower_limit": 0, "estop": 0, "target_depth": 0},
                "HOIST_STATUS": {"position": 0.5, "velocity": 0.0, "state": 1, "fault": 0},
                "TOPDRIVE_STATUS": {"rpm": 0.0, "torque": 0.0, "state": 1, "fault": 0},
                "LOADCELL": {"hookload": hookload_kg, "overload": 0},
            }
            for name in STEP_FRAMES:
                self.bus.send(self.codec.encode_message(name, values[name], self.tx.next(name)))
            return time.perf_counter()

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.step()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


class Commander:
    """The controller side: one ``cmd/hoist`` publisher with one increasing ``seq``."""

    #: Period of the keep-alive hold commands between measurements, wall s (watchdog: 0.5 s rig).
    KEEPALIVE_S = 0.1

    def __init__(self, client: zenoh.Session, keys: RigKeys) -> None:
        self.pub = client.declare_publisher(keys.cmd_hoist, encoding=ENCODING, express=True,
                                            congestion_control=zenoh.CongestionControl.BLOCK)
        # Commands are stamped with the gateway's rig time as the client sees it (latest meas.t),
        # as the contract says: a lagging gateway must not see them as from the future.
        self.t_s = 0.0
        self.sub = client.declare_subscriber(keys.meas, self._on_meas)
        self.seq = 0
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._keepalive, daemon=True)
        self._thread.start()

    def _on_meas(self, sample: zenoh.Sample) -> None:
        self.t_s = max(self.t_s, Measurement.from_payload(sample.payload.to_bytes()).t)

    def velocity(self, velocity_m_s: float) -> None:
        with self.lock:
            self.seq += 1
            self.pub.put(HoistCommand(HoistMode.VELOCITY, self.seq, round(self.t_s, 3), velocity_m_s=velocity_m_s)
                         .to_payload())

    def _keepalive(self) -> None:
        while not self._stop.wait(self.KEEPALIVE_S):
            self.velocity(0.0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sub.undeclare()
        self.pub.undeclare()


class Sink:
    """A :mod:`rigbus_bench.gateway_sink` process; ``with`` waits until it is ready, :meth:`result` collects."""

    def __init__(self, kind: str, where: str, expected: int, ready: Callable[[float], bool]) -> None:
        code = f"from rigbus_bench.gateway_sink import main; main({kind!r}, {where!r}, {expected})"
        self.proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL)
        self.kind = kind
        if not ready(20.0):
            self.proc.kill()
            self.proc.wait(timeout=5)
            raise TimeoutError(f"the {kind} sink did not come up")

    #: How long the sink may take to see the last samples by itself before it is told to stop, s.
    GRACE_S = 3.0

    def result(self, stop: Callable[[], None]) -> dict[str, Any]:
        try:
            # A stop marker could overtake samples still in flight (it comes from another sender).
            deadline = time.monotonic() + self.GRACE_S
            while self.proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
            for _ in range(20):
                if self.proc.poll() is not None:
                    break
                stop()
                time.sleep(0.1)
            stdout, _ = self.proc.communicate(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(timeout=5)
        return dict(json.loads(stdout or b"{}"))


def zenoh_ready(session: zenoh.Session) -> tuple[Callable[[float], bool], Any]:
    event = threading.Event()
    sub = session.declare_subscriber("bench/ready", lambda sample: event.set())
    return event.wait, sub


def can_ready(bus: can.BusABC) -> Callable[[float], bool]:
    def ready(timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = bus.recv(0.2)
            if msg is not None and msg.arbitration_id == READY_ID:
                return True
        return False
    return ready


def can_stop(bus: can.BusABC) -> Callable[[], None]:
    return lambda: bus.send(can.Message(arbitration_id=STOP_ID, data=b"stop", is_extended_id=False))
