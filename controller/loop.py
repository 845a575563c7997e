"""The controller's thin Zenoh loop: meas in, program step, ``cmd/*`` out, ``state/controller``.

One Zenoh session (options from :mod:`gateway.contract.cli_options`). Callbacks only enqueue events; the
loop thread drains the queue, steps the pure :class:`~controller.program.DrillingProgram` on
every measurement with the rig-time ``dt_s`` from ``meas.t`` (so it works at any ``--speed``)
and publishes one ``cmd/hoist`` + ``cmd/topdrive`` per batch of measurements, stamped with the
newest ``meas.t`` and an increasing ``seq`` (congestion control BLOCK: commands must not be
dropped). ``state/controller`` goes out at ``LoopSettings.state_hz`` and the liveliness token
``alive/controller`` lives as long as the session.

Operator start: the program waits in WAIT_START (silent: no command, no tare) until a
``cmd/program`` ``start`` passes :class:`~controller.program_gate.ProgramGate` (``--start``
calls :meth:`DrillingProgram.start` before the loop runs); ``stop`` finishes the program (pull
off, stop rotation, DONE) without leaving the process.

Gateway supervision is the pure :class:`~controller.supervision.GatewaySupervisor` (lost/ready,
resume counting, stale timeouts): this loop only feeds it events with ``time.monotonic()`` and
applies its verdicts to the program (halt, start, resume at most ``max_resumes`` times).

Lock-step (only when ``meas.lockstep`` is true, i.e. a simulated rig asked for it): every
measurement is answered on its own, in rig time only - program step, gateway health from
``meas.state`` (not the wall-timed ``state/gateway``), a tare query waited for, the commands,
``state/controller`` every ``1/state_hz`` of *rig* time - and then ``lockstep/controller``
``{t, seq, cmd_seq}`` says the answer is complete, so the gateway lets the rig take its next
step (``docs/gateway.md`` "Lock-step"). The same inputs then give the same run.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

import zenoh

from controller.program import SILENT_PHASES, Commands, DrillingProgram, Phase, ProgramStatus
from controller.program_gate import ProgramGate
from controller.state_contract import gateway_health, status_payload
from controller.supervision import Action, GatewaySupervisor, Verdict
from gateway.contract.errors import PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import (
    ENCODING,
    HoistCommand,
    Measurement,
    ProgramAction,
    StepReply,
    TopdriveCommand,
    pack,
    telemetry,
)
from gateway.contract.reports import TareReply

logger = logging.getLogger(__name__)


class EventKind(Enum):
    """What a Zenoh callback put on the loop's queue."""

    MEAS = "meas"
    GATEWAY_STATE = "gateway_state"
    GATEWAY_ALIVE = "gateway_alive"
    GATEWAY_GONE = "gateway_gone"
    TARE_REPLY = "tare_reply"
    PROGRAM = "program"


@dataclass
class LoopStats:
    """Counters of the loop (logged at exit, exposed for tests)."""

    meas: int = 0
    bad_payloads: int = 0
    commands_sent: int = 0
    states_sent: int = 0
    tare_queries: int = 0
    resumes: int = 0
    step_replies: int = 0  # lock-step answers sent


