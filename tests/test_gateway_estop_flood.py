"""E-stop first: cmd/estop reaches the state machine when every queue is full (real Zenoh, virtual CAN).

* manual mode (deterministic): the main event queue is full of hoist commands and the e-stop
  side queue full of garbage; the active e-stop is still the first command the control core sees;
* threads (as ``run`` uses it): a CAN flood keeps the main queue full (events dropped) while
  ``cmd/estop`` is published; the gateway is in ESTOP within a bounded wall time.
* a ``cmd/reset`` sent *before* the e-stop that overtook it does not clear the e-stop.
"""

from __future__ import annotations

import threading
import time
import uuid

import can
import zenoh
from gateway_rig import RigHarness, free_port

from gateway.bridge import Gateway
from gateway.commands import CommandKind
from gateway.config import GatewayConfig
from gateway.contract.cli_options import make_config
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, EstopCommand, HoistCommand, HoistMode, ResetCommand
from gateway.estop_path import EstopPath

#: Bound on the e-stop's wall latency through a flood on this loaded 2-core machine (measured: ms).
ESTOP_FLOOD_BOUND_S = 0.5


def wait(condition, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.001)
    return bool(condition())


def test_estop_overtakes_a_full_queue_in_manual_mode() -> None:
    rig = RigHarness(seed=7)
    try:
        gw = rig.gateway
        pub = rig.client.declare_publisher(rig.keys.cmd_hoist, encoding=ENCODING,
                                           congestion_control=zenoh.CongestionControl.BLOCK)
        for seq in range(1, gw.QUEUE_SIZE + 500):  # more than the queue holds: the rest is dropped
            pub.put(HoistCommand(HoistMode.VELOCITY, seq, rig.t, velocity_m_s=0.001).to_payload())
        for _ in range(EstopPath.QUEUE_SIZE + 20):  # garbage on cmd/estop fills the e-stop side queue
            rig.client.put(rig.keys.cmd_estop, b"\xc1 not msgpack", encoding=ENCODING)
        assert wait(lambda: gw.dropped_events > 0 and gw.estops.dropped > 0, 30.0), "the queues never filled"
        rig.client.put(rig.keys.cmd_estop, EstopCommand(True, 1, rig.t).to_payload(), encoding=ENCODING,
                       congestion_control=zenoh.CongestionControl.BLOCK)
        assert wait(lambda: gw.estops.posted_active == 1, 10.0)
        seen: list[tuple[CommandKind, str]] = []
        on_command = gw.core.on_command

        def spy(kind: CommandKind, data: bytes, now_mono_s: float):  # type: ignore[no-untyped-def]
            seen.append((kind, str(gw.core.decision.state)))
            return on_command(kind, data, now_mono_s)

        gw.core.on_command = spy  # type: ignore[method-assign]
        gw.poll()
        assert rig.state == "ESTOP"
        first_estop = next(i for i, (kind, _) in enumerate(seen) if kind is CommandKind.ESTOP)
        assert first_estop == 0, f"{first_estop} commands were handled before the e-stop"
        assert all(state == "ESTOP" for kind, state in seen[1:] if kind is CommandKind.HOIST)
        counters = rig.latest_state()["counters"]
        assert counters["dropped_events"] > 0 and counters["dropped_estop_events"] > 0
    finally:
        rig.close()


def test_a_reset_sent_before_the_estop_does_not_clear_it() -> None:
    rig = RigHarness(seed=8)
    try:
        gw = rig.gateway
        # reset first, e-stop second; both queued before the control thread looks at either
        rig.client.put(rig.keys.cmd_reset, ResetCommand(1, rig.t).to_payload(), encoding=ENCODING,
                       congestion_control=zenoh.CongestionControl.BLOCK)
        assert wait(lambda: not gw._events.empty(), 10.0)
        rig.client.put(rig.keys.cmd_estop, EstopCommand(True, 1, rig.t).to_payload(), encoding=ENCODING,
                       congestion_control=zenoh.CongestionControl.BLOCK)
        assert wait(lambda: gw.estops.posted_active == 1, 10.0)
        gw.poll()
        assert rig.state == "ESTOP"
        assert gw.health.resets_refused["before_estop"] == 1
    finally:
        rig.close()


class SmallQueueGateway(Gateway):
    """A short main queue and a slowed frame handler, so the flood keeps the queue full on any machine.

    Without the delay a quiet machine's gateway drains a one-thread Python flood as fast as it
    comes (0 events dropped), and the test would not test a full queue.
    """

    QUEUE_SIZE = 64
    FRAME_DELAY_S = 0.0005

    def _handle_frame(self, msg: can.Message) -> None:
        time.sleep(self.FRAME_DELAY_S)  # releases the GIL: the flooder and the CAN reader run on
        super()._handle_frame(msg)


def test_estop_during_a_can_flood_with_threads() -> None:
    channel = f"rigbus-test-{uuid.uuid4().hex[:12]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = RigKeys()
    gw_session = zenoh.open(make_config(listen=[endpoint]))
    client = zenoh.open(make_config(connect=[endpoint]))
    bus = can.Bus(interface="virtual", channel=channel)
    gateway = SmallQueueGateway(GatewayConfig(), gw_session, lambda: can.Bus(interface="virtual", channel=channel))
    stop = threading.Event()

    def flood() -> None:  # unknown ids as fast as the virtual bus takes them, at most 10 s
        junk = can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)
        deadline = time.monotonic() + 10.0
        while not stop.is_set() and time.monotonic() < deadline:
            for _ in range(200):
                bus.send(junk)

    flooder = threading.Thread(target=flood, daemon=True)
    try:
        gateway.start()
        assert gateway.link.wait_up(5.0)
        assert wait(lambda: bool(list(client.liveliness().get(keys.alive_gateway, timeout=1.0))), 10.0)
        flooder.start()
        assert wait(lambda: gateway.dropped_events > 1000, 20.0), "the CAN flood never filled the queue"
        dropped_at_put = gateway.dropped_events
        t0 = time.monotonic()
        client.put(keys.cmd_estop, EstopCommand(True, 1, 0.0).to_payload(), encoding=ENCODING,
                   congestion_control=zenoh.CongestionControl.BLOCK)
        reached = wait(lambda: str(gateway.core.decision.state) == "ESTOP", 5.0)
        latency_s = time.monotonic() - t0
        time.sleep(0.1)
        still_flooding = gateway.dropped_events > dropped_at_put  # the queue kept overflowing meanwhile
        stop.set()
        flooder.join(timeout=5.0)
        assert reached, "cmd/estop never reached the state machine during the flood"
        assert still_flooding, "the flood stopped overflowing the queue around the e-stop"
        assert latency_s < ESTOP_FLOOD_BOUND_S, f"e-stop took {latency_s * 1000:.0f} ms through the flood"
        print(f"\ne-stop through a full queue (CAN flood, {gateway.dropped_events} events dropped): "
              f"{latency_s * 1000:.1f} ms wall")
    finally:
        stop.set()
        gateway.stop()
        gateway.check()
        bus.shutdown()
        client.close()
        gw_session.close()
