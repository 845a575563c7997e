"""Every ``simrig run --fault`` kind against the real gateway: state, reason, and the hoist stopped in time.

One simrig (``--speed 2``) carries the whole schedule, one fault per window of ``WINDOW_S`` rig
seconds (each healthy again after ``DURATION_S``, latched drive faults after the next reset), and
one gateway runs through all of them, so the suite pays the processes' start-up once. A stand-in
client moves the hoist up at 1 mm/s at 50 Hz, stamped with the newest ``meas.t`` it has seen (as a
controller does), and an operator thread sends ``cmd/reset`` every 0.5 s wall (clears a latched
drive fault or an e-stop once released; harmless otherwise). Each test waits for its own window to
end (from the simrig's log), then judges it from the CAN tap and ``state/gateway``, each time taken
at its source on the one system clock (a frame's bus timestamp, the gateway's ``wall_t``, the
simrig's stamp on its log line), never by when this busy process received it:

* in the 2 s before the fault the gateway was ACTIVE and the hoist moving (a loaded machine's
  spurious stop just before a fault does not void the window);
* the gateway reached the expected state with the expected reason within ``REACTION_BOUND_S``;
* the hoist stopped within ``STOP_BOUND_S`` of the fault's first sign on the bus, and stayed
  stopped while the gateway was stopped.

A re-run (pytest-rerunfailures) of a kind does not re-judge the shared recording: it starts a rig
of its own with only that fault.

The bounds are the issue's: the hoist stops within 1.0 s wall of the fault (issue #9: "within
1.0 s wall (at speed 1) of the last command"); the measured reactions go to the fault table.
"""

from __future__ import annotations

import contextlib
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


def fault_arg(kind: Kind, t: float) -> str:
    return f"{kind.spec}@{t:g}" if kind.latched else f"{kind.spec}@{t:g}+{DURATION_S:g}"


class LogWatcher:
    """Notes each of the simrig's "fault ... begins/ends" lines: when this process first saw it
    (monotonic, ``seen``) and the time the simrig stamped on it (``time.time()`` domain, ``logged``)."""

    PATTERN = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),(\d{3}) .*fault (\S+) (begins|ends)", re.MULTILINE)

    def __init__(self, log_path: Callable[[], str]) -> None:
        self.read = log_path
        self.seen: dict[tuple[str, str], float] = {}
        self.logged: dict[tuple[str, str], float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="simrig-log", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            now = time.monotonic()
            for m in self.PATTERN.finditer(self.read()):
                key = (m.group(3), m.group(4))
                if key not in self.seen:  # the simrig logs local time (gateway/contract/cli_main.py LOG_FORMAT)
                    self.logged[key] = time.mktime(time.strptime(m.group(1), "%Y-%m-%d %H:%M:%S")) + \
                        int(m.group(2)) / 1000.0
                    self.seen[key] = now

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
    """A running rig with its fault schedule (rig second at which each kind's window starts)."""

    rig: RigProcesses
    log: LogWatcher
    start_s: dict[str, float]


@contextlib.contextmanager
def running_rig(tmp_dir: Path, kinds: tuple[Kind, ...]) -> Iterator[Shared]:
    """simrig (with ``kinds`` scheduled one per window from ``FIRST_S``) + gateway + client + operator."""
    start_s = {k.spec: FIRST_S + i * WINDOW_S for i, k in enumerate(kinds)}
    args: list[str] = []
    for kind in kinds:
        args += ["--fault", fault_arg(kind, start_s[kind.spec])]
    opts = RigOptions(speed=SPEED, controller=False, simrig_args=tuple(args), max_wall_s=240.0)
    rig = RigProcesses(tmp_dir, opts)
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
        yield Shared(rig, log, start_s)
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


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Shared]:
    with running_rig(Path(tmp_path_factory.mktemp("rig_kinds")), KINDS) as rig:
        yield rig


#: Kinds already judged on the shared rig. A re-run (pytest-rerunfailures) of one of them must not
#: re-judge the same recording: it gets a rig of its own with only that fault.
JUDGED: set[str] = set()


# --- judging one window ---------------------------------------------------------------------------
def clock_steps(frames: list[TapFrame]) -> list[tuple[TapFrame, TapFrame]]:
    return list(zip(frames, frames[1:], strict=False))