class ControllerLoop:
    """Run a :class:`DrillingProgram` against a gateway over Zenoh until DONE or stopped."""

    #: Wall time without a ``state/gateway`` sample after which the gateway counts as lost, s.
    GATEWAY_STATE_TIMEOUT_S = 2.0
    #: Queue wait per iteration, s (wall): bounds the reaction time to stop requests and timeouts.
    WAIT_S = 0.05
    #: Most events handled before the loop sends the command for the newest measurement.
    MAX_BATCH = 500
    #: dt above this (rig s) is treated as a gap: the program steps with this dt instead.
    MAX_DT_S = 0.2
    #: Re-tag attempts after halts before the controller stays halted (default of ``max_resumes``).
    MAX_RESUMES = 5
    #: Wall time allowed for pull-off and spin-down after a stop request, s.
    STOP_TIMEOUT_S = 60.0

    def __init__(self, session: zenoh.Session, keys: RigKeys, program: DrillingProgram, *,
                 state_hz: float = 5.0, meas_timeout_s: float = 2.0, tare_timeout_s: float = 3.0,
                 exit_when_done: bool = False, max_resumes: int | None = None,
                 gateway_state_timeout_s: float | None = None,
                 static_state: dict[str, Any] | None = None, program_gate: ProgramGate | None = None,
                 on_status: Callable[[ProgramStatus], None] | None = None,
                 rig_duration_s: float | None = None) -> None:
        self.session = session
        self.keys = keys
        self.program = program
        self.stats = LoopStats()
        self.stop_event = threading.Event()
        self._state_period_s = 1.0 / state_hz
        self._tare_timeout_s = tare_timeout_s
        self._exit_when_done = exit_when_done
        state_timeout_s = self.GATEWAY_STATE_TIMEOUT_S if gateway_state_timeout_s is None else gateway_state_timeout_s
        self.supervisor = GatewaySupervisor(state_timeout_s=state_timeout_s, meas_timeout_s=meas_timeout_s,
                                            max_resumes=self.MAX_RESUMES if max_resumes is None else max_resumes)
        self._on_status = on_status
        self._static = dict(static_state or {})
        self.program_gate = program_gate if program_gate is not None else ProgramGate()
        self._events: queue.SimpleQueue[tuple[EventKind, Any]] = queue.SimpleQueue()
        self._last_meas: Measurement | None = None
        self._cmd_seq = 0
        self._state_seq = 0
        self._rig_duration_s = rig_duration_s  # finish this long (rig s) after the first meas
        self._first_meas_t: float | None = None
        self._rig_stop_sent = False
        self.lockstep = False  # the last meas asked for lock-step answers
        self._last_state_t = -float("inf")
        self._last_state_phase: Phase | None = None
        self._reply_seq = 0
        self._pubs: dict[str, zenoh.Publisher] = {}

    # --- callbacks (Zenoh threads): enqueue only ------------------------------------------------
    def on_meas(self, sample: zenoh.Sample) -> None:
        self._events.put((EventKind.MEAS, sample.payload.to_bytes()))

    def on_gateway_state(self, sample: zenoh.Sample) -> None:
        self._events.put((EventKind.GATEWAY_STATE, sample.payload.to_bytes()))

    def on_gateway_liveliness(self, sample: zenoh.Sample) -> None:
        kind = EventKind.GATEWAY_ALIVE if sample.kind == zenoh.SampleKind.PUT else EventKind.GATEWAY_GONE
        self._events.put((kind, None))

    def on_program(self, sample: zenoh.Sample) -> None:
        self._events.put((EventKind.PROGRAM, sample.payload.to_bytes()))

    def on_tare_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self._events.put((EventKind.TARE_REPLY, (True, reply.ok.payload.to_bytes())))
        else:
            self._events.put((EventKind.TARE_REPLY, (False, reply.err.payload.to_bytes())))

    # --- the loop -------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> ProgramStatus:
        """Loop until DONE (with ``exit_when_done``), a stop completes, or ``duration_s`` (wall)."""
        s, k = self.session, self.keys
        hoist_pub = s.declare_publisher(k.cmd_hoist, encoding=ENCODING,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        td_pub = s.declare_publisher(k.cmd_topdrive, encoding=ENCODING,
                                     congestion_control=zenoh.CongestionControl.BLOCK)
        state_pub = s.declare_publisher(k.state_controller, encoding=ENCODING)
        reply_pub = s.declare_publisher(k.lockstep_controller, encoding=ENCODING,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        self._pubs = {"hoist": hoist_pub, "topdrive": td_pub, "state": state_pub, "reply": reply_pub}
        subs = [
            s.declare_subscriber(k.meas, self.on_meas),
            s.declare_subscriber(k.state_gateway, self.on_gateway_state),
            s.declare_subscriber(k.cmd_program, self.on_program),
            s.liveliness().declare_subscriber(k.alive_gateway, self.on_gateway_liveliness, history=True),
        ]
        # The token after the subscribers: a lock-step gateway starts rig time once it sees the
        # token, and the first meas must then reach us.
        token = s.liveliness().declare_token(k.alive_controller)
        start = time.monotonic()
        next_state = start
        stop_deadline: float | None = None
        try:
            while True:
                now = time.monotonic()
                if duration_s is not None and now - start >= duration_s:
                    break
                if self.stop_event.is_set() and stop_deadline is None:
                    logger.info("stop requested in phase %s", self.program.phase.name)
                    self.program.request_stop()
                    stop_deadline = now + self.STOP_TIMEOUT_S
                if stop_deadline is not None and (self.program.phase in (Phase.DONE, Phase.HALTED,
                                                                         Phase.WAIT_GATEWAY)
                                                  or now > stop_deadline):
                    break
                if self._exit_when_done and (self.program.phase is Phase.DONE or self.gave_up):
                    break
                cmd = self._drain(now)
                self._supervise(time.monotonic())
                if cmd is not None and cmd.active and self.program.phase not in SILENT_PHASES:
                    self._send(cmd, hoist_pub, td_pub)
                now = time.monotonic()
                if now >= next_state and not self.lockstep:  # lock-step: state goes out in rig time
                    self._publish_state(state_pub)
                    next_state = now + self._state_period_s
        finally:
            self._publish_state(state_pub)
            for sub in subs:
                sub.undeclare()
            token.undeclare()
            for pub in (hoist_pub, td_pub, state_pub, reply_pub):
                pub.undeclare()
            logger.info("controller loop ended in %s (%s): %s", self.program.phase.name,
                        self.program.status.reason, self.stats)
        return self.program.status

    def _drain(self, now: float) -> Commands | None:
        """Handle every queued event; return the command for the newest measurement, if any."""
        cmd: Commands | None = None
        try:
            event = self._events.get(timeout=self.WAIT_S)
        except queue.Empty:
            return None
        # Bounded: under a flood the loop still gets to send a command and check its timeouts.
        for _ in range(self.MAX_BATCH):
            kind, data = event
            if kind is EventKind.MEAS:
                cmd = self._handle_meas(data, now) or cmd
                if self.lockstep:
                    cmd = None  # answered already, on its own
            elif kind is EventKind.GATEWAY_STATE:
                self._handle_gateway_state(data, now)
            elif kind is EventKind.GATEWAY_ALIVE:
                logger.info("gateway token present")
                self._apply(self.supervisor.token(True, self.program.phase))
            elif kind is EventKind.GATEWAY_GONE:
                logger.info("gateway token gone")
                self._apply(self.supervisor.token(False, self.program.phase))
            elif kind is EventKind.TARE_REPLY:
                ok, payload = data
                self._handle_tare_reply(ok, payload)
            elif kind is EventKind.PROGRAM:
                self._handle_program(data)
            try:
                event = self._events.get_nowait()
            except queue.Empty:
                return cmd
        return cmd

    def _handle_meas(self, data: bytes, now: float) -> Commands | None:
        try:
            meas = Measurement.from_payload(data)
        except PayloadError as e:
            self.stats.bad_payloads += 1
            logger.warning("dropped bad meas payload (%d so far): %s", self.stats.bad_payloads, e)
            return None
        if meas.lockstep != self.lockstep:
            logger.warning("lock-step %s by the rig at t=%.3f", "on" if meas.lockstep else "off", meas.t)
            self.lockstep = meas.lockstep
        prev = self._last_meas
        if prev is not None and meas.t <= prev.t:
            logger.debug("meas t=%.3f not after %.3f: ignored", meas.t, prev.t)
            if meas.lockstep:
                self._reply(meas.t, 0)
            return None
        dt_s = 0.0 if prev is None else min(meas.t - prev.t, self.MAX_DT_S)
        self._last_meas = meas
        self.supervisor.measurement(now)
        self.stats.meas += 1
        if self._first_meas_t is None:
            self._first_meas_t = meas.t
        if self._rig_duration_s is not None and not self._rig_stop_sent \
                and meas.t - self._first_meas_t >= self._rig_duration_s:
            self._rig_stop_sent = True
            logger.info("rig-time bound %.1f s reached at t=%.2f s: finishing", self._rig_duration_s, meas.t)
            self.program.request_stop()
        cmd = self.program.step(meas, dt_s)
        if meas.lockstep:
            self._answer_lockstep(meas, cmd)
            return None
        if cmd.tare:
            self._query_tare()
        return cmd

    # --- lock-step ------------------------------------------------------------------------------
    def _answer_lockstep(self, meas: Measurement, cmd: Commands) -> None:
        """Answer one lock-step meas completely, in rig time only, then say so (lockstep/controller)."""
        if cmd.tare:
            self._query_tare_now()
        self._supervise_lockstep(meas)
        cmd_seq = 0
        if cmd.active and self.program.phase not in SILENT_PHASES:
            self._send(cmd, self._pubs["hoist"], self._pubs["topdrive"])
            cmd_seq = self._cmd_seq
        phase = self.program.phase
        if meas.t - self._last_state_t >= self._state_period_s - 1e-9 or phase is not self._last_state_phase:
            # every 1/state_hz of rig time, and at once on a phase change (DONE ends a lock-step run.csv)
            self._last_state_t, self._last_state_phase = meas.t, phase
            self._publish_state(self._pubs["state"])
        self._reply(meas.t, cmd_seq)

    def _reply(self, t: float, cmd_seq: int) -> None:
        self._reply_seq += 1
        self._pubs["reply"].put(StepReply(t, self._reply_seq, cmd_seq).to_payload())
        self.stats.step_replies += 1

    def _supervise_lockstep(self, meas: Measurement) -> None:
        """Gateway health from the meas itself: the same rig step gives the same decision every run."""
        healthy, reason = gateway_health({"state": meas.state, "estop": meas.estop})
        now = time.monotonic()
        self._apply(self.supervisor.token(True, self.program.phase))  # it just published this meas
        if healthy != self.supervisor.healthy:
            logger.info("gateway %s %s (meas t=%.2f)", "healthy" if healthy else "not healthy:", reason, meas.t)
        self._apply(self.supervisor.gateway_state(healthy, reason, now, self.program.phase))
        self._supervise(now)

    def _query_tare_now(self) -> None:
        """Lock-step tare: wait for the reply (the gateway answers it while the rig waits for us)."""
        self.stats.tare_queries += 1
        logger.info("querying %s (lock-step: waiting for the reply)", self.keys.tare)
        for reply in self.session.get(self.keys.tare, timeout=self._tare_timeout_s):
            if reply.ok is not None:
                self._handle_tare_reply(True, reply.ok.payload.to_bytes())
            else:
                self._handle_tare_reply(False, reply.err.payload.to_bytes())
            return
        self.program.on_tare_result(False, "no tare reply")

    def _handle_gateway_state(self, data: bytes, now: float) -> None:
        try:
            state = telemetry(data)
        except PayloadError as e:
            self.stats.bad_payloads += 1
            logger.warning("dropped bad state/gateway payload: %s", e)
            return
        if self.lockstep:
            return  # lock-step: health comes from meas.state, in rig time
        healthy, reason = gateway_health(state)
        if healthy != self.supervisor.healthy:
            logger.info("gateway %s %s", "healthy" if healthy else "not healthy:", reason)
        self._apply(self.supervisor.gateway_state(healthy, reason, now, self.program.phase))

    def _handle_program(self, data: bytes) -> None:
        """An operator's ``cmd/program``, judged in the controller's rig time (the newest meas.t)."""
        verdict = self.program_gate.check(data, None if self._last_meas is None else self._last_meas.t)
        if not verdict.accepted or verdict.command is None:
            logger.warning("cmd/program rejected (%d so far): %s", self.program_gate.rejected_total,
                           self.program_gate.last_reject)
            return
        if verdict.command.action is ProgramAction.START:
            if self.program.start():
                logger.warning("cmd/program start (seq %d): program started", verdict.command.seq)
            else:
                logger.info("cmd/program start ignored in phase %s", self.program.phase.name)
        else:
            logger.warning("cmd/program stop (seq %d) in phase %s: finishing", verdict.command.seq,
                           self.program.phase.name)
            self.program.request_stop()

    def _handle_tare_reply(self, ok: bool, payload: bytes) -> None:
        """A Zenoh ok-reply is a success only if its ``TareReply`` says ``ok`` (the gateway may refuse)."""
        accepted, detail, malformed = tare_outcome(ok, payload)
        if malformed:
            self.stats.bad_payloads += 1
        self.program.on_tare_result(accepted, detail)

    def _supervise(self, now: float) -> None:
        self._apply(self.supervisor.tick(now, self.program.phase, self.stop_event.is_set()))

    def _apply(self, verdict: Verdict) -> None:
        """Carry out a supervision verdict on the program."""
        if verdict.action is Action.HALT:
            self.program.halt(verdict.reason)
        elif verdict.action is Action.START:
            self.program.gateway_ready()
        elif verdict.action is Action.RESUME:
            self.stats.resumes = self.supervisor.resumes
            logger.info("%s: re-tagging", verdict.reason)
            self.program.restart_seeker()
            self.program.gateway_ready()

    @property
    def gave_up(self) -> bool:
        """Halted with every resume used: the controller will not command again."""
        return self.supervisor.gave_up(self.program.phase)

    def _query_tare(self) -> None:
        self.stats.tare_queries += 1
        logger.info("querying %s", self.keys.tare)
        self.session.get(self.keys.tare, self.on_tare_reply, timeout=self._tare_timeout_s)

    def _send(self, cmd: Commands, hoist_pub: zenoh.Publisher, td_pub: zenoh.Publisher) -> None:
        assert self._last_meas is not None
        t = self._last_meas.t
        self._cmd_seq += 1
        hoist = HoistCommand(cmd.hoist_mode, self._cmd_seq, t, wob_kg=cmd.wob_kg, velocity_m_s=cmd.velocity_m_s)
        hoist_pub.put(hoist.to_payload())
        td_pub.put(TopdriveCommand(cmd.rpm, self._cmd_seq, t).to_payload())
        self.stats.commands_sent += 1

    def _publish_state(self, pub: zenoh.Publisher) -> None:
        self._state_seq += 1
        gate = self.program_gate
        fields = {**self._static, "program_commands_accepted": gate.accepted,
                  "program_commands_rejected": gate.rejected_total, "program_reject": gate.last_reject}
        pub.put(pack(status_payload(self.program.status, self._state_seq, fields)))
        self.stats.states_sent += 1
        if self._on_status is not None:
            self._on_status(self.program.status)


def tare_outcome(ok: bool, payload: bytes) -> tuple[bool, str, bool]:
    """``(accepted, detail, malformed)`` of one ``tare`` reply (``ok``: a Zenoh ok-reply, else an error reply).

    Only a well-formed :class:`TareReply` with ``ok`` true accepts; a refusal's detail is the
    gateway's ``error``; an error reply or an unparsable payload is a failure.
    """
    if not ok:
        return False, f"tare query failed: {bytes(payload)[:200]!r}", False
    try:
        reply = TareReply.from_payload(payload)
    except PayloadError as e:
        return False, f"bad tare reply: {e}", True
    if reply.ok:
        return True, f"tare {reply.previous_tare_kg} -> {reply.tare_kg} kg", False
    return False, reply.error or f"tare refused ({reply.reason})", False
