"""Zenoh garbage: hypothesis-generated payloads on cmd/hoist, cmd/topdrive, cmd/estop, cmd/reset.

``make test`` publishes 2,500 payloads, ``make fault`` the full 10,000 (``RIGBUS_ZENOH_FUZZ_EXAMPLES``):
the test's wall time is hypothesis generating the payloads (~2 ms each on a quiet machine, up to
~14 ms on a loaded one), not the gateway, which judges each in microseconds.

Published from a real session to a running gateway + simrig (processes): raw bytes, arbitrary
and deeply nested msgpack, huge payloads, wrong types, NaN/inf and extreme numbers, *fresh*
well-formed commands with out-of-range setpoints (so the clamps are exercised), and replays of
earlier payloads. The CAN bus is recorded throughout: every HOIST_CMD / TOPDRIVE_CMD frame must
be within the configured limits, the gateway must stay alive (process running, state/gateway
flowing, no traceback in its log) and must have both rejected and clamped commands. Every payload
that arrives is accounted for (accepted + rejected + held back on the e-stop path; no event
dropped at the queue),
and afterwards the gateway still works: a reset brings it to IDLE, one hold command makes it
ACTIVE, and its watchdog stops it again within watchdog_s.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from gateway.config import Limits
from gateway.contract.payloads import HoistCommand, HoistMode, ResetCommand, pack
from tests.fault.harness import RigProcesses, report, wait_until

#: Payloads published (derandomized: the same ones every run for a given count). ``make fault`` sets 10,000.
EXAMPLES = int(os.environ.get("RIGBUS_ZENOH_FUZZ_EXAMPLES", "2500"))

pytestmark = [pytest.mark.fault, pytest.mark.timeout(max(150, EXAMPLES // 40))]
LIMITS = Limits()
#: DBC resolution of the setpoints (HOIST_CMD 1e-7 m/s, TOPDRIVE_CMD 0.1 rpm).
V_RES, RPM_RES = 1e-7, 0.1


class Sentinel:
    """Placeholders filled in at publish time: the current rig time, the next sequence number."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return self.name


FRESH_T = Sentinel("FRESH_T")
NEXT_SEQ = Sentinel("NEXT_SEQ")

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.sampled_from([0.0, -0.0, 1e-300, 0.0201, -0.0201, 0.5, -1.0, 45.01, 250.1, 1e6, -1e6, 1e308, -1e308]),
)
anything = st.one_of(numbers, st.none(), st.booleans(), st.text(max_size=20), st.binary(max_size=20),
                     st.lists(st.integers(), max_size=3),
                     st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=30), st.binary(max_size=30))
nested = st.recursive(scalars, lambda kids: st.lists(kids, max_size=5) | st.dictionaries(
    st.one_of(st.text(max_size=8), st.integers()), kids, max_size=5), max_leaves=40)
t_values = st.one_of(st.just(FRESH_T), st.just(FRESH_T), st.just(FRESH_T), numbers, anything)
seq_values = st.one_of(st.just(NEXT_SEQ), st.just(NEXT_SEQ), st.integers(-5, 2**64 - 1), anything)


def command(required: dict[str, st.SearchStrategy[Any]]) -> st.SearchStrategy[dict[Any, Any]]:
    """A command-shaped map: the contract's fields with weird values, extra fields, sometimes missing ones."""
    fields = {**required, "seq": seq_values, "t": t_values}
    extras = {"extra": anything, "mode2": anything, "": anything}
    complete = st.fixed_dictionaries(fields, optional=extras)
    partial = st.fixed_dictionaries({}, optional={**fields, **extras})
    return st.one_of(complete, complete, complete, partial)


hoist_cmds = command({"mode": st.one_of(st.sampled_from(["wob", "velocity", "hold"]), anything),
                      "wob_kg": st.one_of(numbers, anything), "velocity_m_s": st.one_of(numbers, anything)})