def onset_frame(kind: Kind, tap_frames: Callable[[str, float], list[TapFrame]], since_wall: float) -> TapFrame:
    """The fault's first sign on the bus (for a silence: the last frame before it)."""
    spec = kind.spec
    if spec.startswith("status-silent:") or spec == "interlocks-silent":
        name = {"hoist": "HOIST_STATUS", "topdrive": "TOPDRIVE_STATUS", "loadcell": "LOADCELL"}.get(
            spec.partition(":")[2], "INTERLOCKS")
        frames = tap_frames(name, since_wall)
        return next(a for a, b in clock_steps(frames) if b.bus_s - a.bus_s > 0.2)  # the last before the silence
    if spec == "clock-stop":
        frames = tap_frames("RIG_CLOCK", since_wall)
        return next(a for a, b in clock_steps(frames) if b.bus_s - a.bus_s > 0.2)
    predicates: dict[str, tuple[str, Callable[[dict[str, float]], bool]]] = {
        "loadcell-overload": ("LOADCELL", lambda s: s["overload"] >= 0.5),
        "estop-press": ("INTERLOCKS", lambda s: s["estop"] >= 0.5),
        "drive-fault:hoist": ("HOIST_STATUS", lambda s: int(s["fault"]) & 0x10 != 0),
        "drive-fault:topdrive": ("TOPDRIVE_STATUS", lambda s: int(s["fault"]) & 0x10 != 0),
        "clock-speed0": ("RIG_CLOCK", lambda s: s["speed"] == 0.0),
    }
    if spec in predicates:
        name, pred = predicates[spec]
        return next(f for f in tap_frames(name, since_wall) if f.signals and pred(f.signals))
    steps = [(a, b) for a, b in clock_steps(tap_frames("RIG_CLOCK", since_wall)) if a.signals and b.signals]
    if spec == "clock-freeze":
        return next(b for a, b in steps if b.signals["time"] == a.signals["time"])  # type: ignore[index]
    sign = 1.0 if spec == "clock-forward" else -1.0
    return next(b for a, b in steps if sign * (b.signals["time"] - a.signals["time"]) > 1.0)  # type: ignore[index]


def has_reason(kind: Kind, reason: str) -> bool:
    """``reason`` is the kind's (a drive-fault reason may carry other bits, e.g. comm_timeout, too)."""
    if kind.spec.startswith("drive-fault:"):
        axis, _, bits = reason.partition(":")
        return axis == kind.reason.partition(":")[0] and bits.startswith("0x") and int(bits, 16) & 0x10 != 0
    return reason == kind.reason


