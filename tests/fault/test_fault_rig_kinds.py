"""Every ``simrig run --fault`` kind against the real gateway: state, reason, and the hoist stopped in time.

One simrig (``--speed 2``) carries the whole schedule, one fault per window of ``WINDOW_S`` rig
seconds (each healthy again after ``DURATION_S``, latched drive faults after the next reset), and
one gateway runs through all of them, so the suite pays the processes' start-up once. A stand-in
client moves the hoist up at 1 mm/s at 50 Hz, stamped with the newest ``meas.t`` it has seen (as a
controller does), and an operator thread sends ``cmd/reset`` every 0.5 s wall (clears a latched
drive fault or an e-stop once released; harmless otherwise). Each test waits for its own window to
end (from the simrig's log), then judges it from the CAN tap (every frame, stamped with the test's
monotonic clock) and ``state/gateway``:

* in the 2 s before the fault the gateway was ACTIVE and the hoist moving (a loaded machine's
  spurious stop just before a fault does not void the window);
* the gateway reached the expected state with the expected reason within ``REACTION_BOUND_S``;
* the hoist stopped within ``STOP_BOUND_S`` of the fault's first sign on the bus, and stayed
  stopped while the gateway was stopped.

The bounds are the issue's: the hoist stops within 1.0 s wall of the fault (issue #9: "within
1.0 s wall (at speed 1) of the last command"); the measured reactions go to the fault table.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from gateway.contract.payloads import ResetCommand
from tests.fault.harness import CommandSender, RigOptions, RigProcesses, TapFrame, report, wait_until

pytestmark = [pytest.mark.fault, pytest.mark.timeout(150)]

SPEED = 2.0
#: Rig seconds from the simrig's start to the first fault: the gateway and the client come up first.
FIRST_S = 30.0
WINDOW_S = 5.0
DURATION_S = 1.0
UP_M_S = -0.001  # the hoist moves up, far from the rock and from the travel limits
MOVING_M_S = 5e-4
STOPPED_M_S = 1e-4
REACTION_BOUND_S = 1.0  # wall
STOP_BOUND_S = 1.0  # wall
#: How late the test's CAN tap (a thread of this busy process) may stamp a frame, wall s: the
#: gateway's reaction can reach the test before the tap has stamped the frame that caused it.
TAP_SLACK_S = 0.3
#: The window before a fault in which the gateway must have been ACTIVE with the hoist moving, wall
#: s (a loaded machine's spurious stop just before a fault does not void the window).
BEFORE_S = 2.0


@dataclass(frozen=True)
class Kind:
    """One fault kind of the schedule and what the gateway must do about it."""

    spec: str  # the kind, as --fault takes it
    state: str  # SAFE_STOP or ESTOP
    reason: str
    latched: bool = False  # no +D: a drive fault ends with a reset


KINDS: tuple[Kind, ...] = (
    Kind("status-silent:hoist", "SAFE_STOP", "status_timeout:HOIST_STATUS"),
    Kind("status-silent:topdrive", "SAFE_STOP", "status_timeout:TOPDRIVE_STATUS"),
    Kind("status-silent:loadcell", "SAFE_STOP", "status_timeout:LOADCELL"),
    Kind("interlocks-silent", "SAFE_STOP", "status_timeout:INTERLOCKS"),
    Kind("loadcell-overload", "SAFE_STOP", "loadcell:overload"),
    Kind("estop-press", "ESTOP", "estop:interlock"),
    Kind("drive-fault:hoist", "SAFE_STOP", "hoist_fault:0x10", latched=True),
    Kind("drive-fault:topdrive", "SAFE_STOP", "topdrive_fault:0x10", latched=True),
    # The clock faults last (schedule times are the simrig's true time; the reported clock may
    # lag or lead it afterwards). clock-forward and clock-back stay: +5 s, then -5 s.
    Kind("clock-speed0", "SAFE_STOP", "rig_clock:speed"),
    Kind("clock-stop", "SAFE_STOP", "rig_clock:silent"),
    Kind("clock-freeze", "SAFE_STOP", "rig_clock:frozen"),
    Kind("clock-forward", "SAFE_STOP", "rig_clock:jump", latched=True),
    Kind("clock-back", "SAFE_STOP", "rig_clock:jump", latched=True),
)
START_S = {k.spec: FIRST_S + i * WINDOW_S for i, k in enumerate(KINDS)}


def fault_arg(kind: Kind) -> str:
    t = START_S[kind.spec]
    return f"{kind.spec}@{t:g}" if kind.latched else f"{kind.spec}@{t:g}+{DURATION_S:g}"


class LogWatcher:
    """Notes the monotonic time at which each of the simrig's "fault ... begins/ends" lines first shows."""

    PATTERN = re.compile(r"fault (\S+) (begins|ends)")

    def __init__(self, log_path: Callable[[], str]) -> None:
        self.read = log_path
        self.seen: dict[tuple[str, str], float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="simrig-log", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            now = time.monotonic()
            for m in self.PATTERN.finditer(self.read()):
                self.seen.setdefault((m.group(1), m.group(2)), now)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


class Operator(threading.Thread):
    """Sends cmd/reset every ``period_s`` wall (stamped with the newest meas.t)."""

    def __init__(self, rig: RigProcesses, period_s: float = 0.5) -> None:
        super().__init__(name="operator", daemon=True)
        self.rig, self.period_s, self.seq = rig, period_s, 0
        self.halt = threading.Event()

    def run(self) -> None:
        while not self.halt.wait(self.period_s):
            self.seq += 1
            try:
                self.rig.telemetry.put(self.rig.keys.cmd_reset, ResetCommand(self.seq, self.rig.telemetry.rig_t())
                                       .to_payload())
            except Exception:  # noqa: BLE001 - the session closes at teardown
                return


@dataclass
class Shared:
    rig: RigProcesses
    log: LogWatcher


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Shared]:
    args: list[str] = []
    for kind in KINDS:
        args += ["--fault", fault_arg(kind)]
    opts = RigOptions(speed=SPEED, controller=False, simrig_args=tuple(args), max_wall_s=240.0)
    rig = RigProcesses(Path(tmp_path_factory.mktemp("rig_kinds")), opts)
    sender = operator = log = None
    try:
        rig.start()
        assert rig.simrig is not None
        log = LogWatcher(rig.simrig.log)
        sender = CommandSender(rig.telemetry, UP_M_S, rate_hz=50.0, max_wall_s=200.0).start()
        operator = Operator(rig)
        operator.start()
        wait_until(lambda: rig.telemetry.gateway_state().get("state") == "ACTIVE", 30.0, "the gateway ACTIVE")
        assert rig.telemetry.rig_t() < FIRST_S - 2.0, \
            f"start-up took until rig time {rig.telemetry.rig_t():.1f} s: the first fault is at {FIRST_S} s"
        yield Shared(rig, log)
    except BaseException:
        print(rig.logs())
        raise
    finally:
        for thing in (sender, operator):
            if isinstance(thing, Operator):
                thing.halt.set()
            elif thing is not None:
                thing.stop()
        if log is not None:
            log.close()
        rig.close()


