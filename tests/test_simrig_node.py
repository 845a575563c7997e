"""SimRigNode on a python-can virtual bus: frames, cycle times, commands, watchdogs, e-stop, bad frames.

The test plays the rig's master on a second virtual bus of the same channel and drives the node
by calling ``step()`` (one 20 ms rig step each); nothing sleeps.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections import Counter, defaultdict
from collections.abc import Iterator

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.contract.codec import DecodedFrame, RigCodec, TxCounter, crc8_sae_j1850
from gateway.contract.errors import ConfigError
from simrig.drive import DriveState, HoistFault, TopdriveFault
from simrig.node import SimRigNode
from simrig.plant import LabRig, LabRigConfig

CODEC = RigCodec()


class Master:
    """The rig's master on the bus: sends commands, collects the node's frames."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.tx = TxCounter()
        self.frames: dict[str, list[DecodedFrame]] = defaultdict(list)

    def send(self, name: str, **signals: float) -> None:
        self.bus.send(CODEC.encode_message(name, signals, self.tx.next(name)))

    def hoist(self, velocity: float = 0.0, enable: bool = True, reset: bool = False) -> None:
        self.send("HOIST_CMD", velocity_setpoint=velocity, enable=enable, reset=reset)

    def topdrive(self, rpm: float = 0.0, enable: bool = True, reset: bool = False) -> None:
        self.send("TOPDRIVE_CMD", rpm_setpoint=rpm, enable=enable, reset=reset)

    def drain(self) -> dict[str, list[DecodedFrame]]:
        got: dict[str, list[DecodedFrame]] = defaultdict(list)
        for _ in range(100_000):
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            frame = CODEC.decode_message(msg)
            got[frame.name].append(frame)
            self.frames[frame.name].append(frame)
        return got

    def last(self, name: str) -> dict[str, float]:
        self.drain()
        return self.frames[name][-1].signals


@pytest.fixture
def rig() -> LabRig:
    return LabRig(LabRigConfig(initial_block_pos_m=0.5), rng=1)


@pytest.fixture
def node_and_master(can_channel: str, rig: LabRig) -> Iterator[tuple[SimRigNode, Master]]:
    node_bus = can.Bus(interface="virtual", channel=can_channel)
    master_bus = can.Bus(interface="virtual", channel=can_channel)
    try:
        yield SimRigNode(node_bus, rig, speed=3.0), Master(master_bus)
    finally:
        node_bus.shutdown()
        master_bus.shutdown()


def drive(node: SimRigNode, master: Master, steps: int, velocity: float = 0.0, rpm: float = 0.0,
          reset: bool = False) -> None:
    for _ in range(steps):
        master.hoist(velocity, reset=reset)
        master.topdrive(rpm, reset=reset)
        node.step()


def test_frames_follow_dbc_cycle_times_with_counter_and_crc(node_and_master) -> None:
    node, master = node_and_master
    for _ in range(50):
        node.step()
    got = master.drain()  # CODEC.decode_message checks id, length, CRC and ranges
    counts = {name: len(frames) for name, frames in got.items()}
    assert counts == {"RIG_CLOCK": 50, "INTERLOCKS": 50, "HOIST_STATUS": 50, "TOPDRIVE_STATUS": 50,
                      "LOADCELL": 50, "PUMP_STATUS": 10}
    for frames in got.values():
        assert [f.counter for f in frames] == list(range(len(frames)))
    clock = got["RIG_CLOCK"]
    assert [round(f.signals["time"], 3) for f in clock] == [round(0.02 * (i + 1), 3) for i in range(50)]
    assert clock[-1].signals["speed"] == pytest.approx(3.0)
    assert node.counters.tx_frames == 260 and node.counters.bad_total == 0


def test_counters_roll_over_mod_256(node_and_master) -> None:
    node, master = node_and_master
    for _ in range(300):
        node.step()
    counters = [f.counter for f in master.drain()["LOADCELL"]]
    assert counters[255] == 255 and counters[256] == 0 and counters[-1] == 299 % 256


def test_commands_move_the_hoist_and_spin_the_top_drive(node_and_master) -> None:
    node, master = node_and_master
    drive(node, master, 100, velocity=0.01, rpm=150.0)
    hoist = master.last("HOIST_STATUS")
    top = master.last("TOPDRIVE_STATUS")
    assert hoist["state"] == DriveState.ENABLED and hoist["velocity"] == pytest.approx(0.01, abs=1e-4)
    assert hoist["position"] == pytest.approx(0.5 + 0.01 * 2.0, abs=1.5e-3)  # velocity-loop lag only
    assert top["state"] == DriveState.ENABLED and top["rpm"] == pytest.approx(150.0, abs=5.0)
    assert node.counters.rx_commands == 200 and node.counters.missed_commands == 0


