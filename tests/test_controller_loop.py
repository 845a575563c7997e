"""The controller loop against the real gateway and simulated rig (one virtual CAN bus, real Zenoh).

The rig and the gateway (manual mode, ``tests/gateway_rig.py``) are stepped by the test; the
controller loop runs in its own thread on a Zenoh session connected to the gateway's, exactly
as the ``controller run`` process does. Each step waits (bounded) until the controller has
handled the measurement, so rig time advances in lock step with it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import msgpack
import pytest
import zenoh
from gateway_rig import RigHarness

from controller.loop import ControllerLoop, tare_outcome
from controller.program import Phase, ProgramStatus
from controller.program_cli import send_program_command
from controller.runconfig import ControllerConfig, build_program
from controller.state_contract import gateway_health, status_payload
from gateway.config import GatewayConfig, Timeouts
from gateway.contract.payloads import (
    ENCODING,
    HoistCommand,
    HoistMode,
    ProgramAction,
    ProgramCommand,
    pack,
    telemetry,
)
from gateway.contract.reports import TareReply


class LoopRig:
    """RigHarness + a ControllerLoop thread + a listener for ``state/controller``."""

    #: Longest wall wait for the controller to handle one measurement, s.
    STEP_WAIT_S = 0.05

    def __init__(self, start: bool = True, **loop_options: Any) -> None:
        # Generous rig-time timeouts: the test thread and the loop thread share one GIL.
        cfg = replace(GatewayConfig(), timeouts=Timeouts(watchdog_s=2.0, command_ttl_s=1.0, future_tolerance_s=0.5))
        self.rig = RigHarness(cfg, seed=3)
        self.rig.gateway.core.tare_kg = 30.0  # the simulated frame weight, as the bench configures it
        self.program = build_program(ControllerConfig())
        if start:
            self.program.start()  # as ``controller run --start``
        self.loop = ControllerLoop(self.rig.client, self.rig.keys, self.program, state_hz=20.0, meas_timeout_s=2.0,
                                   gateway_state_timeout_s=1.0, **loop_options)
        self.states: list[dict[str, Any]] = []
        self._sub = self.rig.client.declare_subscriber(self.rig.keys.state_controller, self._on_state)
        self.result: ProgramStatus | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.states.append(telemetry(sample.payload.to_bytes()))

    def _run(self) -> None:
        self.result = self.loop.run(duration_s=120.0)

    def step(self, n: int = 1) -> None:
        for i in range(n):
            seen = self.loop.stats.meas
            self.rig.step()
            if i % 20 == 0:
                self.rig.gateway.publish_state()
            deadline = time.monotonic() + self.STEP_WAIT_S
            for _ in range(int(self.STEP_WAIT_S / 0.0002)):
                if self.loop.stats.meas != seen or time.monotonic() > deadline:
                    break
                time.sleep(0.0002)
            time.sleep(0.0002)  # let the loop publish its command before the gateway polls

    def step_until(self, cond: Callable[[], bool], max_steps: int) -> None:
        for _ in range(max_steps // 50):
            if cond():
                return
            self.step(50)
        raise AssertionError(f"condition not met in {max_steps} steps; phase {self.program.phase}")

    def close(self) -> None:
        self.loop.stop_event.set()
        for _ in range(100):  # let a stop finish (a few steps of pull-off at most here)
            if not self.thread.is_alive():
                break
            self.step(10)
        self.thread.join(timeout=5.0)
        self._sub.undeclare()
        self.rig.close()


@pytest.fixture
def loop_rig() -> Iterator[LoopRig]:
    lr = LoopRig()
    try:
        yield lr
    finally:
        lr.close()


def test_drives_the_gateway_from_tare_to_drilling(loop_rig: LoopRig) -> None:
    lr = loop_rig
    lr.step_until(lambda: lr.program.phase is Phase.RAMP_WOB, max_steps=4000)
    gw = lr.rig.gateway
    assert gw.core.tare_kg != 30.0  # the controller re-zeroed the load cell through the queryable
    assert lr.rig.state == "ACTIVE"
    assert gw.health.commands_accepted["hoist"] > 100 and gw.health.commands_accepted["topdrive"] > 100
    lr.step(200)
    assert lr.rig.node.rig.state.on_bottom and lr.rig.node.rig.state.rpm_true > 150.0
    state = lr.states[-1]
    for key in ("t", "seq", "phase", "wob0_kg", "rpm0", "rop_m_h", "mse_mpa", "objective", "grad_wob",
                "grad_torque_wob", "predictive_active", "reactive_active", "depth_m"):
        assert key in state, key
    assert state["phase"] == "ramp_wob" and state["wob0_kg"] == 15.0
    # The controller follows rig time from meas: its state t is the gateway's rig time.
    assert abs(state["t"] - lr.rig.t) < 2.0
    replies = list(lr.rig.client.liveliness().get(lr.rig.keys.alive_controller, timeout=2.0))
    assert any(r.ok is not None for r in replies)


def test_estop_halts_without_commanding_and_reset_retags(loop_rig: LoopRig) -> None:
    lr = loop_rig
    lr.step_until(lambda: lr.program.phase is Phase.RAMP_RPM, max_steps=4000)
    lr.rig.estop(True)
    lr.step_until(lambda: lr.program.phase is Phase.HALTED, max_steps=200)
    assert "ESTOP" in lr.program.status.reason
    accepted = dict(lr.rig.gateway.health.commands_accepted)
    rejected = sum(lr.rig.gateway.health.commands_rejected.values())
    lr.step(100)
    assert dict(lr.rig.gateway.health.commands_accepted) == accepted  # nothing new was accepted ...
    assert sum(lr.rig.gateway.health.commands_rejected.values()) <= rejected + 4  # ... nor sent
    lr.rig.estop(False)
    lr.rig.reset()
    lr.step_until(lambda: lr.program.phase in (Phase.TARE, Phase.TAG_BOTTOM), max_steps=2000)
    # (A loaded machine can stall the stepping for longer than meas_timeout_s: one more halt.)
    assert lr.loop.stats.resumes >= 1
    assert lr.states[-1]["halts"] == lr.program.status.halts >= 1


def test_gateway_token_gone_halts_and_its_return_resumes(loop_rig: LoopRig) -> None:
    lr = loop_rig
    lr.step_until(lambda: lr.program.phase is Phase.TAG_BOTTOM, max_steps=2000)
    gw = lr.rig.gateway
    gw.endpoints.alive_token.undeclare()  # as if the gateway process vanished (its token goes with it)
    lr.step_until(lambda: lr.program.phase is Phase.HALTED, max_steps=500)
    assert lr.program.status.reason == "gateway liveliness token gone"
    gw.endpoints.alive_token = lr.rig.gw_session.liveliness().declare_token(lr.rig.keys.alive_gateway)
    lr.step_until(lambda: lr.program.phase is Phase.TAG_BOTTOM, max_steps=2000)
    assert lr.loop.stats.resumes == 1


def test_bad_meas_payloads_are_counted_and_dropped(loop_rig: LoopRig) -> None:
    lr = loop_rig
    lr.step_until(lambda: lr.program.phase is Phase.TAG_BOTTOM, max_steps=2000)
    for data in (b"\xc1", b"\x93\x01\x02\x03", b"\x81\xa1t\xcb\x7f\xf8\x00\x00\x00\x00\x00\x00"):
        lr.rig.client.put(lr.rig.keys.meas, data, encoding=ENCODING)
    lr.step(100)
    assert lr.loop.stats.bad_payloads >= 3
    assert lr.thread.is_alive() and lr.program.phase is not Phase.HALTED


def test_stop_request_finishes_the_program(loop_rig: LoopRig) -> None:
    lr = loop_rig
    lr.step_until(lambda: lr.program.phase is Phase.RAMP_WOB, max_steps=4000)
    lr.loop.stop_event.set()
    lr.step_until(lambda: not lr.thread.is_alive(), max_steps=3000)
    assert lr.result is not None and lr.result.phase is Phase.DONE
    st = lr.rig.node.rig.state
    assert not st.on_bottom and abs(st.rpm_true) < 2.0


def test_exits_when_halted_with_no_resumes_left() -> None:
    lr = LoopRig(max_resumes=0, exit_when_done=True)
    try:
        lr.step_until(lambda: lr.program.phase is Phase.TAG_BOTTOM, max_steps=2000)
        lr.rig.estop(True)
        lr.step_until(lambda: not lr.thread.is_alive(), max_steps=500)
        assert lr.result is not None and lr.result.phase is Phase.HALTED and lr.loop.gave_up
    finally:
        lr.close()


@pytest.mark.parametrize(
    ("state", "healthy"),
    [({"state": "IDLE"}, True), ({"state": "ACTIVE"}, True), ({"state": "SAFE_STOP"}, False),
     ({"state": "ESTOP"}, False), ({"state": "LINK_LOST"}, False), ({}, False), ({"state": 3}, False),
     ({"state": "ACTIVE", "estop": True}, False)],
)
def test_gateway_health(state: dict[str, Any], healthy: bool) -> None:
    assert gateway_health(state)[0] is healthy


def test_status_payload_has_no_non_finite_numbers() -> None:
    payload = status_payload(ProgramStatus(), seq=1)
    assert payload["objective"] is None and payload["phase"] == "wait_start"
    assert all(not isinstance(v, float) or v == v for v in payload.values())


class Operator:
    """An operator's session (the gateway test session, a second one on the wire) that runs
    ``send_program_command`` in a thread while the test keeps stepping the rig."""

    def __init__(self, lr: LoopRig, action: ProgramAction) -> None:
        self.phase: str | None = None
        self.error: Exception | None = None
        self.thread = threading.Thread(target=self._send, args=(lr, action), daemon=True)
        self.thread.start()

    def _send(self, lr: LoopRig, action: ProgramAction) -> None:
        try:
            self.phase = send_program_command(lr.rig.gw_session, lr.rig.keys, action, timeout_s=30.0)
        except Exception as e:  # reported by the test
            self.error = e

    def done(self) -> bool:
        return not self.thread.is_alive()


def test_without_start_nothing_moves_until_the_operator_starts_and_stop_pulls_off() -> None:
    """The held-out-client view of issue 9 item 5: a controller that was not started commands
    nothing (no cmd/hoist, no cmd/topdrive, no tare) whatever arrives on cmd/program but a fresh
    ``start``; ``stop`` while the bit is on bottom pulls off, stops rotation and ends in DONE."""
    lr = LoopRig(start=False)
    hoist: list[HoistCommand] = []
    subs = [lr.rig.client.declare_subscriber(lr.rig.keys.cmd_hoist,
                                             lambda s: hoist.append(HoistCommand.from_payload(s.payload.to_bytes()))),
            lr.rig.client.declare_subscriber(lr.rig.keys.cmd_topdrive, lambda s: hoist.append(s))]  # type: ignore
    try:
        gw = lr.rig.gateway
        pos0 = lr.rig.node.rig.state.block_pos_m
        lr.step(200)
        t = lr.rig.t
        bad = [b"\xc1", pack({"action": "go", "seq": 1, "t": t}), pack({"action": "start", "seq": True, "t": t}),
               pack({"action": "start", "seq": 2}), b"\x83\xa6action\xa5start\xa3seq\x03\xa1t\xcb\x7f\xf8" + bytes(6),
               ProgramCommand(ProgramAction.START, 4, t - 60.0).to_payload(),  # stale
               ProgramCommand(ProgramAction.START, 5, t + 60.0).to_payload()]  # future
        for data in bad:
            lr.rig.gw_session.put(lr.rig.keys.cmd_program, data, encoding=ENCODING)
        lr.step_until(lambda: lr.loop.program_gate.rejected_total >= len(bad), max_steps=1000)
        lr.step(300)
        gate = lr.loop.program_gate
        assert gate.rejected == {"malformed": 5, "stale": 1, "future": 1} and gate.accepted == 0
        assert lr.program.phase is Phase.WAIT_START and lr.thread.is_alive()
        assert lr.states[-1]["phase"] == "wait_start" and lr.states[-1]["program_commands_rejected"] == 7
        assert hoist == [] and sum(gw.health.commands_accepted.values()) == 0
        assert gw.core.tare_kg == 30.0 and lr.loop.stats.tare_queries == 0
        assert abs(lr.rig.node.rig.state.block_pos_m - pos0) < 1e-4

        op = Operator(lr, ProgramAction.START)
        lr.step_until(op.done, max_steps=3000)
        assert op.error is None and op.phase != "wait_start", op.error
        lr.step_until(lambda: lr.program.phase is Phase.RAMP_RPM and lr.rig.node.rig.state.on_bottom,
                      max_steps=4000)
        assert gw.core.tare_kg != 30.0 and any(c.mode is not HoistMode.HOLD for c in hoist
                                               if isinstance(c, HoistCommand))
        op = Operator(lr, ProgramAction.STOP)
        lr.step_until(lambda: op.done() and lr.program.phase is Phase.DONE, max_steps=4000)
        assert op.error is None, op.error
        st = lr.rig.node.rig.state
        assert not st.on_bottom and abs(st.rpm_true) < 2.0
        assert lr.thread.is_alive()  # an operator's stop ends the program, not the process
    finally:
        for sub in subs:
            sub.undeclare()
        lr.close()


@pytest.mark.parametrize(("ok", "payload", "expected"), [
    (True, TareReply(ok=True, tare_kg=29.8, previous_tare_kg=30.0, t=1.0).to_payload(), (True, False)),
    (True, TareReply(ok=False, tare_kg=30.0, reason="on_bottom", error="on_bottom: lift off").to_payload(),
     (False, False)),
    (True, msgpack.packb({"ok": "yes", "tare_kg": 1.0}), (False, True)),  # ok must be a bool
    (True, msgpack.packb({"tare_kg": 1.0}), (False, True)),  # ok missing
    (True, b"\xc1", (False, True)),  # not msgpack
    (True, msgpack.packb({"ok": True, "tare_kg": float("nan")}), (False, True)),
    (False, b"gateway error", (False, False)),  # a Zenoh error reply never accepts
])
def test_only_a_well_formed_accepted_tare_reply_counts(ok: bool, payload: bytes, expected: tuple[bool, bool]) -> None:
    accepted, detail, malformed = tare_outcome(ok, payload)
    assert (accepted, malformed) == expected and detail