topdrive_cmds = command({"rpm": st.one_of(numbers, anything)})
estop_cmds = command({"active": st.one_of(st.booleans(), anything)})
reset_cmds = command({})
#: Well-formed, fresh, in-order commands with extreme setpoints: accepted, so the clamps must hold.
extreme_by_key = {
    "hoist": st.one_of(
        st.fixed_dictionaries({"mode": st.just("velocity"), "velocity_m_s": numbers, "seq": st.just(NEXT_SEQ),
                               "t": st.just(FRESH_T)}),
        st.fixed_dictionaries({"mode": st.just("wob"), "wob_kg": numbers, "seq": st.just(NEXT_SEQ),
                               "t": st.just(FRESH_T)})),
    "topdrive": st.fixed_dictionaries({"rpm": numbers, "seq": st.just(NEXT_SEQ), "t": st.just(FRESH_T)}),
    "estop": st.fixed_dictionaries({"active": st.booleans(), "seq": st.just(NEXT_SEQ), "t": st.just(FRESH_T)}),
    "reset": st.fixed_dictionaries({"seq": st.just(NEXT_SEQ), "t": st.just(FRESH_T)}),
}

KEYS = ("hoist", "topdrive", "estop", "reset")
maps_by_key = {"hoist": hoist_cmds, "topdrive": topdrive_cmds, "estop": estop_cmds, "reset": reset_cmds}


@st.composite
def cases(draw: st.DrawFn) -> tuple[str, str, Any]:
    """(command key, kind, content): content is a map with sentinels, or raw bytes."""
    key = draw(st.sampled_from(KEYS))
    kind = draw(st.sampled_from(["command"] * 4 + ["extreme"] * 3 + ["bytes", "nested", "deep", "huge", "replay"]))
    if kind == "command":
        return key, kind, draw(maps_by_key[key])
    if kind == "extreme":
        return key, kind, draw(extreme_by_key[key])
    if kind == "bytes":
        return key, kind, draw(st.binary(max_size=200))
    if kind == "nested":
        return key, kind, draw(nested)
    if kind == "deep":  # nested arrays/maps far beyond any parser's comfort, as raw msgpack
        depth = draw(st.integers(10, 20000))
        opener = draw(st.sampled_from([b"\x91", b"\x81\xa1k"]))
        return key, kind, opener * depth + b"\xc0"
    if kind == "huge":
        size = draw(st.sampled_from([1025, 4096, 65536]))
        return key, kind, draw(maps_by_key[key]) | {"pad": "x" * size}
    return key, kind, draw(st.integers(0, 10**6))  # replay: index into what was already sent


def fill(obj: Any, t_now: float, seq: int) -> Any:
    if obj is FRESH_T:
        return t_now
    if obj is NEXT_SEQ:
        return seq
    if isinstance(obj, dict):
        return {k: fill(v, t_now, seq) for k, v in obj.items()}
    if isinstance(obj, list):
        return [fill(v, t_now, seq) for v in obj]
    return obj


def encode(obj: Any) -> bytes:
    try:
        return msgpack.packb(obj, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):  # e.g. keys msgpack cannot express
        return pack({"unencodable": repr(obj)[:100]})


