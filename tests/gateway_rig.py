"""Test harness: the simulated rig and the gateway on one virtual CAN bus, stepped deterministically.

The rig node (:class:`simrig.node.SimRigNode`) and the gateway (:class:`gateway.bridge.Gateway`
in manual mode) share a python-can ``virtual`` channel -- or two channels joined by a
:class:`Relay` that can drop frames like a broken wire. A client Zenoh session on loopback
sends commands and collects ``meas`` / ``state/gateway``. One :meth:`RigHarness.step` is one
20 ms rig step: node step, then the gateway handles every frame and queued command.
"""

from __future__ import annotations

import dataclasses
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import can
import zenoh

from gateway.bridge import Gateway
from gateway.config import GatewayConfig
from gateway.contract.cli_options import make_config
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import (
    ENCODING,
    EstopCommand,
    HoistCommand,
    HoistMode,
    Measurement,
    ResetCommand,
    TopdriveCommand,
    telemetry,
)
from simrig.cia402_drive import DriveQuirks
from simrig.cia402_rig import Cia402Drives
from simrig.node import SimRigNode
from simrig.plant import LabRig, LabRigConfig
from tests.support.ports import free_port

#: Heartbeat timing of the CiA 402 harness runs: generous, since the harness steps rig time as fast
#: as it can and a loaded machine may pause it for a while (the heartbeat tests set their own).
HARNESS_CONSUMER_MS = 2000


def with_profile(cfg: GatewayConfig, profile: str) -> GatewayConfig:
    """``cfg`` with drive profile ``profile`` (cia402: wall-clock heartbeats the harness cannot starve)."""
    c402 = dataclasses.replace(cfg.drives.cia402, consumer_heartbeat_ms=HARNESS_CONSUMER_MS,
                               heartbeat_timeout_s=HARNESS_CONSUMER_MS / 1000.0)
    return dataclasses.replace(cfg, drives=dataclasses.replace(cfg.drives, profile=profile, cia402=c402))


class Relay:
    """Forwards frames between two virtual channels; ``drop(frame_name)`` cuts one frame type."""

    def __init__(self, rig_channel: str, gateway_channel: str) -> None:
        self.rig_side = can.Bus(interface="virtual", channel=rig_channel)
        self.gw_side = can.Bus(interface="virtual", channel=gateway_channel)
        self.dropped_ids: set[int] = set()

    def pump(self) -> None:
        for src, dst in ((self.rig_side, self.gw_side), (self.gw_side, self.rig_side)):
            for _ in range(1000):
                msg = src.recv(0.0)
                if msg is None:
                    break
                if msg.arbitration_id not in self.dropped_ids:
                    dst.send(msg)

    def shutdown(self) -> None:
        self.rig_side.shutdown()
        self.gw_side.shutdown()


