"""Lock-step rig time: the gateway's gate (pure, fixed wall times) and the simrig's stepping on a real bus."""

from __future__ import annotations

import threading
import uuid

import can
import pytest

from gateway.contract.codec import RigCodec, TxCounter
from gateway.lockstep import LockstepConfig, LockstepGate
from simrig.lockstep import LockstepRunner, parse_speed
from simrig.node import SimRigNode
from simrig.plant import LabRig

CFG = LockstepConfig(reply_timeout_s=1.0, start_timeout_s=10.0, clock_timeout_s=5.0)


def _gate(present: bool = True) -> LockstepGate:
    gate = LockstepGate(CFG)
    gate.on_clock(True, 0.0)
    gate.on_controller(present, 0.0)
    return gate


# --- the gateway's gate (pure) --------------------------------------------------------------------
def test_rig_time_starts_when_a_controller_is_present_or_after_the_start_timeout() -> None:
    gate = _gate(present=False)
    assert not gate.should_start(100.0)
    assert not gate.should_start(105.0)
    gate.on_controller(True, 106.0)
    assert gate.should_start(106.1) and gate.started
    alone = _gate(present=False)
    assert not alone.should_start(0.0)
    assert alone.should_start(CFG.start_timeout_s)


def test_an_ack_holds_until_the_reply_for_that_step_with_its_commands_handled() -> None:
    gate = _gate()
    gate.acked(1.0, now_mono_s=10.0)
    assert gate.holding
    gate.on_reply(0.98, cmd_seq=0, now_mono_s=10.01)  # an older step's reply does not release
    assert not gate.ready(handled_cmd_seq=0, now_mono_s=10.01)
    gate.on_reply(1.0, cmd_seq=7, now_mono_s=10.02)
    assert not gate.ready(handled_cmd_seq=6, now_mono_s=10.02)  # its commands are not in yet
    assert gate.ready(handled_cmd_seq=7, now_mono_s=10.03)
    assert not gate.holding and gate.stats.late_replies == 1


def test_no_reply_within_the_wall_timeout_releases_and_stops_waiting_until_the_next_reply() -> None:
    gate = _gate()
    gate.acked(1.0, now_mono_s=10.0)
    assert not gate.ready(0, 10.0 + CFG.reply_timeout_s - 0.01)
    assert gate.ready(0, 10.0 + CFG.reply_timeout_s)
    assert gate.stats.reply_timeouts == 1 and not gate.controller_answering
    gate.acked(1.02, now_mono_s=11.1)
    assert not gate.holding  # rig time runs on: the rig's own watchdog acts
    gate.on_reply(0.5, cmd_seq=0, now_mono_s=12.0)  # the controller answers again (late)
    gate.acked(1.04, now_mono_s=12.1)
    assert gate.holding


def test_the_controller_token_going_releases_at_once() -> None:
    gate = _gate()
    gate.acked(1.0, now_mono_s=10.0)
    assert gate.on_controller(False, 10.1)
    assert not gate.holding and gate.stats.controller_gone == 1
    gate.acked(1.02, now_mono_s=10.2)
    assert not gate.holding


def test_a_lockstep_clock_may_stand_still_but_not_forever() -> None:
    gate = _gate()
    gate.acked(1.0, now_mono_s=10.0)
    assert not gate.clock_expected(100.0)  # held: the rig waits for us
    gate.on_reply(1.0, 0, 10.5)
    assert gate.ready(0, 10.5)
    assert not gate.clock_expected(10.5 + CFG.clock_timeout_s - 0.1)
    assert gate.clock_expected(10.5 + CFG.clock_timeout_s)
    free = LockstepGate(CFG)
    free.on_clock(False, 0.0)
    assert free.clock_expected(0.0)  # a real rig: the gateway's own clock rules apply


def test_speed_option_takes_max() -> None:
    assert parse_speed("max") == float("inf") and parse_speed("2.5") == 2.5
    for bad in ("0", "-1", "fast"):
        with pytest.raises(Exception, match="must be"):
            parse_speed(bad)