def test_zenoh_command_garbage_never_reaches_the_bus_out_of_limits(make_rig: Callable[..., RigProcesses]) -> None:
    rig = make_rig(controller=False)
    tel, tap = rig.telemetry, rig.tap
    assert tap is not None and rig.gateway is not None
    wait_until(lambda: tel.latest_meas() is not None and tel.gateway_state(), 20.0, "meas and state/gateway")
    keys = {k: getattr(rig.keys, f"cmd_{k}") for k in KEYS}
    sent: list[tuple[str, bytes]] = []
    kinds: dict[str, int] = {}
    seq = [0]
    wall0 = time.monotonic()
    before = dict(tel.gateway_state().get("counters", {}))

    @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(cases())
    def publish(case: tuple[str, str, Any]) -> None:
        key, kind, content = case
        kinds[kind] = kinds.get(kind, 0) + 1
        if kind == "replay" and sent:
            key, payload = sent[content % len(sent)]
        elif isinstance(content, bytes):
            payload = content
        else:
            seq[0] += 1
            payload = encode(fill(content, tel.rig_t(), seq[0]))
        sent.append((key, payload))
        tel.session.put(keys[key], payload)
        if len(sent) % 200 == 0:  # let the gateway's bounded queue drain now and then
            time.sleep(0.005)

    publish()
    fuzz_wall_s = time.monotonic() - wall0
    assert len(sent) >= EXAMPLES
    n_state = len(tel.gateway_states)
    wait_until(lambda: len(tel.gateway_states) > n_state + 2, 10.0, "state/gateway after the fuzz")
    time.sleep(1.0)  # the last commands' frames
    after = dict(tel.gateway_state().get("counters", {}))

    frames = [f for f in tap.frames if f.wall_s >= wall0]
    hoist = [f.signals["velocity_setpoint"] for f in frames if f.name == "HOIST_CMD" and f.signals]
    rpm = [f.signals["rpm_setpoint"] for f in frames if f.name == "TOPDRIVE_CMD" and f.signals]
    assert hoist and rpm
    assert all(math.isfinite(v) and abs(v) <= LIMITS.max_hoist_speed_m_s + V_RES for v in hoist), max(hoist, key=abs)
    assert all(-RPM_RES / 2 <= r <= LIMITS.max_rpm + RPM_RES / 2 for r in rpm), (min(rpm), max(rpm))
    assert rig.gateway.alive and rig.simrig is not None and rig.simrig.alive
    log = rig.gateway.log()
    assert "Traceback" not in log and "loop died" not in log

    def total(counters: dict[str, Any], name: str) -> int:
        value = counters.get(name, 0)
        return sum(value.values()) if isinstance(value, dict) else int(value)

    accepted = total(after, "commands_accepted") - total(before, "commands_accepted")
    rejected = total(after, "commands_rejected") - total(before, "commands_rejected")
    clamped = total(after, "clamps") - total(before, "clamps")
    dropped = total(after, "dropped_events") - total(before, "dropped_events")
    assert accepted > 0 and clamped > 0, (accepted, clamped)
    assert rejected >= EXAMPLES // 2, rejected
    # every payload accounted for: judged, or held back on the e-stop path and counted
    estop_held = (total(after, "dropped_estop_events") - total(before, "dropped_estop_events")
                  + total(after, "estop_superseded") - total(before, "estop_superseded"))
    assert dropped == 0, f"{dropped} events dropped at the gateway's queue"
    # Zenoh's default congestion control (DROP) may lose a few puts before the gateway; nothing
    # that arrived is lost silently.
    judged = accepted + rejected + estop_held
    assert 0.95 * len(sent) <= judged <= len(sent), (accepted, rejected, estop_held, len(sent))
    watchdog_s = check_watchdog_after_fuzz(rig)
    report(f"Zenoh garbage: {len(sent)} hypothesis payloads on cmd/* in {fuzz_wall_s:.0f} s", None,
           f"{rejected} rejected, {accepted} accepted ({clamped} clamped), {dropped} dropped at the queue; "
           f"{len(hoist)}+{len(rpm)} drive frames all within limits (|v| <= {max(map(abs, hoist)):.4f} m/s, "
           f"rpm <= {max(rpm):.1f}); gateway alive, every payload accounted for, watchdog after the fuzz "
           f"{watchdog_s * 1000:.0f} ms; kinds {dict(sorted(kinds.items()))}")


def check_watchdog_after_fuzz(rig: RigProcesses) -> float:
    """Reset, one hold command (ACTIVE), silence: the watchdog trips; returns its reaction in rig s."""
    tel = rig.telemetry
    watchdog_s = 0.5  # tests/fault/harness.py GATEWAY_TOML: the default
    rig.wait_rig_time(2 * watchdog_s)  # the fuzzed streams are dead: new streams start from seq 1
    for seq in range(1, 6):
        tel.put(rig.keys.cmd_reset, ResetCommand(seq, tel.rig_t()).to_payload())
        rig.wait_rig_time(0.1)
    wait_until(lambda: tel.gateway_state().get("state") == "IDLE", 20.0, "IDLE after the fuzz and a reset")
    t_cmd = tel.rig_t()
    for seq in range(1, 3):  # the first put after a quiet spell can be lost; a repeat is harmless
        tel.put(rig.keys.cmd_hoist, HoistCommand(HoistMode.HOLD, seq, t_cmd).to_payload())
    wait_until(lambda: any(m.state == "ACTIVE" for m in tel.meas_between(t_cmd)), 10.0, "ACTIVE on a hold command")
    wait_until(lambda: any(m.state == "SAFE_STOP" for m in tel.meas_between(t_cmd)), 10.0, "the watchdog")
    stop = next(m for m in tel.meas_between(t_cmd) if m.state == "SAFE_STOP")
    reaction_s = stop.t - t_cmd
    assert reaction_s <= watchdog_s + 0.1, f"watchdog after the fuzz took {reaction_s:.3f} s"
    assert "watchdog" in tel.gateway_state().get("reasons", []) or any(
        "watchdog" in s.get("reasons", []) for s in tel.gateway_states_since(0.0)[-50:])
    return reaction_s
