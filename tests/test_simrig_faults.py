"""``simrig run --fault KIND@T``: spec parsing, the pure schedule, and each kind as the bus shows it.

The node is stepped by the test on a python-can virtual bus (one 20 ms rig step per ``step()``);
nothing sleeps.
"""

from __future__ import annotations

from collections.abc import Iterator

import can
import pytest

from gateway.contract.codec import DecodedFrame, RigCodec, TxCounter
from gateway.contract.errors import ConfigError
from simrig.cli import main
from simrig.drive import DriveState, HoistFault, TopdriveFault
from simrig.faults import CLOCK_JUMP_S, FAULT_KINDS, Fault, FaultAction, FaultSchedule, parse_fault
from simrig.node import SimRigNode
from simrig.plant import LabRig, LabRigConfig

CODEC = RigCodec()


# --- parsing ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_every_kind_parses_with_its_time(kind: str) -> None:
    assert parse_fault(f"{kind}@12.5") == Fault(kind, 12.5, None)


def test_duration_is_optional_and_in_rig_seconds() -> None:
    f = parse_fault("clock-freeze@3+1.5")
    assert (f.kind, f.start_s, f.duration_s, f.end_s) == ("clock-freeze", 3.0, 1.5, 4.5)
    assert f.active(3.0) and f.active(4.49) and not f.active(4.5) and not f.active(2.99)
    assert parse_fault("estop-press@0").end_s == float("inf")


@pytest.mark.parametrize(("spec", "needle"), [
    ("clock-freze@3", "unknown kind 'clock-freze'"),
    ("status-silent@3", "unknown kind 'status-silent'"),
    ("drive-fault:pump@3", "unknown kind"),
    ("clock-stop", "expected KIND@T"),
    ("clock-stop@", "expected KIND@T"),
    ("clock-stop@x", "is not a number"),
    ("clock-stop@-1", ">= 0"),
    ("clock-stop@nan", "finite"),
    ("clock-stop@1+0", "> 0"),
    ("clock-stop@1+inf", "finite"),
    ("drive-fault:hoist@1+2", "takes no +D"),
])
def test_bad_specs_raise_a_config_error_naming_the_problem(spec: str, needle: str) -> None:
    with pytest.raises(ConfigError, match="--fault") as info:
        parse_fault(spec)
    assert needle in str(info.value)


