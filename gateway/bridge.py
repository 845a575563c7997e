"""The bridge: the only module that imports both python-can and Zenoh; wires them to the control core.

The Zenoh entities are declared by :mod:`gateway.zenoh_side`; frames are encoded and sent by
:mod:`gateway.can_tx`; this module owns the event queue and the control thread between them.

Threads: the CAN reader (:class:`~gateway.canlink.CanLink`) and the Zenoh callbacks only enqueue
events; one control thread owns :class:`~gateway.control.ControlCore`, the codec counters and
every send. A RIG_CLOCK frame runs a cycle (drive commands out, ``meas`` published); an accepted
command is acted on at once (its drive frame is sent immediately, not at the next cycle). Without
clock frames rig time comes from bus timestamps (``clock_source = "bus"``), and a clock that goes
silent is extrapolated so timeouts still fire (``"extrapolated"``).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import queue
import threading
import time
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any

import can
import zenoh
import zenoh.ext

from gateway.can_tx import CanTransmitter
from gateway.canlink import BusFactory, CanLink
from gateway.commands import CommandKind
from gateway.config import GatewayConfig
from gateway.contract.codec import DecodedFrame, RigCodec, TxCounter
from gateway.contract.errors import ConfigError, FrameError, RigbusError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import ENCODING, StepReply, pack
from gateway.contract.states import GatewayState
from gateway.control import ControlCore, CycleResult, DriveCommands
from gateway.drives import make_profile
from gateway.estop_path import EstopPath
from gateway.health import Health
from gateway.latch import EstopLatchFile
from gateway.lockstep import TIME_RESOLUTION_S, LockstepGate
from gateway.report import config_report, state_report
from gateway.rigclock import RigClockSource
from gateway.rxstream import LiveStreamTracker
from gateway.snapshot import LinkSnapshot
from gateway.zenoh_side import GatewayEndpoints, Handlers

logger = logging.getLogger(__name__)
#: Per-frame log level, below DEBUG (as python-can's RECV_LOGGING_LEVEL).
FRAME_LOG_LEVEL = 9
#: Frames the gateway itself transmits; seen on the bus they come from another node and are ignored.
OWN_FRAMES = frozenset({"HOIST_CMD", "TOPDRIVE_CMD", "PUMP_CMD", "STEP_ACK"})
#: Status frames the drive profile provides (decoded from the DBC, or made from CiA 402 PDOs).
DRIVE_STATUS_FRAMES = frozenset({"HOIST_STATUS", "TOPDRIVE_STATUS"})


class Event(Enum):
    FRAME = "frame"
    COMMAND = "command"
    LINK = "link"
    TARE = "tare"
    WAKE = "wake"  # an e-stop is waiting in its own path (gateway/estop_path.py)
    STEP_REPLY = "step_reply"  # lockstep/controller
    CONTROLLER = "controller"  # alive/controller appeared (True) / went (False)


class Gateway:
    """One rig's gateway on an open Zenoh session and a python-can bus factory."""

    #: Queue bound: a flood of commands or frames is dropped (and counted) instead of eating memory.
    QUEUE_SIZE = 10000

    def __init__(self, cfg: GatewayConfig, session: zenoh.Session, bus_factory: BusFactory,
                 codec: RigCodec | None = None, record_path: str | None = None, bus_description: str = "",
                 latch_path: str | Path | None = None, monotonic: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        #: The gateway's own clock for the core (``now_mono_s``); tests that step a rig by hand pass
        #: a clock that advances with their steps, so a slow test machine is not a slow rig.
        self.monotonic = monotonic
        self.session = session
        self.codec = codec if codec is not None else RigCodec()
        vmin, vmax = self.codec.signal_range("HOIST_CMD", "velocity_setpoint")
        if cfg.limits.max_hoist_speed_m_s > min(-vmin, vmax):
            raise ConfigError(f"limits.max_hoist_speed_m_s exceeds the DBC range of HOIST_CMD ({vmax} m/s)")
        if cfg.pump.flow_lpm > self.codec.signal_range("PUMP_CMD", "flow_setpoint")[1]:
            raise ConfigError("pump.flow_lpm exceeds the DBC range of PUMP_CMD")
        self.keys = RigKeys(cfg.rig_id)
        self.health = Health()
        self.core = ControlCore(cfg, self.health)
        self.core.link_up = False
        self.tx = TxCounter()
        # RIG_CLOCK is the time reference of the counter-rate check, not a subject of it.
        self.rx = LiveStreamTracker({m.frame_id: self.codec.cycle_time_s(m.name) for m in self.codec.database.messages
                                     if m.name != "RIG_CLOCK"})
        self._lost_frames = False  # set by the CAN reader when the queue dropped a frame
        self.bus_description = bus_description
        self.link = CanLink(bus_factory, cfg.link, self._on_can_message, self._on_link, record_path)
        #: How the hoist and top drive are spoken to (``[drives] profile``): see gateway.drives.
        self.drives = make_profile(cfg, self.codec, self.tx, self.link.send)
        self.can_tx = CanTransmitter(self.codec, self.tx, self.link, self.drives, self.health,
                                     on_send_failed=lambda cause: self._handle_link(False, cause))
        self.latch = EstopLatchFile(latch_path) if latch_path is not None else None
        if self.latch is not None and self.latch.persisted:
            previous = self.latch.latched_at_start()
            logger.warning("e-stop latched by a previous run (%s): starting in ESTOP", ", ".join(previous) or "?")
            self.core.supervisor.on_estop("persisted", 0.0)
            self.core.decision = self.core.supervisor.decide()
        self._events: queue.Queue[tuple[Event, Any, Any]] = queue.Queue(self.QUEUE_SIZE)
        self.estops = EstopPath()
        self._arrival = itertools.count()  # next() is atomic under the GIL: callbacks share it
        self._estop_arrival = -1  # arrival number of the last active e-stop handled
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # One meas per RIG_CLOCK cycle: the DBC's GenMsgCycleTime sizes the meas history cache.
        self.endpoints = GatewayEndpoints(session, self.keys, cfg.publish,
                                          meas_rate_hz=1.0 / self.codec.cycle_time_s("RIG_CLOCK"))
        self.clock = RigClockSource(cfg.link)
        self._state_seq = 0
        self._t0_mono = time.monotonic()
        self.dropped_events = 0
        self._published_state: GatewayState | None = None
        self.exception: BaseException | None = None
        # Lock-step (only if the rig asks for it): frames held for the controller's reply, and the
        # seq of the last cmd/hoist and cmd/topdrive handled (a reply names the seq it answered with).
        self.lockstep = LockstepGate(cfg.lockstep)
        self._lockstep_refused = False  # logged once: a rig asked for lock-step we do not allow
        self._held: list[can.Message] = []
        self._handled_seq = {CommandKind.HOIST: 0, CommandKind.TOPDRIVE: 0}

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self, threads: bool = True) -> None:
        """Declare the Zenoh entities and start the CAN reader and control threads.

        ``threads=False`` (tests, deterministic): open the bus now and let the caller drive
        everything with :meth:`poll`.
        """
        self._config_reply = pack(self.config_snapshot())
        self.endpoints.declare(Handlers(
            command=self._command_handler, config_query=self._on_config_query, tare_query=self._on_tare_query,
            step_reply=lambda data: self._put(Event.STEP_REPLY, data),
            controller_alive=lambda present: self._put(Event.CONTROLLER, present)))
        self.drives.start()
        if not threads:
            self.link.open_now()
            return
        self._thread = threading.Thread(target=self._run_guarded, name="gateway-control", daemon=True)
        self._thread.start()
        self.link.start()
        logger.warning("gateway for rig %s started on %s", self.cfg.rig_id, self.bus_description or "CAN")

    def stop(self) -> None:
        """Stop the threads, command the drives to stop (hoist quick stop, top drive ramp down), close."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._send_shutdown()
        self.drives.stop()
        self.link.stop()
        self.endpoints.undeclare()

    def _send_shutdown(self) -> None:
        if not self.link.up:
            return
        hold = {"velocity_setpoint": 0.0, "enable": 0, "reset": 0}
        spin_down = {"rpm_setpoint": 0.0, "enable": 0, "reset": 0}
        self.can_tx.send_commands(DriveCommands(hold, spin_down, {"flow_setpoint": 0.0, "enable": 0}))

    def __enter__(self) -> Gateway:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- producers (other threads): enqueue only --------------------------------------------------
    def _put(self, event: Event, a: Any, b: Any = None) -> None:
        try:
            self._events.put_nowait((event, a, b))
        except queue.Full:
            self.dropped_events += 1
            if event is Event.FRAME:
                self._lost_frames = True

    def _on_can_message(self, msg: can.Message) -> None:
        self._put(Event.FRAME, msg)

    def _on_link(self, up: bool, cause: str) -> None:
        self._put(Event.LINK, up, cause)

    def _command_handler(self, kind: CommandKind) -> Any:
        if kind is CommandKind.ESTOP:
            def on_estop(sample: zenoh.Sample) -> None:
                self.estops.post(next(self._arrival), sample.payload.to_bytes())
                # Wake the control thread; a full queue means it is busy and looks anyway.
                with contextlib.suppress(queue.Full):
                    self._events.put_nowait((Event.WAKE, None, None))
            return on_estop

        def on_sample(sample: zenoh.Sample) -> None:
            self._put(Event.COMMAND, kind, (next(self._arrival), sample.payload.to_bytes()))
        return on_sample

    def _on_config_query(self, query: zenoh.Query) -> None:
        query.reply(self.keys.config_gateway, self._config_reply, encoding=zenoh.Encoding(ENCODING))

    def _on_tare_query(self, query: zenoh.Query) -> None:
        self._put(Event.TARE, query)

    # --- control thread -------------------------------------------------------------------------
    def _run_guarded(self) -> None:
        try:
            self._run()
        except BaseException as e:  # stored and re-raised by check(), as python-can's Notifier does
            self.exception = e
            logger.exception("gateway control loop died")
            raise

    def check(self) -> None:
        """Re-raise an exception that stopped the control loop or the CAN reader."""
        for exc in (self.exception, self.link.exception):
            if exc is not None:
                raise exc

    def _take_estops(self) -> None:
        """Handle the e-stops waiting in their own path: before any other event (e-stop first)."""
        if not self.estops.pending:
            return
        for event in self.estops.take():
            if event.active:
                self._estop_arrival = max(self._estop_arrival, event.arrival)
            self._handle_command(CommandKind.ESTOP, event.data)

    def _dispatch(self, event: Event, a: Any, b: Any) -> None:
        self._take_estops()
        if event is Event.FRAME:
            self._handle_frame(a)
        elif event is Event.COMMAND:
            arrival, data = b
            if a is CommandKind.RESET and arrival < self._estop_arrival:
                # Sent before an e-stop that overtook it on the priority path: it must not clear it.
                self.health.resets_refused["before_estop"] += 1
                self.health.commands_rejected["before_estop"] += 1
                self.health.commands_rejected_by_key[str(a)] += 1
                logger.warning("cmd/reset ignored: it was sent before the e-stop now latched")
                return
            self._handle_command(a, data)
        elif event is Event.LINK:
            self._handle_link(a, b)
        elif event is Event.TARE:
            self._handle_tare(a)
        elif event is Event.STEP_REPLY:
            self._handle_step_reply(a)
        elif event is Event.CONTROLLER and self.lockstep.on_controller(a, time.monotonic()):
            logger.warning("lock-step: controller gone while the rig waited for it: rig time runs on")
            self._release_held()
        if self.lockstep.holding:
            self._lockstep_poll(time.monotonic())

    def poll(self, max_frames: int = 10000) -> int:
        """Manual mode: handle every queued event and every frame waiting on the bus; no waiting."""
        handled = 0
        self._take_estops()
        while True:
            try:
                event, a, b = self._events.get_nowait()
            except queue.Empty:
                break
            self._dispatch(event, a, b)
            handled += 1
        if not self.link.up:
            self.link.open_now()
        self._tick_drives(time.monotonic())
        for _ in range(max_frames):
            msg = self.link.recv_now(0.0)
            if msg is None:
                break
            self._take_estops()
            self._handle_frame(msg)
            handled += 1
        while True:  # link events raised by the frames just handled
            try:
                event, a, b = self._events.get_nowait()
            except queue.Empty:
                break
            self._dispatch(event, a, b)
        return handled

    def wait_event(self, timeout_s: float) -> bool:
        """Manual mode: block until a Zenoh event is queued (True) or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while self._events.empty() and not self.estops.pending:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.0005)
        return True

    def _run(self) -> None:
        state_period = 1.0 / self.cfg.publish.state_hz
        next_state = time.monotonic()
        while not self._stop.is_set():
            due = min(next_state, self.clock.next_due_mono_s() or next_state,
                      self.lockstep.deadline_mono_s() or next_state)
            timeout = max(0.0, due - time.monotonic())
            try:
                event, a, b = self._events.get(timeout=min(timeout, 0.05))
                self._dispatch(event, a, b)
            except queue.Empty:
                self._take_estops()
            now = time.monotonic()
            if self.lockstep.holding:
                self._lockstep_poll(now)
            self._tick_drives(now)
            self._fallback_clock(self.monotonic())
            if now >= next_state:
                self.publish_state()
                next_state = max(next_state + state_period, now)

    def _tick_drives(self, now_mono: float) -> None:
        """The drive profile's periodic frames (the CiA 402 heartbeat), sent from the control loop."""
        for msg in self.drives.tick(now_mono):
            self.can_tx.send_msg("drive heartbeat", msg)

    def _handle_frame(self, msg: can.Message) -> None:
        if self.lockstep.holding and not self.drives.wall_time_frame(msg.arbitration_id):
            self._held.append(msg)  # lock-step: the rig's next step waits for the controller's reply
            return
        self.health.frames_rx += 1
        if msg.is_error_frame:
            self.health.error_frames += 1
            return
        if self.drives.owns(msg.arbitration_id):
            now_mono = time.monotonic()
            for frame in self.drives.on_frame(msg, now_mono):
                self._ingest(frame, msg, now_mono)
            return
        try:
            frame = self.codec.decode_message(msg)
            if self._lost_frames:  # our own queue lost frames: counters jump, rig time may lag
                self._lost_frames = False
                self.rx.relax()
            self.health.frames_missed += self.rx.check(frame, self.core.rig_time_s)
        except FrameError as e:
            name = self.health.count_frame_error(e)
            logger.log(FRAME_LOG_LEVEL, "dropped frame 0x%03X (%s): %s", msg.arbitration_id, name, e)
            return
        if frame.name in OWN_FRAMES or (frame.name in DRIVE_STATUS_FRAMES and self.drives.name != "rigbus"):
            return
        self._ingest(frame, msg, time.monotonic())

    def _ingest(self, frame: DecodedFrame, msg: can.Message, now_mono: float) -> None:
        self.core.drive_conditions = self.drives.conditions(now_mono)
        if frame.name == "RIG_CLOCK":
            lockstep = self.core.lockstep_granted(frame.signals)
            if frame.signals.get("lockstep", 0) >= 0.5 and not lockstep and not self._lockstep_refused:
                self._lockstep_refused = True
                logger.error("the rig asks for lock-step rig time but [lockstep] allowed is false: ignored "
                             "(rig time and the gateway's own clock both bound every timeout)")
            self.lockstep.on_clock(lockstep, now_mono)
            if lockstep and frame.signals["time"] < TIME_RESOLUTION_S / 2:
                self._lockstep_hello(frame.signals["time"])
                return  # a start-up clock frame is no rig step: the core never sees it
        else:
            bus_t = self.clock.bus_time(msg.timestamp)
            if bus_t is not None:
                self.core.advance_time(max(self.core.rig_time_s or 0.0, bus_t))
        now = self.monotonic()
        results = self.core.ingest(frame, now)
        if frame.name == "RIG_CLOCK":  # judged by the core's clock guard: a frozen clock paces nothing
            self.clock.on_clock_frame(now, self.core.clock_guard.trusted)
        for result in results:
            self._publish_cycle(result, rig_step=True)

    def _fallback_clock(self, now_mono: float) -> None:
        """Keep rig time and cycles going without RIG_CLOCK frames (real rig, or the clock died).

        A lock-step rig's clock stands still whenever a participant is slow: the fallback waits for
        ``lockstep.clock_timeout_s`` of silence after its last step (``LockstepGate.clock_expected``).
        """
        if not self.lockstep.clock_expected(now_mono):
            return
        # Extrapolated at the guard's bounded speed: a clock that died declaring speed 0 still times out.
        step_s = self.clock.timer_step(now_mono, self.core.clock_guard.speed_eff)
        if step_s is None or self.core.rig_time_s is None:
            return
        self.core.advance_time(self.core.rig_time_s + step_s)
        self._run_cycle(now_mono)

    def _run_cycle(self, now_mono: float) -> None:
        self.core.drive_conditions = self.drives.conditions(time.monotonic())
        self._publish_cycle(self.core.cycle(now_mono))

    def _publish_cycle(self, result: CycleResult, rig_step: bool = False) -> None:
        commands, meas = result
        # On a transition state/gateway goes first: a client that sees meas.state change can
        # already have the reasons. Then meas: its put costs ~30 us, while the drive frames cost
        # ~200 us over python-can-remote; the drives (20 ms cycle, 100 ms timeout) do not notice.
        if self.core.decision.state is not self._published_state:
            self.publish_state()
        if meas is not None:
            self.endpoints.put_meas(meas.to_payload())
        self.can_tx.send_commands(commands)
        gate = self.lockstep
        # after the step's drive commands: the rig may take its next step
        if rig_step and gate.active and gate.started and meas is not None \
                and self.can_tx.send_frame("STEP_ACK", {"time": meas.t}):
            gate.acked(meas.t, time.monotonic())
            # Held for the controller: the rig waits for us, so this is no time of the rig's.
            self.core.clock_guard.set_held(gate.holding, self.monotonic())

    # --- lock-step (gateway/lockstep.py) -------------------------------------------------------
    def _lockstep_hello(self, t_s: float) -> None:
        """A lock-step rig's start-up clock frame: acknowledge it once a controller is there."""
        if self.lockstep.should_start(time.monotonic()):
            logger.warning("lock-step rig: starting rig time (controller %s)",
                           "present" if self.lockstep.controller_present else "absent: start timeout")
            self.can_tx.send_frame("STEP_ACK", {"time": t_s})

    def _handle_step_reply(self, data: bytes) -> None:
        try:
            reply = StepReply.from_payload(data)
        except RigbusError as e:
            self.health.commands_rejected["malformed"] += 1
            logger.warning("bad lockstep/controller payload: %s", e)
            return
        self.lockstep.on_reply(reply.t, reply.cmd_seq, time.monotonic())

    def _lockstep_poll(self, now_mono: float) -> None:
        timeouts = self.lockstep.stats.reply_timeouts
        if self.lockstep.ready(min(self._handled_seq.values()), now_mono):
            if self.lockstep.stats.reply_timeouts != timeouts:
                logger.warning("lock-step: no controller reply in %.1f s wall: rig time runs on",
                               self.cfg.lockstep.reply_timeout_s)
            self._release_held()

    def _release_held(self) -> None:
        """Let the held frames through, in order (a cycle among them may start the next hold)."""
        held, self._held = self._held, []
        self.core.clock_guard.set_held(False, self.monotonic())
        for msg in held:
            self._handle_frame(msg)

    def _handle_command(self, kind: CommandKind, data: bytes) -> None:
        verdict = self.core.on_command(kind, data, self.monotonic())
        if kind in self._handled_seq and verdict.command is not None:
            self._handled_seq[kind] = verdict.command.seq
        if not verdict.accepted:
            return
        if self.lockstep.holding and kind in self._handled_seq:
            return  # lock-step: the rig stands still; the next cycle's frames carry the command
        commands = self.core.drive_commands(0.0)
        if kind is CommandKind.HOIST:
            commands = DriveCommands(commands.hoist, None)
        elif kind is CommandKind.TOPDRIVE:
            commands = DriveCommands(None, commands.topdrive)
        self.can_tx.send_commands(commands)
        if kind in (CommandKind.ESTOP, CommandKind.RESET):
            self.publish_state()

    def _handle_link(self, up: bool, cause: str) -> None:
        if up == self.core.link_up:
            return
        wall_s = time.monotonic() - self._t0_mono
        if up:
            self.rx.reset()
            self.core.forget_frames()
            self.health.outage_ended(wall_s)
        else:
            self.health.bus_errors["link_lost"] += 1
            self.health.outage_started(wall_s, cause)
        self.core.set_link(up, self.monotonic())
        self.publish_state()

    def _handle_tare(self, query: zenoh.Query) -> None:
        reply = self.core.tare()
        query.reply(self.keys.tare, reply.to_payload(), encoding=zenoh.Encoding(ENCODING))
        query.drop()

    # --- telemetry ------------------------------------------------------------------------------
    def config_snapshot(self) -> dict[str, Any]:
        return config_report(self.cfg, self.codec, self.bus_description)

    def link_snapshot(self) -> LinkSnapshot:
        """The I/O side of ``state/gateway``: link, clock source and every counter."""
        return LinkSnapshot(
            channel=self.link.channel_info or self.bus_description, clock_source=self.clock.source.value,
            backoff_s=self.link.backoff_s, reconnects=self.health.reconnects, open_failures=self.link.open_failures,
            outages=self.health.outages_snapshot(),
            counters={**self.health.snapshot(), "dropped_events": self.dropped_events,
                      "dropped_estop_events": self.estops.dropped, "estop_superseded": self.estops.superseded,
                      "counter_resyncs": self.rx.resyncs, "counter_too_fast": self.rx.too_fast},
            lockstep=self.lockstep.snapshot(),
            drives=self.drives.snapshot(),
        )

    def state_snapshot(self) -> dict[str, Any]:
        self._state_seq += 1
        return state_report(self.core.snapshot(), self.link_snapshot(), self.cfg.timeouts.watchdog_s, self._state_seq)

    def publish_state(self) -> None:
        if self.latch is not None:
            self.latch.sync(self.core.decision.state is GatewayState.ESTOP, self.core.decision.reasons)
        self._published_state = self.core.decision.state
        self.endpoints.put_state(pack(self.state_snapshot()))
