"""Process harness of the fault and soak suites: simrig, gateway, controller as real subprocesses.

Topology (all loopback)::

    simrig (python-can-remote server ws://127.0.0.1:S/) <--CAN-- [transport relay :R] <--CAN-- gateway
       ^                                                                                        |
       +-- CanTap (this process: records every frame, injects garbage)            Zenoh peers --+
                                                                                                |
    Telemetry (this process: Zenoh *router* on tcp/127.0.0.1:Z, records meas/state/cmd) <-------+-- controller

The test's Zenoh session is the router every process connects to, so killing any process never
cuts the test off. Every process also listens on its own ``tcp/127.0.0.1:<free port>`` (never the
``[::]`` default). Everything is bounded: waits take a timeout, processes get ``--duration``/``--wall-duration``
caps, and :meth:`RigProcesses.close` always SIGCONTs, SIGTERMs, then SIGKILLs what is left.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import zenoh

from gateway.contract.cli_options import make_config
from gateway.contract.codec import RigCodec
from gateway.contract.errors import FrameError, PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, Measurement, telemetry
from tests.support.ports import free_port, loopback
from tests.support.procs import Proc

logger = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
TRANSPORT_SCRIPT = Path(__file__).resolve().parent / "can_transport.py"

#: Gateway config of the suites: the defaults, with a command TTL that tolerates a loaded
#: 2-core machine at --speed 4 (0.4 rig s = 100 ms wall). The watchdog stays the default 0.5 s.
GATEWAY_TOML = """\
[timeouts]
command_ttl_s = 0.4
watchdog_s = 0.5
future_tolerance_s = 0.2
"""

#: Controller config of the suites: the article2_lab preset with a quicker approach to bottom
#: (tag at 5 mm/s, faster ramps, short settle), so drilling starts after ~25 s of rig time.
CONTROLLER_TOML = """\
[program]
tag_speed_m_s = 0.005
rpm_ramp_rpm_s = 100.0
wob_ramp_kg_s = 2.0
settle_s = 2.0
tare_settle_s = 0.5
"""

#: Controller phases in which the bit is on bottom and drilling (controller.program.DRILLING_PHASES).
DRILLING_PHASES = frozenset({"ramp_wob", "excite", "optimize"})


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.01) -> None:
    """Poll ``condition`` until it holds; AssertionError naming ``what`` after ``timeout_s`` (wall)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(poll_s)
    if condition():
        return
    raise AssertionError(f"timed out after {timeout_s:.1f} s waiting for {what}")


# --- the fault table ------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultRow:
    """One line of the printed summary: the fault, the reaction time in rig ms, the outcome."""

    fault: str
    reaction_ms: float | None
    outcome: str


#: Rows collected by the tests; ``tests/fault/conftest.py`` prints them in the terminal summary.
FAULT_TABLE: list[FaultRow] = []


def report(fault: str, reaction_s: float | None, outcome: str) -> None:
    FAULT_TABLE.append(FaultRow(fault, None if reaction_s is None else reaction_s * 1000.0, outcome))


def format_table(rows: list[FaultRow]) -> str:
    """Markdown table of ``rows``."""
    lines = ["| fault | reaction (rig ms) | outcome |", "|---|---:|---|"]
    for r in rows:
        ms = "-" if r.reaction_ms is None else f"{r.reaction_ms:.0f}"
        lines.append(f"| {r.fault} | {ms} | {r.outcome} |")
    return "\n".join(lines)


def shutdown_bus(bus: can.BusABC) -> None:
    """Shut a bus down even if its python-can-remote server is gone (and keep ``__del__`` quiet)."""
    try:
        bus.shutdown()
    except Exception as e:  # noqa: BLE001 - a dead server cannot be told goodbye
        logger.debug("CAN bus shutdown: %s: %s", type(e).__name__, e)
        bus._is_shutdown = True  # python-can's flag: do not retry in __del__