# --- judging one window ---------------------------------------------------------------------------
def clock_steps(frames: list[TapFrame]) -> list[tuple[TapFrame, TapFrame]]:
    return list(zip(frames, frames[1:], strict=False))


def onset_wall(kind: Kind, tap_frames: Callable[[str, float], list[TapFrame]], since_wall: float) -> float:
    """Monotonic time of the fault's first sign on the bus (the tap's arrival stamp)."""
    spec = kind.spec
    if spec.startswith("status-silent:") or spec == "interlocks-silent":
        name = {"hoist": "HOIST_STATUS", "topdrive": "TOPDRIVE_STATUS", "loadcell": "LOADCELL"}.get(
            spec.partition(":")[2], "INTERLOCKS")
        frames = tap_frames(name, since_wall)
        gap = next(a for a, b in clock_steps(frames) if b.wall_s - a.wall_s > 0.2)
        return gap.wall_s  # the last frame before the silence
    if spec == "clock-stop":
        frames = tap_frames("RIG_CLOCK", since_wall)
        return next(a for a, b in clock_steps(frames) if b.wall_s - a.wall_s > 0.2).wall_s
    predicates: dict[str, tuple[str, Callable[[dict[str, float]], bool]]] = {
        "loadcell-overload": ("LOADCELL", lambda s: s["overload"] >= 0.5),
        "estop-press": ("INTERLOCKS", lambda s: s["estop"] >= 0.5),
        "drive-fault:hoist": ("HOIST_STATUS", lambda s: int(s["fault"]) & 0x10 != 0),
        "drive-fault:topdrive": ("TOPDRIVE_STATUS", lambda s: int(s["fault"]) & 0x10 != 0),
        "clock-speed0": ("RIG_CLOCK", lambda s: s["speed"] == 0.0),
    }
    if spec in predicates:
        name, pred = predicates[spec]
        return next(f.wall_s for f in tap_frames(name, since_wall) if f.signals and pred(f.signals))
    steps = [(a, b) for a, b in clock_steps(tap_frames("RIG_CLOCK", since_wall)) if a.signals and b.signals]
    if spec == "clock-freeze":
        return next(b.wall_s for a, b in steps if b.signals["time"] == a.signals["time"])  # type: ignore[index]
    sign = 1.0 if spec == "clock-forward" else -1.0
    return next(b.wall_s for a, b in steps if sign * (b.signals["time"] - a.signals["time"]) > 1.0)  # type: ignore[index]