def judge(shared: Shared, kind: Kind) -> None:
    tel, tap = shared.rig.telemetry, shared.rig.tap
    assert tap is not None
    t0 = shared.start_s[kind.spec]
    key = fault_arg(kind, t0)
    wait_until(lambda: (key, "begins") in shared.log.seen, (t0 + 10.0) / SPEED + 30.0, f"fault {key} to begin")
    if not kind.latched:
        wait_until(lambda: (key, "ends") in shared.log.seen, 30.0, f"fault {key} to end")
    begun_epoch = shared.log.logged[(key, "begins")]
    # The simrig's own stamp on its log line, as this process's monotonic time: the watcher thread
    # of a busy test process may see the line late, and the tap stamps frames late, never early.
    begun = begun_epoch - (time.time() - time.monotonic())
    # The gateway's reaction and recovery: 1.5 s after the line by the sources' clocks, and this
    # process has caught up with both (the tap's thread and the Zenoh callbacks may lag behind).
    settled = begun_epoch + 1.5
    wait_until(lambda: tap.frames[-1].bus_s >= settled and tel.gateway_state().get("wall_t", 0.0) >= settled,
               30.0, "the tap and state/gateway 1.5 s past the fault")
    first_sign = onset_frame(kind, tap.named, begun - 0.5)
    # From here on every time is taken at its source, on the one system clock: the frames' bus
    # stamps (put on the simrig's virtual bus) and state/gateway ``wall_t``, not when this busy
    # process got round to them (its tap thread and Zenoh callbacks lag, and not by the same).
    onset = first_sign.bus_s
    assert abs(onset - begun_epoch) < 0.5, "the fault's sign on the bus is not near the simrig's log line"

    states = [s for _, s in tel.gateway_states]  # in the gateway's order of publishing
    before = [s["state"] for s in states if onset - BEFORE_S <= s["wall_t"] < onset]
    assert "ACTIVE" in before, f"never ACTIVE in the {BEFORE_S} s before the fault: {before}"
    moving = [f for f in tap.named("HOIST_STATUS") if onset - BEFORE_S <= f.bus_s < onset]
    assert any(f.signals and f.signals["velocity"] < -MOVING_M_S for f in moving), "hoist not moving before"

    i_reacted = next((i for i, s in enumerate(states) if s["wall_t"] >= onset and s["state"] == kind.state
                      and any(has_reason(kind, r) for r in s["reasons"])), None)
    seen = [(s["state"], s["reasons"]) for s in states if s["wall_t"] >= onset][:8]
    assert i_reacted is not None, f"no {kind.state} with {kind.reason}; after the fault: {seen}"
    reaction_s = states[i_reacted]["wall_t"] - onset
    assert reaction_s <= REACTION_BOUND_S, f"{kind.state} {kind.reason} {reaction_s:.3f} s wall after the fault"
    # Where the gateway left the stop: its state/gateway ``wall_t`` is stamped before it sends that
    # cycle's drive frames (gateway/bridge.py), so no motion it commands after the stop reaches the
    # bus before it. (Judged by when this process received the state, the drive's legitimate
    # motion after IDLE -> ACTIVE could look as if it happened while stopped.)
    resumed_wall_t = next((s["wall_t"] for s in states[i_reacted + 1:] if s["state"] in ("IDLE", "ACTIVE")),
                          states[i_reacted]["wall_t"] + 0.3)

    # Hoist stopped: by its status where the drive reports, else by the gateway's command to it.
    if kind.spec == "status-silent:hoist":
        cmds = [f for f in tap.named("HOIST_CMD") if f.bus_s >= onset]
        stop = next(f for f in cmds if f.signals and (f.signals["enable"] < 0.5
                                                      or abs(f.signals["velocity_setpoint"]) < 1e-6))
        after = [f for f in cmds if f.bus_s >= stop.bus_s and f.bus_s < resumed_wall_t]
        assert all(f.signals and (f.signals["enable"] < 0.5 or abs(f.signals["velocity_setpoint"]) < 1e-6)
                   for f in after), "the gateway commanded motion again while stopped"
    else:
        status = [f for f in tap.named("HOIST_STATUS") if f.bus_s >= onset]
        stop = next(f for f in status if f.signals and abs(f.signals["velocity"]) < STOPPED_M_S)
        after = [f for f in status if stop.bus_s <= f.bus_s < resumed_wall_t]
        moved = [(round(f.bus_s - resumed_wall_t, 3), f.rig_t, f.signals and f.signals["velocity"])
                 for f in after if not (f.signals and abs(f.signals["velocity"]) < STOPPED_M_S)]
        assert not moved, f"the hoist moved again while the gateway was stopped (s before it resumed, rig t, " \
                          f"velocity): {moved[:5]}"
    stop_s = max(0.0, stop.bus_s - onset)
    assert stop_s <= STOP_BOUND_S, f"hoist still {stop_s:.3f} s wall after the fault"
    report(f"simrig --fault {kind.spec} (speed {SPEED:g})", reaction_s * SPEED,
           f"{kind.state} `{kind.reason}` {reaction_s * 1000:.0f} ms wall after the first sign on the bus; "
           f"hoist still after {stop_s * 1000:.0f} ms wall (bound {STOP_BOUND_S:g} s)")


@pytest.mark.parametrize("kind", KINDS, ids=[k.spec for k in KINDS])
def test_fault_kind(shared: Shared, kind: Kind, tmp_path: Path) -> None:
    if kind.spec not in JUDGED:
        JUDGED.add(kind.spec)
        judge_and_show(shared, kind)
        return
    with running_rig(tmp_path, (kind,)) as own:  # a re-run: a fresh recording, not the failed one again
        judge_and_show(own, kind)


def judge_and_show(rig: Shared, kind: Kind) -> None:
    try:
        judge(rig, kind)
    except AssertionError:
        print(rig.rig.logs())
        raise