# --- CAN tap --------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class TapFrame:
    """A frame seen on the rig's bus: wall time, rig time (last RIG_CLOCK), decoded signals or None.

    ``wall_s`` is this process's monotonic time when the tap's thread got the frame (late when this
    process is busy); ``bus_s`` is the frame's bus timestamp (``time.time()`` where it was put on the
    simrig's virtual bus: the simrig's own frames when it sent them), to order the rig's frames
    against what another process stamped with the same clock (``state/gateway`` ``wall_t``).
    """

    wall_s: float
    rig_t: float
    frame_id: int
    data: bytes
    name: str | None
    signals: dict[str, float] | None
    counter: int | None
    bus_s: float = 0.0


class CanTap:
    """A python-can-remote client on the simrig's server: records every frame with its rig time."""

    #: recv timeout of the reader thread, s (bounds how long close() waits).
    RECV_TIMEOUT_S = 0.05

    #: Clock entries kept in ``clock_wall_s`` (light mode), most recent.
    CLOCK_HISTORY = 4096

    def __init__(self, url: str, codec: RigCodec | None = None, keep_frames: bool = True) -> None:
        self.url = url
        self.codec = codec or RigCodec()
        self.bus = can.Bus(interface="remote", channel=url)
        self.keep_frames = keep_frames
        self.frames: list[TapFrame] = []
        #: Light mode (``keep_frames=False``): RIG_CLOCK time in rig ms -> wall arrival, bounded.
        self.clock_wall_s: dict[int, float] = {}
        self.frame_count = 0
        self.rig_t = 0.0
        self.errors = 0
        self._clock_id = self.codec.frame_id("RIG_CLOCK")
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="can-tap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(self.RECV_TIMEOUT_S)
            except Exception as e:  # noqa: BLE001 - the simrig (and its server) may be killed on purpose
                self.errors += 1
                logger.info("CAN tap on %s lost: %s: %s", self.url, type(e).__name__, e)
                return
            if msg is None:
                continue
            self._add(msg)

    def _add(self, msg: can.Message) -> None:
        self.frame_count += 1
        if not self.keep_frames:
            if msg.arbitration_id == self._clock_id:
                try:
                    self.rig_t = self.codec.decode_message(msg).signals["time"]
                except FrameError:
                    return
                clocks = self.clock_wall_s
                clocks[round(self.rig_t * 1000)] = time.monotonic()
                if len(clocks) > self.CLOCK_HISTORY:
                    del clocks[next(iter(clocks))]
            return
        name = signals = counter = None
        try:
            frame = self.codec.decode_message(msg)
            name, signals, counter = frame.name, frame.signals, frame.counter
        except FrameError:
            pass
        if name == "RIG_CLOCK" and signals is not None:
            self.rig_t = signals["time"]
        with self._lock:
            self.frames.append(TapFrame(time.monotonic(), self.rig_t, msg.arbitration_id, bytes(msg.data), name,
                                        signals, counter, msg.timestamp))

    def named(self, name: str, since_wall_s: float = 0.0) -> list[TapFrame]:
        with self._lock:
            return [f for f in self.frames if f.name == name and f.wall_s >= since_wall_s]

    def count(self) -> int:
        with self._lock:
            return len(self.frames)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        shutdown_bus(self.bus)