class RigHarness:
    """Simulated rig + gateway + client, all in this process, driven step by step."""

    def __init__(self, cfg: GatewayConfig | None = None, rig_config: LabRigConfig | None = None, seed: int = 0,
                 relay: bool = False, latch_path: str | None = None, drives: str | None = None,
                 quirks: dict[str, DriveQuirks] | None = None, wait_ready: bool = True) -> None:
        self.cfg = cfg or GatewayConfig()
        if drives is not None and drives != self.cfg.drives.profile:
            self.cfg = with_profile(self.cfg, drives)
        self.keys = RigKeys(self.cfg.rig_id)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.gw_session = zenoh.open(make_config(listen=[endpoint]))
        self.client = zenoh.open(make_config(connect=[endpoint]))
        rig_channel = f"rigbus-test-{uuid.uuid4().hex[:12]}"
        gw_channel = f"rigbus-test-{uuid.uuid4().hex[:12]}" if relay else rig_channel
        self.relay = Relay(rig_channel, gw_channel) if relay else None
        self.node_bus = can.Bus(interface="virtual", channel=rig_channel)
        rig = LabRig(rig_config, rng=seed)
        self.cia402 = self.cfg.drives.profile == "cia402"
        self.drives = None
        if self.cia402:  # SDO served at once on a bus of its own, as a real drive does (see Cia402Drives)
            sdo_bus = can.Bus(interface="virtual", channel=rig_channel)
            self.drives = Cia402Drives(self.node_bus, rig, quirks, sdo_bus)
        self.node = SimRigNode(self.node_bus, rig, drives=self.drives)
        # The gateway's own clock runs with the rig steps: this harness steps the rig as fast as it
        # can, so wall time says nothing about the rig (a loaded machine is not a slow rig).
        self.gateway = Gateway(self.cfg, self.gw_session, lambda: can.Bus(interface="virtual", channel=gw_channel),
                               latch_path=latch_path, monotonic=lambda: self.node.steps * SimRigNode.STEP_S)
        self.meas: list[Measurement] = []
        self.states: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._subs = [
            self.client.declare_subscriber(self.keys.meas, self._on_meas),
            self.client.declare_subscriber(self.keys.state_gateway, self._on_state),
        ]
        self.gateway.start(threads=False)
        self.seq: dict[str, int] = {}
        deadline = time.monotonic() + 5.0  # Zenoh discovery: wall time, not rig steps
        while not self.meas and time.monotonic() < deadline:
            self.step(1)
            time.sleep(0.002)
        assert self.meas, "no meas reached the client"
        if self.cia402 and wait_ready:
            self.wait_drives_ready()

    def wait_drives_ready(self, timeout_s: float = 30.0) -> None:
        """CiA 402: step (in wall time, the boot runs on its own threads) until both drives are enabled."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            axes = self.gateway.drives.snapshot()
            if all(axes[a]["state"] == "OPERATION_ENABLED" for a in ("hoist", "topdrive")) and self.state == "IDLE":
                return
            self.step(1)
            time.sleep(0.002)
        raise AssertionError(f"CiA 402 drives not ready: {self.gateway.drives.snapshot()}, state {self.state}")

    # --- zenoh side -----------------------------------------------------------------------------
    def _on_meas(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.meas.append(Measurement.from_payload(sample.payload.to_bytes()))

    def _on_state(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.states.append(telemetry(sample.payload.to_bytes()))

    def next_seq(self, key: str) -> int:
        self.seq[key] = self.seq.get(key, 0) + 1
        return self.seq[key]

    @property
    def t(self) -> float:
        return self.gateway.core.rig_time_s or 0.0

    def put(self, key: str, payload: bytes, tries: int = 5) -> None:
        """Publish a payload and let the gateway handle it (re-sent if it got lost on discovery)."""
        for _ in range(tries):
            self.client.put(key, payload, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)
            if self.gateway.wait_event(2.0):  # long enough that a loaded machine does not cause re-sends
                self.gateway.poll()
                return
        raise AssertionError(f"the gateway never received {key}")

    def hoist(self, mode: HoistMode, value: float | None = None, t: float | None = None,
              seq: int | None = None) -> None:
        t = self.t if t is None else t
        seq = self.next_seq("hoist") if seq is None else seq
        cmd = HoistCommand(mode, seq, t, wob_kg=value if mode is HoistMode.WOB else None,
                           velocity_m_s=value if mode is HoistMode.VELOCITY else None)
        self.put(self.keys.cmd_hoist, cmd.to_payload())

    def topdrive(self, rpm: float) -> None:
        self.put(self.keys.cmd_topdrive, TopdriveCommand(rpm, self.next_seq("topdrive"), self.t).to_payload())

    def estop(self, active: bool = True) -> None:
        self.put(self.keys.cmd_estop, EstopCommand(active, self.next_seq("estop"), self.t).to_payload())

    def reset(self) -> None:
        self.put(self.keys.cmd_reset, ResetCommand(self.next_seq("reset"), self.t).to_payload())

    def query(self, key: str, timeout_s: float = 5.0) -> dict[str, Any]:
        """A Zenoh get, answered while the gateway is polled (the tare queryable is served by its loop)."""
        replies = self.client.get(key, timeout=timeout_s)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.gateway.poll()
            reply = replies.try_recv()
            if reply is not None:
                assert reply.ok is not None, reply.err
                return telemetry(reply.ok.payload.to_bytes())
            time.sleep(0.001)
        raise AssertionError(f"no reply from {key}")

    def latest_state(self) -> dict[str, Any]:
        """Publish ``state/gateway`` now and return that very sample as the client received it."""
        self.gateway.publish_state()
        seq = self.gateway._state_seq
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with self._lock:
                if self.states and self.states[-1]["seq"] >= seq:
                    return self.states[-1]
            time.sleep(0.001)
        raise AssertionError(f"state/gateway seq {seq} never arrived")

    # --- stepping -------------------------------------------------------------------------------
    def step(self, n: int = 1, every: Callable[[], None] | None = None, every_steps: int = 5) -> None:
        """Run ``n`` rig steps; ``every`` (e.g. a command re-send) runs every ``every_steps`` steps."""
        for i in range(n):
            if every is not None and i % every_steps == 0:
                every()
            self.node.step()
            if self.relay is not None:
                self.relay.pump()
            self.gateway.poll()
            if self.relay is not None:
                self.relay.pump()

    def wait_for(self, condition: Callable[[], bool], steps: int, every: Callable[[], None] | None = None) -> int:
        """Step until ``condition`` holds; return the steps taken (fails after ``steps``)."""
        for i in range(steps):
            if condition():
                return i
            self.step(1, every if i % 5 == 0 else None)
        raise AssertionError(f"condition not met within {steps} rig steps")

    @property
    def state(self) -> str:
        return str(self.gateway.core.decision.state)

    def tag_bottom(self, rpm: float = 200.0, speed_m_s: float = 0.003) -> None:
        """Spin up and lower at ``speed_m_s`` until the bit touches the rock (WOB > 3 kg)."""
        def lower() -> None:
            self.hoist(HoistMode.VELOCITY, speed_m_s)
            self.topdrive(rpm)
        self.step(50, lower)  # let the WOB filter settle from its first (noisy) sample
        self.wait_for(lambda: (self.gateway.core.wob_filter.value or 0.0) > 3.0, steps=3000, every=lower)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.gateway.stop()
        if self.drives is not None:
            self.drives.close()
        self.node_bus.shutdown()
        if self.relay is not None:
            self.relay.shutdown()
        self.client.close()
        self.gw_session.close()
