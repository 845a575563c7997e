"""simrig on a SocketCAN ``vcan0`` interface (runs only where the kernel provides one)."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from gateway.contract.codec import RigCodec, TxCounter
from simrig.node import SimRigNode
from simrig.plant import LabRig

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(),
                       reason="no vcan0 interface (no kernel CAN on this machine)"),
]


def test_node_on_vcan0_sends_status_and_obeys_commands() -> None:
    codec = RigCodec()
    tx = TxCounter()
    status_ids = [codec.frame_id(n) for n in ("HOIST_STATUS", "RIG_CLOCK")]
    filters = [{"can_id": i, "can_mask": 0x7FF} for i in status_ids]
    with can.Bus(interface="socketcan", channel="vcan0") as node_bus, \
            can.Bus(interface="socketcan", channel="vcan0", can_filters=filters) as master_bus:
        node = SimRigNode(node_bus, LabRig(rng=0))
        for _ in range(50):
            master_bus.send(codec.encode_message(
                "HOIST_CMD", {"velocity_setpoint": 0.01, "enable": 1, "reset": 0}, tx.next("HOIST_CMD")))
            node.step()
        hoist = None
        for _ in range(10_000):
            msg = master_bus.recv(timeout=0.5)
            if msg is None:
                break
            frame = codec.decode_message(msg)
            if frame.name == "HOIST_STATUS":
                hoist = frame.signals
        assert node.counters.rx_commands >= 45  # a real bus delivers the frames a step later at most
        assert hoist is not None and hoist["state"] == 1 and hoist["velocity"] > 0.009
