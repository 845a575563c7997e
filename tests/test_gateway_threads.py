"""The gateway with its own threads (as ``run`` uses it) on a virtual bus: rig clock lost, bus-timestamp clock."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator

import can
import pytest
import zenoh
from gateway_rig import free_port

from gateway.bridge import Gateway
from gateway.config import GatewayConfig
from gateway.contract.cli_options import make_config
from gateway.contract.codec import RigCodec, TxCounter
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import Measurement, telemetry
from simrig.node import SimRigNode
from simrig.plant import LabRig


class Setup:
    def __init__(self) -> None:
        self.channel = f"rigbus-test-{uuid.uuid4().hex[:12]}"
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.keys = RigKeys()
        self.gw_session = zenoh.open(make_config(listen=[endpoint]))
        self.client = zenoh.open(make_config(connect=[endpoint]))
        self.meas: list[Measurement] = []
        self.states: list[dict] = []
        self.subs = [
            self.client.declare_subscriber(self.keys.meas,
                                           lambda s: self.meas.append(Measurement.from_payload(s.payload.to_bytes()))),
            self.client.declare_subscriber(self.keys.state_gateway,
                                           lambda s: self.states.append(telemetry(s.payload.to_bytes()))),
        ]
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.gateway = Gateway(GatewayConfig(), self.gw_session,
                               lambda: can.Bus(interface="virtual", channel=self.channel))
        self.gateway.start()
        assert self.gateway.link.wait_up(5.0)

    def wait(self, condition, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            time.sleep(0.01)
        return condition()

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.gateway.stop()
        self.gateway.check()
        self.bus.shutdown()
        self.client.close()
        self.gw_session.close()


@pytest.fixture
def setup() -> Iterator[Setup]:
    s = Setup()
    yield s
    s.close()


def test_dead_rig_clock_is_extrapolated_and_times_out_the_drives(setup: Setup) -> None:
    node = SimRigNode(setup.bus, LabRig(rng=1), speed=1.0)
    stop = threading.Event()
    runner = threading.Thread(target=node.run, kwargs={"duration_s": 1.0, "stop": stop})
    runner.start()
    runner.join(timeout=10)
    assert setup.wait(lambda: setup.meas and setup.meas[-1].t >= 0.9, 5.0)
    t_dead = setup.meas[-1].t
    # the rig process is gone: no frame at all any more; rig time must keep going so timeouts fire
    assert setup.wait(lambda: setup.states and setup.states[-1]["can"]["clock_source"] == "extrapolated", 3.0)
    assert setup.wait(lambda: setup.states[-1]["state"] == "SAFE_STOP", 3.0)
    st = setup.states[-1]
    assert "status_timeout:HOIST_STATUS" in st["reasons"] and st["t"] > t_dead
    assert setup.gateway.exception is None


def test_rig_without_clock_frame_runs_on_bus_timestamps(setup: Setup) -> None:
    codec, tx = RigCodec(), TxCounter()
    for _ in range(50):  # 1 s of status frames, no RIG_CLOCK
        for name, values in (("HOIST_STATUS", {"position": 0.5, "velocity": 0.0, "state": 1, "fault": 0}),
                             ("TOPDRIVE_STATUS", {"rpm": 0.0, "torque": 0.0, "state": 1, "fault": 0}),
                             ("LOADCELL", {"hookload": 31.0, "overload": 0})):
            setup.bus.send(codec.encode_message(name, values, tx.next(name), timestamp=time.time()))
        time.sleep(0.02)
    assert setup.wait(lambda: len(setup.meas) > 20, 3.0)
    ts = [m.t for m in setup.meas]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False)) and ts[-1] > 0.5
    assert abs(setup.meas[-1].hookload_kg - 31.0) < 1e-6
    assert setup.states[-1]["can"]["clock_source"] == "bus"