# --- the simrig on a real python-can bus -----------------------------------------------------------
class _Gateway:
    """The gateway's side of the bus, by hand: reads the rig's frames, sends commands and ACKs."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.codec = RigCodec()
        self.tx = TxCounter()

    def send(self, name: str, signals: dict[str, float]) -> None:
        self.bus.send(self.codec.encode_message(name, signals, self.tx.next(name)))

    def frames(self, timeout_s: float = 0.2) -> list[tuple[str, dict[str, float]]]:
        out = []
        while (msg := self.bus.recv(timeout_s)) is not None:
            frame = self.codec.decode_message(msg)
            out.append((frame.name, frame.signals))
            timeout_s = 0.02
        return out


def _node(channel: str) -> SimRigNode:
    return SimRigNode(can.Bus(interface="virtual", channel=channel), LabRig(rng=1), speed=float("inf"))


def test_the_rig_waits_for_the_ack_and_leaves_later_commands_to_the_next_step() -> None:
    channel = f"lockstep-{uuid.uuid4().hex[:8]}"
    gw = _Gateway(channel)
    node = _node(channel)
    runner = LockstepRunner(node, ack_timeout_s=5.0)
    try:
        started = threading.Event()
        t = threading.Thread(target=lambda: started.set() if runner.start(timeout_s=5.0) else None)
        t.start()
        hello = gw.frames()
        assert hello and {name for name, _ in hello} == {"RIG_CLOCK"}  # nothing but the clock at start
        assert hello[0][1]["lockstep"] == 1 and hello[0][1]["time"] == 0.0
        gw.send("STEP_ACK", {"time": 0.0})
        t.join(5.0)
        assert started.is_set() and node.steps == 0

        stepper = threading.Thread(target=runner.step)
        stepper.start()
        step1 = gw.frames()
        assert [n for n, _ in step1][0] == "RIG_CLOCK" and step1[0][1]["time"] == pytest.approx(0.02)
        assert stepper.is_alive()  # waiting for its ACK: rig time stands still
        # The step's answer: a top-drive command, the ACK, then a command for the *next* step.
        gw.send("TOPDRIVE_CMD", {"rpm_setpoint": 100.0, "enable": 1, "reset": 0})
        gw.send("STEP_ACK", {"time": 0.02})
        gw.send("TOPDRIVE_CMD", {"rpm_setpoint": 200.0, "enable": 1, "reset": 0})
        stepper.join(5.0)
        assert not stepper.is_alive()
        assert node.rig._rpm_sp == 100.0  # the frame after the ACK is still on the bus
        assert node.counters.rx_commands == 1 and runner.counters.acks == 2
    finally:
        node.bus.shutdown()
        gw.bus.shutdown()


def test_without_an_ack_rig_time_runs_on_and_the_drive_watchdog_trips_in_rig_time() -> None:
    channel = f"lockstep-{uuid.uuid4().hex[:8]}"
    gw = _Gateway(channel)
    node = _node(channel)
    runner = LockstepRunner(node, ack_timeout_s=0.2)
    try:
        gw.send("HOIST_CMD", {"velocity_setpoint": 0.0, "enable": 1, "reset": 0})
        runner.step()  # applies nothing yet: the command waits on the bus for the step's receive
        assert runner.counters.ack_timeouts == 1 and not runner.waiting
        assert node.counters.rx_commands == 1  # received while waiting for the ACK
        for _ in range(10):  # 200 ms of rig time, flat out: the gateway is gone
            runner.step()
        assert node.counters.command_timeouts["HOIST_CMD"] == 1
        gw.send("STEP_ACK", {"time": 0.0})  # any ACK: the gateway is back, wait for it again
        runner.step()
        assert runner.waiting and runner.counters.stale_acks == 1
    finally:
        node.bus.shutdown()
        gw.bus.shutdown()