@pytest.mark.parametrize("command", ["run", "bench"])
def test_cli_bad_fault_is_one_error_line_before_anything_starts(command: str,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    extra = ["--serve-can", "127.0.0.1:0"] if command == "run" else ["--out", "/nonexistent/never-created"]
    assert main([command, *extra, "--fault", "clock-stop@1", "--fault", "clock-stopp@2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --fault 'clock-stopp@2': unknown kind")


def test_bench_passes_every_fault_to_the_simrig(tmp_path) -> None:
    from simrig.bench import BenchOptions, commands

    opts = BenchOptions(faults=["clock-freeze@30", "status-silent:hoist@40+2"])
    argv = commands(opts, tmp_path, can_port=12345)["simrig"]
    assert "--fault=clock-freeze@30" in argv and "--fault=status-silent:hoist@40+2" in argv
    assert not any(a.startswith("--fault") for a in commands(BenchOptions(), tmp_path, 12345)["simrig"])


# --- the pure schedule ---------------------------------------------------------------------------
def test_clock_freeze_holds_then_counts_on_from_the_frozen_value() -> None:
    s = FaultSchedule.parse(["clock-freeze@2+3"])
    assert [s.clock_time(t) for t in (1.0, 2.0, 3.0, 4.99, 5.0, 6.0)] == [1.0, 2.0, 2.0, 2.0, 2.0, 3.0]
    forever = FaultSchedule.parse(["clock-freeze@2"])
    assert forever.clock_time(1000.0) == 2.0


def test_clock_jumps_move_the_reported_time_by_the_jump() -> None:
    s = FaultSchedule.parse(["clock-back@10", "clock-forward@20+5"])
    assert s.clock_time(9.98) == 9.98
    assert s.clock_time(10.0) == pytest.approx(10.0 - CLOCK_JUMP_S)
    assert s.clock_time(21.0) == pytest.approx(21.0)  # back and forward cancel
    assert s.clock_time(25.0) == pytest.approx(25.0 - CLOCK_JUMP_S)  # the forward jump ended
    assert FaultSchedule.parse(["clock-back@1"]).clock_time(2.0) == 0.0  # never below 0


def test_speed_silence_overload_and_events() -> None:
    s = FaultSchedule.parse(["clock-speed0@1+1", "status-silent:loadcell@2", "loadcell-overload@3+0.5",
                             "estop-press@4+1", "drive-fault:topdrive@6", "clock-stop@7+0.1"])
    assert s.clock_speed(0.5, 4.0) == 4.0 and s.clock_speed(1.5, 4.0) == 0.0 and s.clock_speed(2.0, 4.0) == 4.0
    assert not s.silenced("LOADCELL", 1.99) and s.silenced("LOADCELL", 2.0) and s.silenced("LOADCELL", 1e6)
    assert not s.silenced("HOIST_STATUS", 2.5)
    assert s.silenced("RIG_CLOCK", 7.05) and not s.silenced("RIG_CLOCK", 7.1)
    assert s.overload(3.2) and not s.overload(3.5)
    assert s.events(3.98, 4.0) == [FaultAction.PRESS_ESTOP] and s.events(4.99, 5.01) == [FaultAction.RELEASE_ESTOP]
    assert s.events(5.98, 6.0) == [FaultAction.TOPDRIVE_DRIVE_FAULT] and s.events(6.0, 6.02) == []
    assert [line.split()[1] for line in s.changes(0.98, 1.0)] == ["clock-speed0@1+1"]
    assert not FaultSchedule() and s


# --- each kind on the bus ------------------------------------------------------------------------
class Master:
    """Sends fresh commands every step (so no command watchdog trips) and keeps the node's frames."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.tx = TxCounter()
        self.steps: list[dict[str, DecodedFrame]] = []

    def command(self, reset: bool = False) -> None:
        for name, sp in (("HOIST_CMD", "velocity_setpoint"), ("TOPDRIVE_CMD", "rpm_setpoint")):
            signals = {sp: 0.001 if name == "HOIST_CMD" else 50.0, "enable": 1, "reset": int(reset)}
            self.bus.send(CODEC.encode_message(name, signals, self.tx.next(name)))

    def collect(self) -> dict[str, DecodedFrame]:
        got: dict[str, DecodedFrame] = {}
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            frame = CODEC.decode_message(msg)
            got[frame.name] = frame
        self.steps.append(got)
        return got


@pytest.fixture
def bus_pair(can_channel: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    a = can.Bus(interface="virtual", channel=can_channel)
    b = can.Bus(interface="virtual", channel=can_channel)
    try:
        yield a, b
    finally:
        a.shutdown()
        b.shutdown()


def run_node(bus_pair: tuple[can.BusABC, can.BusABC], specs: list[str], steps: int,
             reset_at_step: int | None = None) -> tuple[SimRigNode, list[dict[str, DecodedFrame]]]:
    """Step a node with ``specs`` for ``steps`` steps (a fresh command before each); frames per step."""
    node = SimRigNode(bus_pair[0], LabRig(LabRigConfig(initial_block_pos_m=0.5), rng=1), speed=2.0,
                      faults=FaultSchedule.parse(specs))
    master = Master(bus_pair[1])
    for i in range(steps):
        master.command(reset=i == reset_at_step)
        node.step()
        master.collect()
    return node, master.steps


def step_time(i: int) -> float:
    """True rig time stamped in the frames of step ``i`` (0-based): the time after the step."""
    return round(0.02 * (i + 1), 3)


def test_clock_freeze_keeps_the_frames_coming_with_a_frozen_time(bus_pair) -> None:
    _, steps = run_node(bus_pair, ["clock-freeze@0.4+0.4"], 60)
    times = [s["RIG_CLOCK"].signals["time"] for s in steps]
    assert times[:19] == pytest.approx([step_time(i) for i in range(19)])
    assert set(times[19:39]) == {0.4} and len(times) == 60  # frozen, but every step still sends one
    assert times[40] == pytest.approx(0.42) and times[-1] == pytest.approx(step_time(59) - 0.4)


def test_clock_back_and_forward_jump_by_clock_jump_s(bus_pair) -> None:
    _, steps = run_node(bus_pair, ["clock-forward@0.2+0.2", "clock-back@0.6"], 40)
    times = [s["RIG_CLOCK"].signals["time"] for s in steps]
    assert times[8] == pytest.approx(0.18) and times[9] == pytest.approx(0.2 + CLOCK_JUMP_S)
    assert times[19] == pytest.approx(0.4)  # the forward jump ended: back on true time
    assert times[28] == pytest.approx(0.58) and times[29] == 0.0  # 0.6 - 5 s, held at 0 (never negative)


def test_clock_stop_silences_only_rig_clock_and_speed0_only_the_speed(bus_pair) -> None:
    _, steps = run_node(bus_pair, ["clock-stop@0.2+0.2", "clock-speed0@0.6"], 40)
    assert ["RIG_CLOCK" in s for s in steps] == [i < 9 or i >= 19 for i in range(40)]
    assert all("HOIST_STATUS" in s and "LOADCELL" in s for s in steps)
    speeds = [s["RIG_CLOCK"].signals["speed"] for s in steps if "RIG_CLOCK" in s]
    assert speeds[:19] == [2.0] * 19 and set(speeds[19:]) == {0.0}  # from the frame stamped 0.6 s
    assert steps[-1]["RIG_CLOCK"].signals["time"] == pytest.approx(0.8)  # time still counts


@pytest.mark.parametrize(("kind", "frame"), [
    ("interlocks-silent", "INTERLOCKS"), ("status-silent:hoist", "HOIST_STATUS"),
    ("status-silent:topdrive", "TOPDRIVE_STATUS"), ("status-silent:loadcell", "LOADCELL"),
])
def test_silent_frames_stop_for_the_duration_and_come_back(bus_pair, kind: str, frame: str) -> None:
    node, steps = run_node(bus_pair, [f"{kind}@0.2+0.3"], 30)
    assert [frame in s for s in steps] == [i < 9 or i >= 24 for i in range(30)]
    assert all("RIG_CLOCK" in s for s in steps)
    assert node.counters.command_timeouts == {}  # the rig itself carried on normally


def test_loadcell_overload_sets_the_bit_for_its_window(bus_pair) -> None:
    _, steps = run_node(bus_pair, ["loadcell-overload@0.2+0.2"], 20)
    assert [int(s["LOADCELL"].signals["overload"]) for s in steps] == [int(9 <= i < 19) for i in range(20)]
    assert all(s["LOADCELL"].signals["hookload"] < 100.0 for s in steps)  # the reading itself is unchanged


def test_estop_press_stops_the_drives_until_release_and_reset(bus_pair) -> None:
    node, steps = run_node(bus_pair, ["estop-press@0.2+0.2"], 40, reset_at_step=30)
    estop = [int(s["INTERLOCKS"].signals["estop"]) for s in steps]
    assert estop == [int(9 <= i < 19) for i in range(40)]  # from the frames stamped 0.2 s
    hoist_states = [int(s["HOIST_STATUS"].signals["state"]) for s in steps]
    assert hoist_states[8] == DriveState.ENABLED and hoist_states[9] == DriveState.ESTOP
    assert hoist_states[25] == DriveState.ESTOP  # released, but no reset yet
    assert hoist_states[-1] == DriveState.ENABLED
    assert steps[12]["HOIST_STATUS"].signals["velocity"] == 0.0


@pytest.mark.parametrize(("axis", "status", "bit"), [("hoist", "HOIST_STATUS", HoistFault.DRIVE_FAULT),
                                                     ("topdrive", "TOPDRIVE_STATUS", TopdriveFault.DRIVE_FAULT)])
def test_drive_fault_latches_until_a_reset(bus_pair, axis: str, status: str, bit: int) -> None:
    _, steps = run_node(bus_pair, [f"drive-fault:{axis}@0.2"], 40, reset_at_step=30)
    faults = [int(s[status].signals["fault"]) & bit for s in steps]
    states = [int(s[status].signals["state"]) for s in steps]
    assert faults == [bit if 9 <= i < 30 else 0 for i in range(40)]
    assert states[8] == DriveState.ENABLED and set(states[9:30]) == {DriveState.FAULT}
    assert states[-1] == DriveState.ENABLED