def test_enable_zero_is_a_quick_stop(node_and_master) -> None:
    node, master = node_and_master
    drive(node, master, 20, velocity=0.02)
    master.hoist(0.02, enable=False)
    node.step()
    hoist = master.last("HOIST_STATUS")
    assert hoist["velocity"] == 0.0 and hoist["state"] == DriveState.DISABLED


def test_command_timeout_holds_hoist_ramps_top_drive_and_latches_fault(node_and_master) -> None:
    node, master = node_and_master
    drive(node, master, 150, velocity=0.005, rpm=200.0)
    master.drain()
    steps_to_fault = None
    for i in range(1, 40):  # the master goes silent
        node.step()
        if master.last("HOIST_STATUS")["fault"] != 0:
            steps_to_fault = i
            break
    # The last command was applied at the start of the last driven step; the frames of silent
    # step i are stamped (i + 1) steps later. The hold must show in the frames stamped 100 ms on.
    assert steps_to_fault is not None and (steps_to_fault + 1) * node.STEP_S == pytest.approx(0.100)
    hoist, top = master.last("HOIST_STATUS"), master.last("TOPDRIVE_STATUS")
    assert hoist["velocity"] == 0.0 and hoist["state"] == DriveState.FAULT
    assert int(hoist["fault"]) & HoistFault.COMM_TIMEOUT
    assert top["state"] == DriveState.FAULT and int(top["fault"]) & TopdriveFault.COMM_TIMEOUT
    rpm_at_fault = top["rpm"]
    for _ in range(10):
        node.step()
    assert 100.0 < master.last("TOPDRIVE_STATUS")["rpm"] < rpm_at_fault - 50.0  # ramping, not dropping
    for _ in range(50):
        node.step()
    assert master.last("TOPDRIVE_STATUS")["rpm"] == 0.0
    assert node.counters.command_timeouts == Counter({"HOIST_CMD": 1, "TOPDRIVE_CMD": 1})

    drive(node, master, 10, velocity=0.005, rpm=200.0)  # back, but without a reset: still latched
    assert master.last("HOIST_STATUS")["state"] == DriveState.FAULT
    drive(node, master, 1, velocity=0.005, rpm=200.0, reset=True)  # rising edge of reset
    drive(node, master, 20, velocity=0.005, rpm=200.0)
    hoist = master.last("HOIST_STATUS")
    assert hoist["state"] == DriveState.ENABLED and hoist["fault"] == 0
    assert hoist["velocity"] == pytest.approx(0.005, abs=1e-4)
    assert master.last("TOPDRIVE_STATUS")["state"] == DriveState.ENABLED


def test_estop_stops_both_axes_until_released_and_reset(node_and_master) -> None:
    node, master = node_and_master
    drive(node, master, 100, velocity=0.01, rpm=200.0)
    node.press_estop()
    drive(node, master, 1, velocity=0.01, rpm=200.0)
    assert master.last("INTERLOCKS")["estop"] == 1
    hoist = master.last("HOIST_STATUS")
    assert hoist["state"] == DriveState.ESTOP and hoist["velocity"] == 0.0
    assert master.last("TOPDRIVE_STATUS")["state"] == DriveState.ESTOP
    drive(node, master, 5, velocity=0.01, rpm=200.0)
    assert master.last("TOPDRIVE_STATUS")["rpm"] == 0.0
    drive(node, master, 1, reset=True, velocity=0.01, rpm=200.0)  # reset while pressed: ignored
    node.release_estop()
    drive(node, master, 10, velocity=0.01, rpm=200.0)
    assert master.last("INTERLOCKS")["estop"] == 0
    assert master.last("HOIST_STATUS")["state"] == DriveState.ESTOP
    drive(node, master, 1, reset=True, velocity=0.01, rpm=200.0)
    drive(node, master, 20, velocity=0.01, rpm=200.0)
    assert master.last("HOIST_STATUS")["state"] == DriveState.ENABLED
    assert master.last("HOIST_STATUS")["velocity"] == pytest.approx(0.01, abs=1e-4)
    assert master.last("TOPDRIVE_STATUS")["state"] == DriveState.ENABLED