# --- Zenoh telemetry ------------------------------------------------------------------------------
@dataclass
class Telemetry:
    """The test's Zenoh router session: records ``meas``, ``state/*``, ``cmd/*`` and liveliness."""

    keys: RigKeys
    endpoint: str
    meas: list[tuple[float, Measurement]] = field(default_factory=list)
    gateway_states: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    controller_states: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    commands: list[tuple[float, str, bytes]] = field(default_factory=list)
    alive_events: list[tuple[float, str, bool]] = field(default_factory=list)
    bad_payloads: int = 0
    keep_meas: bool = True

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self.session = zenoh.open(make_config(mode="router", listen=[self.endpoint]))
        s, k = self.session, self.keys
        self._subs = [
            s.declare_subscriber(k.meas, self._on_meas),
            s.declare_subscriber(k.state_gateway, self._on_gateway),
            s.declare_subscriber(k.state_controller, self._on_controller),
            s.declare_subscriber(k.cmd_all, self._on_cmd),
            s.liveliness().declare_subscriber(k.alive_all, self._on_alive, history=True),
        ]
        self.meas_count = 0
        self.on_meas: Callable[[float, Measurement], None] | None = None

    def _on_meas(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            m = Measurement.from_payload(sample.payload.to_bytes())
        except PayloadError:
            self.bad_payloads += 1
            return
        with self._lock:
            self.meas_count += 1
            if self.keep_meas:
                self.meas.append((now, m))
            self.last_meas = m
        if self.on_meas is not None:
            self.on_meas(now, m)

    def _on_gateway(self, sample: zenoh.Sample) -> None:
        self._store(self.gateway_states, sample)

    def _on_controller(self, sample: zenoh.Sample) -> None:
        self._store(self.controller_states, sample)

    def _store(self, target: list[tuple[float, dict[str, Any]]], sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            obj = telemetry(sample.payload.to_bytes())
        except PayloadError:
            self.bad_payloads += 1
            return
        with self._lock:
            target.append((now, obj))

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        if not self.keep_meas:  # long runs keep no history
            return
        with self._lock:
            self.commands.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.alive_events.append((time.monotonic(), str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    # --- views ----------------------------------------------------------------------------------
    def latest_meas(self) -> Measurement | None:
        with self._lock:
            return self.meas[-1][1] if self.meas else getattr(self, "last_meas", None)

    def rig_t(self) -> float:
        m = self.latest_meas()
        return m.t if m is not None else 0.0

    def gateway_state(self) -> dict[str, Any]:
        with self._lock:
            return self.gateway_states[-1][1] if self.gateway_states else {}

    def controller_phase(self) -> str:
        with self._lock:
            return str(self.controller_states[-1][1].get("phase")) if self.controller_states else ""

    def meas_since(self, wall_s: float) -> list[Measurement]:
        with self._lock:
            return [m for w, m in self.meas if w >= wall_s]

    def meas_between(self, t0: float, t1: float = float("inf")) -> list[Measurement]:
        """Measurements with rig time in [t0, t1] (the latest rig run only: a restart rewinds t)."""
        with self._lock:
            return [m for _, m in self.meas if t0 <= m.t <= t1]

    def gateway_states_since(self, wall_s: float) -> list[dict[str, Any]]:
        with self._lock:
            return [s for w, s in self.gateway_states if w >= wall_s]

    def alive(self, name: str) -> bool | None:
        """Latest liveliness of ``alive/<name>`` (None if never seen)."""
        key = f"{self.keys.root}/alive/{name}"
        with self._lock:
            events = [up for _, k, up in self.alive_events if k == key]
        return events[-1] if events else None

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


# --- the whole rig --------------------------------------------------------------------------------
@dataclass
class RigOptions:
    """What to start. ``speed`` is the simrig's rig-time factor."""

    speed: float = 4.0
    controller: bool = True
    transport: bool = False  # a CAN transport relay between the gateway and the simrig
    gateway_toml: str = GATEWAY_TOML
    controller_toml: str = CONTROLLER_TOML
    seed: int = 0
    #: Wall-time cap passed to every process (a forgotten process ends on its own).
    max_wall_s: float = 600.0
    keep_meas: bool = True
    tap_frames: bool = True  # False: the CAN tap keeps only RIG_CLOCK arrival times (long runs)
    #: Zenoh json5 for the gateway (``--zenoh-config``), e.g. deeper transmit queues; None: defaults.
    gateway_zenoh_json5: str | None = None
    #: Extra ``simrig run`` arguments, e.g. ``("--fault", "clock-freeze@30+1")``.
    simrig_args: tuple[str, ...] = ()


class RigProcesses:
    """simrig + (transport) + gateway + (controller) subprocesses, a CAN tap and the Zenoh router."""

    #: Wall time a process gets to come up, s.
    START_TIMEOUT_S = 30.0

    def __init__(self, tmp_dir: Path, options: RigOptions | None = None) -> None:
        self.opts = options or RigOptions()
        self.dir = tmp_dir
        self.rig_id = f"fault{uuid.uuid4().hex[:8]}"
        self.keys = RigKeys(self.rig_id)
        self.codec = RigCodec()
        self.sim_port = free_port()
        self.transport_port = free_port()
        self.router = loopback()
        (tmp_dir / "gateway.toml").write_text(self.opts.gateway_toml)
        (tmp_dir / "controller.toml").write_text(self.opts.controller_toml)
        self.telemetry = Telemetry(self.keys, self.router, keep_meas=self.opts.keep_meas)
        self.simrig: Proc | None = None
        self.transport: Proc | None = None
        self.gateway: Proc | None = None
        self.controller: Proc | None = None
        self.tap: CanTap | None = None
        self._retired: list[Proc] = []

    @property
    def sim_url(self) -> str:
        return f"ws://127.0.0.1:{self.sim_port}/"

    @property
    def gateway_can_url(self) -> str:
        return f"ws://127.0.0.1:{self.transport_port}/" if self.opts.transport else self.sim_url

    # --- starting -------------------------------------------------------------------------------
    def start(self) -> RigProcesses:
        self.start_simrig()
        self.tap = CanTap(self.sim_url, self.codec, keep_frames=self.opts.tap_frames)
        if self.opts.transport:
            self.start_transport()
        self.start_gateway()
        if self.opts.controller:
            self.start_controller()
        return self

    def _retire(self, proc: Proc | None) -> None:
        if proc is not None:
            self._retired.append(proc)

    def start_simrig(self) -> Proc:
        self._retire(self.simrig)
        o = self.opts
        self.simrig = Proc("simrig", [PYTHON, "-m", "simrig", "run", "--serve-can", f"127.0.0.1:{self.sim_port}",
                                      "--speed", str(o.speed), "--seed", str(o.seed),
                                      "--duration", str(o.max_wall_s * o.speed), *o.simrig_args],
                           self.dir).start()
        self.simrig.wait_log(r"python-can-remote server at ws://", self.START_TIMEOUT_S)
        return self.simrig

    def start_transport(self) -> Proc:
        self._retire(self.transport)
        self.transport = Proc("transport", [PYTHON, str(TRANSPORT_SCRIPT), "--upstream", self.sim_url,
                                            "--port", str(self.transport_port),
                                            "--duration", str(self.opts.max_wall_s)], self.dir).start()
        self.transport.wait_log(r"can_transport: ready", self.START_TIMEOUT_S)
        return self.transport

    def start_gateway(self, wait: bool = True) -> Proc:
        self._retire(self.gateway)
        self.gateway_endpoint = loopback()
        self.gateway = Proc("gateway", [PYTHON, "-m", "gateway", "run", "-i", "remote", "-c", self.gateway_can_url,
                                        "-e", self.router, "-l", self.gateway_endpoint, "--rig-id", self.rig_id,
                                        "--config", str(self.dir / "gateway.toml"),
                                        "--latch-file", str(self.dir / "gateway.estop"),
                                        *self._gateway_zenoh_args(),
                                        "--wall-duration", str(self.opts.max_wall_s)], self.dir).start()
        if wait:
            n = len(self.telemetry.gateway_states)
            wait_until(lambda: len(self.telemetry.gateway_states) > n and self.telemetry.alive("gateway") is True,
                       self.START_TIMEOUT_S, "the gateway's first state/gateway and liveliness token")
        return self.gateway

    def _gateway_zenoh_args(self) -> list[str]:
        if self.opts.gateway_zenoh_json5 is None:
            return []
        path = self.dir / "gateway-zenoh.json5"
        path.write_text(self.opts.gateway_zenoh_json5)
        return ["--zenoh-config", str(path)]

    def start_controller(self) -> Proc:
        self._retire(self.controller)
        # --start: the fault suite plays the operator who started the program.
        self.controller = Proc("controller", [PYTHON, "-m", "controller", "run", "--start", "-e", self.router,
                                              "-l", loopback(), "--rig-id", self.rig_id,
                                              "--config", str(self.dir / "controller.toml"),
                                              "--wall-duration", str(self.opts.max_wall_s)], self.dir).start()
        return self.controller

    def start_recorder(self, out: Path, direct: bool = False) -> Proc:
        """``gateway.telemetry record`` of this rig into ``out`` (stats JSON on its stdout at exit).

        ``direct``: connect to the gateway's own endpoint (as ``simrig bench`` does), so ``meas``
        reaches the recorder without passing through this test process's router.
        """
        connect = self.gateway_endpoint if direct else self.router
        proc = Proc("recorder", [PYTHON, "-m", "gateway.telemetry", "record", "--rig-id", self.rig_id,
                                 "-e", connect, "-l", loopback(), "--out", str(out), "--quiet",
                                 "--wall-duration", str(self.opts.max_wall_s)], self.dir, split_stdout=True).start()
        self._retire(proc)
        return proc

    # --- waiting --------------------------------------------------------------------------------
    def wait_drilling(self, timeout_s: float = 60.0, min_wob_kg: float = 5.0) -> Measurement:
        """Wait until the controller drills: a drilling phase, gateway ACTIVE, filtered WOB up."""
        t = self.telemetry

        def drilling() -> bool:
            m = t.latest_meas()
            return (t.controller_phase() in DRILLING_PHASES and m is not None and m.state == "ACTIVE"
                    and m.wob_filt_kg >= min_wob_kg)

        wait_until(drilling, timeout_s, f"drilling (phase {t.controller_phase()!r}, meas {t.latest_meas()})")
        m = t.latest_meas()
        assert m is not None
        return m

    def wait_rig_time(self, dt_s: float, timeout_s: float = 30.0) -> float:
        """Wait until ``dt_s`` of rig time passed (by ``meas``); returns the new rig time."""
        t0 = self.telemetry.rig_t()
        wait_until(lambda: self.telemetry.rig_t() >= t0 + dt_s, timeout_s, f"{dt_s} s of rig time after {t0:.2f}")
        return self.telemetry.rig_t()

    def logs(self) -> str:
        procs = [p for p in (*self._retired, self.simrig, self.transport, self.gateway, self.controller) if p]
        return "\n".join(f"==== {p.name} (pid {p.pid}) ====\n{p.log()[-4000:]}" for p in procs)

    # --- teardown -------------------------------------------------------------------------------
    def close(self) -> None:
        if self.tap is not None:
            self.tap.close()
        for proc in (self.controller, self.gateway, self.transport, self.simrig, *self._retired):
            if proc is not None:
                proc.stop()
        self.telemetry.close()


def rig_processes(tmp_dir: Path, options: RigOptions | None = None) -> Iterator[RigProcesses]:
    """Generator for fixtures: start everything, yield, always clean up (logs shown on failure)."""
    rig = RigProcesses(tmp_dir, options)
    try:
        rig.start()
        yield rig
    except BaseException:
        sys.stderr.write(rig.logs())
        raise
    finally:
        rig.close()


# --- a stand-in controller ------------------------------------------------------------------------
class CommandSender:
    """Publishes cmd/hoist (velocity mode) and cmd/topdrive at ``rate_hz`` (wall) from a thread.

    ``t_source`` gives the ``t`` to stamp (e.g. the newest ``meas.t`` for fresh commands, or a
    constant for stale ones); ``seq`` always increases. Bounded by ``max_wall_s``.
    """

    def __init__(self, telemetry: Telemetry, velocity_m_s: float, rpm: float = 0.0, rate_hz: float = 50.0,
                 t_source: Callable[[], float] | None = None, max_wall_s: float = 60.0, seq0: int = 0) -> None:
        self.telemetry = telemetry
        self.velocity_m_s = velocity_m_s
        self.rpm = rpm
        self.period_s = 1.0 / rate_hz
        self.t_source = t_source or telemetry.rig_t
        self.max_wall_s = max_wall_s
        self.seq = seq0
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="command-sender", daemon=True)

    def start(self) -> CommandSender:
        self._thread.start()
        return self

    def _run(self) -> None:
        from gateway.contract.payloads import HoistCommand, HoistMode, TopdriveCommand

        keys = self.telemetry.keys
        deadline = time.monotonic() + self.max_wall_s
        while not self._stop.is_set() and time.monotonic() < deadline:
            self.seq += 1
            t = self.t_source()
            try:
                self.telemetry.put(keys.cmd_hoist, HoistCommand(HoistMode.VELOCITY, self.seq, t,
                                                                velocity_m_s=self.velocity_m_s).to_payload())
                self.telemetry.put(keys.cmd_topdrive, TopdriveCommand(self.rpm, self.seq, t).to_payload())
            except zenoh.ZError:  # the test is over and closed the session
                return
            self.sent += 1
            self._stop.wait(self.period_s)

    def stop(self) -> int:
        """Stop sending; returns the last seq used."""
        self._stop.set()
        self._thread.join(2.0)
        return self.seq