def has_reason(kind: Kind, reason: str) -> bool:
    """``reason`` is the kind's (a drive-fault reason may carry other bits, e.g. comm_timeout, too)."""
    if kind.spec.startswith("drive-fault:"):
        axis, _, bits = reason.partition(":")
        return axis == kind.reason.partition(":")[0] and bits.startswith("0x") and int(bits, 16) & 0x10 != 0
    return reason == kind.reason


def judge(shared: Shared, kind: Kind) -> None:
    tel, tap = shared.rig.telemetry, shared.rig.tap
    assert tap is not None
    t0 = START_S[kind.spec]
    key = fault_arg(kind)
    wait_until(lambda: (key, "begins") in shared.log.seen, (t0 + 10.0) / SPEED + 30.0, f"fault {key} to begin")
    if not kind.latched:
        wait_until(lambda: (key, "ends") in shared.log.seen, 30.0, f"fault {key} to end")
    begun = shared.log.seen[(key, "begins")]
    time.sleep(1.5)  # the gateway's reaction and recovery, and frames in flight
    onset = onset_wall(kind, tap.named, begun - 0.5)
    assert abs(onset - begun) < 0.5, "the fault's sign on the bus is not near the simrig's log line"

    early = onset - TAP_SLACK_S
    before = [s["state"] for w, s in tel.gateway_states if onset - BEFORE_S <= w < early]
    assert "ACTIVE" in before, f"never ACTIVE in the {BEFORE_S} s before the fault: {before}"
    moving = [f for f in tap.named("HOIST_STATUS", onset - BEFORE_S) if f.wall_s < early]
    assert any(f.signals and f.signals["velocity"] < -MOVING_M_S for f in moving), "hoist not moving before"

    reacted = next(((w, s) for w, s in tel.gateway_states if w >= early and s["state"] == kind.state
                    and any(has_reason(kind, r) for r in s["reasons"])), None)
    seen = [(s["state"], s["reasons"]) for w, s in tel.gateway_states if w >= early][:8]
    assert reacted is not None, f"no {kind.state} with {kind.reason}; after the fault: {seen}"
    reaction_s = max(0.0, reacted[0] - onset)
    assert reaction_s <= REACTION_BOUND_S, f"{kind.state} {kind.reason} {reaction_s:.3f} s wall after the fault"

    # Hoist stopped: by its status where the drive reports, else by the gateway's command to it.
    if kind.spec == "status-silent:hoist":
        cmds = tap.named("HOIST_CMD", onset)
        stop = next(f for f in cmds if f.signals and (f.signals["enable"] < 0.5
                                                      or abs(f.signals["velocity_setpoint"]) < 1e-6))
        still_until = reacted[0] + 0.3
        after = [f for f in cmds if stop.wall_s <= f.wall_s <= still_until]
        assert all(f.signals and (f.signals["enable"] < 0.5 or abs(f.signals["velocity_setpoint"]) < 1e-6)
                   for f in after), "the gateway commanded motion again while stopped"
    else:
        status = tap.named("HOIST_STATUS", onset)
        stop = next(f for f in status if f.signals and abs(f.signals["velocity"]) < STOPPED_M_S)
        resumed = next((w for w, s in tel.gateway_states if w > reacted[0] and s["state"] in ("IDLE", "ACTIVE")),
                       reacted[0] + 0.3)
        after = [f for f in status if stop.wall_s <= f.wall_s < resumed]
        assert all(f.signals and abs(f.signals["velocity"]) < STOPPED_M_S for f in after), \
            "the hoist moved again while the gateway was stopped"
    stop_s = max(0.0, stop.wall_s - onset)
    assert stop_s <= STOP_BOUND_S, f"hoist still {stop_s:.3f} s wall after the fault"
    report(f"simrig --fault {kind.spec} (speed {SPEED:g})", reaction_s * SPEED,
           f"{kind.state} `{kind.reason}` {reaction_s * 1000:.0f} ms wall after the first sign on the bus; "
           f"hoist still after {stop_s * 1000:.0f} ms wall (bound {STOP_BOUND_S:g} s)")


@pytest.mark.parametrize("kind", KINDS, ids=[k.spec for k in KINDS])
def test_fault_kind(shared: Shared, kind: Kind) -> None:
    try:
        judge(shared, kind)
    except AssertionError:
        print(shared.rig.logs())
        raise
