"""Control core (pure): cycle timing whatever the frame order, auto-reset, fuzzed commands never act."""

from __future__ import annotations

import msgpack
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.commands import CommandKind
from gateway.config import GatewayConfig
from gateway.contract.codec import RigCodec
from gateway.contract.payloads import HoistCommand, HoistMode
from gateway.control import ControlCore

CODEC = RigCodec()


def frames(t: float, hoist_fault: int = 0, hoist_state: int = 1, hookload: float = 30.0) -> dict:
    values = {
        "RIG_CLOCK": {"time": t, "speed": 1.0},
        "INTERLOCKS": {"upper_limit": 0, "lower_limit": 0, "estop": 0, "target_depth": 0},
        "HOIST_STATUS": {"position": 0.5, "velocity": 0.0, "state": hoist_state, "fault": hoist_fault},
        "TOPDRIVE_STATUS": {"rpm": 0.0, "torque": 0.0, "state": 1, "fault": 0},
        "LOADCELL": {"hookload": hookload, "overload": 0},
    }
    return {name: CODEC.decode(CODEC.frame_id(name), CODEC.encode(name, v, counter=int(t * 50) % 256))
            for name, v in values.items()}


def feed(core: ControlCore, t: float, order: tuple[str, ...], **kw: float) -> int:
    f = frames(t, **kw)
    return sum(len(core.ingest(f[name], t)) for name in order)  # the gateway's clock runs with the rig's


CLOCK_FIRST = ("RIG_CLOCK", "INTERLOCKS", "HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL")
CLOCK_LAST = ("INTERLOCKS", "HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL", "RIG_CLOCK")


def test_one_cycle_per_step_whatever_the_frame_order() -> None:
    for order in (CLOCK_FIRST, CLOCK_LAST):
        core = ControlCore(GatewayConfig())
        cycles = sum(feed(core, round(0.02 * i, 3), order) for i in range(1, 51))
        assert cycles in (49, 50) and core.meas_seq == cycles  # clock-last: the first clock has no data yet


def test_cycle_waits_for_the_steps_data_then_runs_on_its_last_frame() -> None:
    core = ControlCore(GatewayConfig())
    f = frames(1.0, hookload=42.0)
    assert core.ingest(f["RIG_CLOCK"], 1.0) == [] and core.ingest(f["HOIST_STATUS"], 1.0) == []
    assert core.ingest(f["TOPDRIVE_STATUS"], 1.0) == []
    (commands, meas), = core.ingest(f["LOADCELL"], 1.0)
    assert meas is not None and meas.t == 1.0 and meas.hookload_kg == 42.0
    assert commands.hoist is not None and commands.hoist["velocity_setpoint"] == 0.0


def test_lost_status_frame_cycle_is_flushed_by_the_next_clock() -> None:
    core = ControlCore(GatewayConfig())
    f = frames(1.0)
    core.ingest(f["RIG_CLOCK"], 1.0)
    core.ingest(f["HOIST_STATUS"], 1.0)  # TOPDRIVE_STATUS and LOADCELL lost
    results = core.ingest(frames(1.02)["RIG_CLOCK"], 1.02)
    assert len(results) == 1 and results[0][1].t == 1.0


def test_comm_timeout_only_fault_is_reset_automatically_other_faults_are_not() -> None:
    core = ControlCore(GatewayConfig())
    pulses = []
    for i in range(1, 40):
        f = frames(round(0.02 * i, 3), hoist_fault=0b1, hoist_state=2)
        for name in CLOCK_FIRST:
            for commands, _ in core.ingest(f[name], 0.02 * i):
                pulses.append(commands.hoist["reset"])
    assert 1 in pulses and core.auto_resets >= 1
    core2 = ControlCore(GatewayConfig())
    for i in range(1, 40):
        f = frames(round(0.02 * i, 3), hoist_fault=0b1001, hoist_state=2)  # comm_timeout + overload
        for name in CLOCK_FIRST:
            core2.ingest(f[name], 0.02 * i)
    assert core2.auto_resets == 0 and str(core2.decision.state) == "SAFE_STOP"


values = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=8),
                   st.binary(max_size=8), st.sampled_from(["wob", "velocity", "hold"]))
payloads = st.one_of(
    st.binary(max_size=40),
    st.dictionaries(st.sampled_from(["mode", "seq", "t", "wob_kg", "velocity_m_s", "rpm", "active"]), values,
                    max_size=6).map(lambda d: msgpack.packb(d, use_bin_type=True)),
)


@settings(max_examples=200, deadline=None)
@given(kind=st.sampled_from([CommandKind.HOIST, CommandKind.TOPDRIVE]), data=payloads)
def test_fuzzed_commands_never_crash_and_rejected_ones_never_move(kind: CommandKind, data: bytes) -> None:
    core = ControlCore(GatewayConfig())
    feed(core, 1.0, CLOCK_FIRST)
    verdict = core.on_command(kind, data, 1.0)
    commands = core.drive_commands(0.0)
    if not verdict.accepted:
        assert str(core.decision.state) == "IDLE" and commands.hoist["velocity_setpoint"] == 0.0
        assert core.rpm_target == 0.0 and core.hoist_cmd is None
    else:
        lim = core.cfg.limits
        assert abs(commands.hoist["velocity_setpoint"]) <= lim.max_hoist_speed_m_s
        assert 0.0 <= core.rpm_target <= lim.max_rpm


def test_accepted_velocity_command_goes_out_at_once() -> None:
    core = ControlCore(GatewayConfig())
    feed(core, 1.0, CLOCK_FIRST)
    verdict = core.on_command(CommandKind.HOIST, HoistCommand(HoistMode.VELOCITY, 1, 1.0, velocity_m_s=0.004)
                              .to_payload(), 1.0)
    assert verdict.accepted and core.drive_commands(0.0).hoist["velocity_setpoint"] == 0.004