def _with_crc(data: bytes | bytearray) -> bytes:
    data = bytearray(data)
    data[-1] = crc8_sae_j1850(bytes(data[:-1]))
    return bytes(data)


def test_bad_frames_are_counted_by_kind_and_never_move_the_rig(node_and_master) -> None:
    node, master = node_and_master
    hoist_id = CODEC.frame_id("HOIST_CMD")
    good = bytearray(CODEC.encode("HOIST_CMD", {"velocity_setpoint": 0.05, "enable": 1, "reset": 0}, counter=0))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    too_fast = bytearray(good)
    too_fast[0:4] = int(0.5 / 1e-7).to_bytes(4, "little", signed=True)  # 0.5 m/s, outside [-0.06, 0.06]
    frames = [
        can.Message(arbitration_id=hoist_id, data=bytes(bad_crc), is_extended_id=False),
        can.Message(arbitration_id=hoist_id, data=bytes(good[:7]), is_extended_id=False),
        can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False),
        can.Message(arbitration_id=hoist_id, data=bytes(good), is_extended_id=True),
        can.Message(arbitration_id=hoist_id, data=_with_crc(too_fast), is_extended_id=False),
    ]
    for msg in frames:
        master.bus.send(msg)
    node.step()
    assert node.counters.bad_frames == Counter(
        {"CrcError": 1, "FrameLengthError": 1, "UnknownFrameError": 2, "SignalRangeError": 1})
    master.bus.send(can.Message(arbitration_id=hoist_id, data=bytes(good), is_extended_id=False))
    master.bus.send(can.Message(arbitration_id=hoist_id, data=bytes(good), is_extended_id=False))  # replay
    node.step()
    assert node.counters.bad_frames["CounterError"] == 1 and node.counters.rx_commands == 1
    master.tx.next("HOIST_CMD")  # counter 0 was used by the frames built by hand
    master.hoist(0.0, enable=False)
    for _ in range(10):
        node.step()
    assert node.rig.state.block_pos_true_m == pytest.approx(0.5, abs=0.05 * 0.02)  # one step of the one good frame


def test_foreign_rig_frames_are_ignored(node_and_master) -> None:
    node, master = node_and_master
    master.send("HOIST_STATUS", position=1.0, velocity=0.0, state=1, fault=0)
    node.step()
    assert node.counters.rx_foreign == 1 and node.counters.bad_total == 0


def test_pump_command_sets_flow(node_and_master) -> None:
    node, master = node_and_master
    for _ in range(250):
        master.send("PUMP_CMD", flow_setpoint=10.0, enable=1)
        node.step()
    pump = master.last("PUMP_STATUS")
    assert pump["state"] == 1 and pump["flow"] == pytest.approx(10.0, abs=0.3) and pump["pressure"] > 1.0


def test_pump_stops_without_pump_cmd_for_its_timeout(node_and_master) -> None:
    node, master = node_and_master
    for i in range(100):  # PUMP_CMD at its DBC cycle (every 5th step), pump running
        if i % 5 == 0:
            master.send("PUMP_CMD", flow_setpoint=10.0, enable=1)
        node.step()
    assert node.rig.state.pump_state == 1
    t_last = node.rig_time_s - 5 * SimRigNode.STEP_S  # the last PUMP_CMD was applied 5 steps ago
    while node.rig.state.pump_state == 1 and node.rig_time_s < t_last + 2.0:
        node.step()
    assert node.rig.state.pump_state != 1, "the pump kept running without PUMP_CMD"
    assert node.rig_time_s - t_last <= SimRigNode.PUMP_TIMEOUT_S + 2 * SimRigNode.STEP_S
    assert node.counters.command_timeouts["PUMP_CMD"] == 1
    master.send("PUMP_CMD", flow_setpoint=10.0, enable=1)  # no latch: the next command starts it again
    node.step()
    assert node.rig.state.pump_state == 1


def test_run_paces_rig_time_to_wall_time_times_speed(can_channel: str) -> None:
    with can.Bus(interface="virtual", channel=can_channel) as bus:
        node = SimRigNode(bus, LabRig(rng=0), speed=10.0)
        start = time.monotonic()
        assert node.run(duration_s=1.0) == 50
        wall = time.monotonic() - start
        assert node.rig_time_s == pytest.approx(1.0)
        assert 0.09 <= wall < 3.0  # 1 s of rig time at speed 10 is 0.1 s of wall time

        fast = SimRigNode(bus, LabRig(rng=0), speed=1e6)  # faster than possible: runs flat out
        assert fast.run(duration_s=2.0) == 100

        stop = threading.Event()
        stop.set()
        assert SimRigNode(bus, LabRig(rng=0)).run(stop=stop) == 0


def test_run_stops_on_event_from_another_thread(can_channel: str) -> None:
    with can.Bus(interface="virtual", channel=can_channel) as bus:
        node = SimRigNode(bus, LabRig(rng=0), speed=20.0)
        stop = threading.Event()
        timer = threading.Timer(0.2, stop.set)
        timer.start()
        try:
            steps = node.run(duration_s=600.0, stop=stop)
        finally:
            timer.cancel()
        assert 0 < steps < 600 / node.STEP_S


def test_speed_must_be_positive(can_channel: str) -> None:
    with can.Bus(interface="virtual", channel=can_channel) as bus, pytest.raises(ConfigError, match="speed"):
        SimRigNode(bus, LabRig(), speed=0.0)


def test_run_holds_rig_time_for_a_late_master_but_trips_on_a_silent_one(can_channel: str) -> None:
    with can.Bus(interface="virtual", channel=can_channel) as node_bus, \
            can.Bus(interface="virtual", channel=can_channel) as master_bus:
        node = SimRigNode(node_bus, LabRig(rng=0), speed=100.0)  # 100 ms rig = 1 ms wall
        master = Master(master_bus)
        stop = threading.Event()
        runner = threading.Thread(target=node.run, kwargs={"duration_s": 600.0, "stop": stop}, daemon=True)
        master.hoist(0.0)
        master.topdrive(0.0)
        runner.start()
        try:
            wall_start = time.monotonic()
            for _ in range(15):  # a master that only manages one command per 30 ms of wall time
                master.hoist(0.0)
                master.topdrive(0.0)
                silent_since = time.monotonic()
                stop.wait(0.03)
            wall = time.monotonic() - wall_start
            assert node.counters.command_timeouts == Counter()
            assert node.counters.late_master_waits > 0
            assert node.rig_time_s < 0.2 * wall * node.speed  # rig time was held, not run at 100x
            for _ in range(400):
                if sum(node.counters.command_timeouts.values()) == 2:
                    break
                stop.wait(0.005)
            assert node.counters.command_timeouts == Counter({"HOIST_CMD": 1, "TOPDRIVE_CMD": 1})
            assert time.monotonic() - silent_since >= 0.09  # at least the real drive's 100 ms of wall time
        finally:
            stop.set()
            runner.join(timeout=10)


@settings(max_examples=150, deadline=None)
@given(frames=st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8), st.booleans()),
                       min_size=1, max_size=20))
def test_garbage_frames_never_crash_the_node_or_move_the_rig(frames: list[tuple[int, bytes, bool]]) -> None:
    channel = f"rigbus-test-{uuid.uuid4().hex[:12]}"
    with can.Bus(interface="virtual", channel=channel) as node_bus, \
            can.Bus(interface="virtual", channel=channel) as master_bus:
        node = SimRigNode(node_bus, LabRig(LabRigConfig(initial_block_pos_m=0.5), rng=0))
        for frame_id, data, extended in frames:
            master_bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended,
                                        check=True))
        for _ in range(3):
            node.step()
        c = node.counters
        assert c.rx_frames == len(frames) == c.bad_total + c.rx_foreign + c.rx_commands
        if c.rx_commands == 0:  # nothing passed the codec: nothing may move
            s = node.rig.state
            assert s.block_pos_true_m == 0.5 and s.rpm_true == 0.0 and s.flow_lpm == 0.0


def test_same_seed_same_commands_same_frames() -> None:
    def record(seed: int) -> list[tuple[int, bytes]]:
        channel = f"rigbus-test-{uuid.uuid4().hex[:12]}"
        with can.Bus(interface="virtual", channel=channel) as node_bus, \
                can.Bus(interface="virtual", channel=channel) as master_bus:
            node = SimRigNode(node_bus, LabRig(LabRigConfig(initial_block_pos_m=0.84), rng=seed))
            master = Master(master_bus)
            out = []
            for i in range(300):
                master.hoist(0.002 if i < 250 else 0.0)
                master.topdrive(200.0)
                node.step()
                for _ in range(20):
                    msg = master_bus.recv(timeout=0.0)
                    if msg is None:
                        break
                    out.append((msg.arbitration_id, bytes(msg.data)))
            return out

    first = record(21)
    assert len(first) == 300 * 5 + 60 and first == record(21)
    assert first != record(22)
