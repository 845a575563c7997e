"""The simulated rig as a CAN node: commands in, measurement frames out, drive-like timeouts.

:class:`SimRigNode` wraps a :class:`~simrig.plant.LabRig` on any python-can bus. One
:meth:`~SimRigNode.step` is one 20 ms rig step: drain the received frames (non-blocking)
through the strict codec, apply the commands, run the command watchdogs, step the physics and
send the frames that are due per their DBC cycle time (RIG_CLOCK every step). It never sleeps;
:meth:`~SimRigNode.run` paces it to wall time × ``speed``.

Behaviour a gateway can rely on (rig.dbc documents it):

* HOIST_CMD / TOPDRIVE_CMD: ``enable`` 1 runs the drive, 0 stops it (hoist: velocity 0 at once;
  top drive: ramp to 0). A rising edge of ``reset`` clears that drive's latched faults and, once
  the e-stop is released, its ESTOP state.
* No valid PUMP_CMD for ``PUMP_TIMEOUT_S`` (0.5 s) of rig time after the first one: the pump
  stops (no latch; the next PUMP_CMD with ``enable`` 1 starts it again).
* No valid HOIST_CMD (TOPDRIVE_CMD) for ``COMMAND_TIMEOUT_S`` of rig time after the
  first one: the hoist holds (velocity 0) / the top drive ramps to 0, and fault bit
  ``comm_timeout`` latches, already in the status frames stamped 100 ms after the last command
  (state FAULT) until a reset. The watchdog re-arms with the next
  valid frame.
* RIG_CLOCK ``time`` wraps modulo its 32-bit range (2^32 ms, :mod:`gateway.contract.rigclock`)
  instead of saturating at the DBC maximum.
* ``faults`` (:class:`~simrig.faults.FaultSchedule`, ``--fault KIND@T``) break the rig on a
  schedule of its own rig time: a lying or silent clock, silent frames, e-stop, overload, drive faults.
* Frames that fail the codec (unknown id, DLC, CRC, range, replayed counter) are counted by
  kind in :attr:`counters` and ignored. A lost link (python-can-remote server gone) is logged
  and counted; the physics keeps running and the watchdogs stop the drives.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import can

from gateway.contract.codec import CounterTracker, DecodedFrame, RigCodec, TxCounter
from gateway.contract.errors import ConfigError, FrameError, LinkError
from gateway.contract.rigclock import wrap_time_s
from simrig.faults import FaultAction, FaultSchedule
from simrig.plant import LabRig

if TYPE_CHECKING:
    from simrig.cia402_rig import Cia402Drives

try:  # python-can-remote raises its own exceptions when the websocket dies
    from can_remote.protocol import RemoteError
    from can_remote.websocket import WebsocketClosed

    _REMOTE_ERRORS: tuple[type[BaseException], ...] = (RemoteError, WebsocketClosed)
except ImportError:
    _REMOTE_ERRORS = ()  # python-can-remote is the [desk] extra

logger = logging.getLogger(__name__)

#: Per-frame log level, below DEBUG (python-can's RECV_LOGGING_LEVEL).
FRAME_LOG_LEVEL = 9
_LINK_ERRORS: tuple[type[BaseException], ...] = (can.CanError, OSError, *_REMOTE_ERRORS)


@dataclass
class NodeCounters:
    """Frame statistics of a :class:`SimRigNode`."""

    rx_frames: int = 0
    rx_commands: int = 0
    rx_foreign: int = 0  # valid rig frames that are not commands (another node's status)
    missed_commands: int = 0  # counter gaps in accepted commands
    tx_frames: int = 0
    tx_errors: int = 0
    link_errors: int = 0
    bad_frames: Counter[str] = field(default_factory=Counter)  # by error class name
    command_timeouts: Counter[str] = field(default_factory=Counter)  # by drive
    late_master_waits: int = 0  # run() held rig time for a late command (MIN_SILENCE_WALL_S)

    @property
    def bad_total(self) -> int:
        return sum(self.bad_frames.values())


class SimRigNode:
    """A :class:`LabRig` speaking rig.dbc on ``bus``."""

    #: Rig time per step, s (the rig's 50 Hz control rate).
    STEP_S = 0.02
    #: Rig time without a valid command frame after which a drive stops and faults, s.
    COMMAND_TIMEOUT_S = 0.100
    #: Rig time without a valid PUMP_CMD after which the pump stops, s (5 of its 100 ms DBC cycles;
    #: no latch: the next valid PUMP_CMD with enable = 1 starts it again).
    PUMP_TIMEOUT_S = 0.5
    #: Frames drained per step at most (bounds a step when the bus floods).
    MAX_RX_PER_STEP = 1000
    #: In :meth:`run`, a command watchdog also needs this much *wall* time of silence to trip:
    #: before a step that would trip one, run() keeps receiving with rig time standing still until
    #: the command arrives or this long has passed since the last valid one. A master that meets
    #: the real drive's 100 ms deadline in wall time never trips the watchdog, at any speed (at
    #: --speed 10 the rig-time deadline alone is 10 ms of wall time, which a loaded machine's
    #: scheduler misses now and then). At speed ≤ 1 it never waits. 0 disables; step() never waits.
    MIN_SILENCE_WALL_S = 0.100
    #: Rig-time lag behind wall time × speed after which :meth:`run` re-bases instead of catching
    #: up, s. Small on purpose: a burst of back-to-back steps gives the master no chance to send,
    #: so at high speed a short hiccup of this process would otherwise trip the command watchdogs.
    MAX_LAG_RIG_S = 0.04
    #: Minimum rig time between two log lines about a lost link, s.
    LINK_LOG_INTERVAL_S = 5.0
    COMMANDS = ("HOIST_CMD", "TOPDRIVE_CMD", "PUMP_CMD")
    STATUS = ("RIG_CLOCK", "INTERLOCKS", "HOIST_STATUS", "TOPDRIVE_STATUS", "LOADCELL", "PUMP_STATUS")

    def __init__(self, bus: can.BusABC, rig: LabRig, codec: RigCodec | None = None, speed: float = 1.0,
                 faults: FaultSchedule | None = None, drives: Cia402Drives | None = None) -> None:
        if not speed > 0.0:
            raise ConfigError(f"speed must be > 0, got {speed}")
        self.bus = bus
        self.rig = rig
        self.faults = faults if faults is not None else FaultSchedule()
        self.codec = codec if codec is not None else RigCodec()
        self.speed = float(speed)
        self.counters = NodeCounters()
        self.steps = 0
        self._tx = TxCounter()
        self._tracker = CounterTracker()
        self._cmd_ids = {self.codec.frame_id(n): n for n in self.COMMANDS}
        self._ack_id = self.codec.frame_id("STEP_ACK")
        #: RIG_CLOCK ``lockstep`` flag: set by :class:`simrig.lockstep.LockstepRunner`.
        self.lockstep = False
        #: ``time`` of the last RIG_CLOCK sent (what the gateway's STEP_ACK echoes; faults may skew it).
        self.clock_sent_s = 0.0
        self._cycle_steps = {n: max(1, round(self.codec.cycle_time_s(n) / self.STEP_S)) for n in self.STATUS}
        self._ranges = {
            (m.name, s.name): (float(s.minimum), float(s.maximum))
            for m in self.codec.database.messages
            for s in m.signals
            if s.minimum is not None and s.maximum is not None
        }
        self._last_cmd_t: dict[str, float | None] = {"HOIST_CMD": None, "TOPDRIVE_CMD": None}
        self._last_cmd_wall = {"HOIST_CMD": 0.0, "TOPDRIVE_CMD": 0.0}
        self._reset_bit = {"HOIST_CMD": False, "TOPDRIVE_CMD": False}
        self._last_pump_t: float | None = None
        self._last_link_log_t = -float("inf")
        #: ``--drives cia402``: hoist and top drive are CiA 402 slaves instead of HOIST_/TOPDRIVE_ frames.
        self.drives = drives

    @property
    def rig_time_s(self) -> float:
        return self.rig.t_s

    # --- e-stop input ------------------------------------------------------------------------
    def press_estop(self) -> None:
        """Press the rig's e-stop: both axes stop at once, drives go to ESTOP."""
        logger.warning("e-stop pressed at rig time %.3f s", self.rig.t_s)
        self.rig.set_estop(True)

    def release_estop(self) -> None:
        """Release the e-stop; the drives stay in ESTOP until each gets a reset."""
        logger.info("e-stop released at rig time %.3f s", self.rig.t_s)
        self.rig.set_estop(False)

    # --- one rig step ------------------------------------------------------------------------
    def step(self) -> None:
        """Receive, apply commands, watchdogs, physics, transmit. Never blocks."""
        self._receive(self.rig.t_s)
        self.advance()

    def advance(self) -> None:
        """Watchdogs, physics, transmit: a step without receiving (lock-step receives on its own)."""
        t = self.rig.t_s
        self._watchdogs(t)
        if self.faults:
            self._apply_faults(t)
        if self.drives is not None:
            self.drives.step()
        self.rig.step(self.STEP_S)
        self._transmit()
        self.steps += 1

    def _receive(self, t: float) -> None:
        for _ in range(self.MAX_RX_PER_STEP):
            try:
                msg = self._recv()
            except LinkError as e:
                self._link_lost("receive", e)
                return
            if msg is None:
                return
            self.handle_message(msg, t)

    def handle_message(self, msg: can.Message, t: float) -> DecodedFrame | None:
        """Decode one received frame and apply it if it is a command; return it if it was valid.

        A STEP_ACK (lock-step, :mod:`simrig.lockstep`) is returned, not applied; other valid
        frames that are not commands (another node's status) are counted and ignored.
        """
        self.counters.rx_frames += 1
        if self.drives is not None and self.drives.owns(msg.arbitration_id):
            self.drives.notify(msg)  # CANopen: NMT, SDO, RPDO, the master's heartbeat
            return None
        try:
            frame = self.codec.decode_message(msg)
            name = self._cmd_ids.get(frame.frame_id)
            if name is None:
                if frame.frame_id != self._ack_id:
                    self.counters.rx_foreign += 1
                    return None
                self._tracker.check(frame)
                return frame
            self.counters.missed_commands += self._tracker.check(frame)
        except FrameError as e:
            self.counters.bad_frames[type(e).__name__] += 1
            logger.debug("dropped frame 0x%03X at rig time %.3f s: %s", msg.arbitration_id, t, e)
            return None
        logger.log(FRAME_LOG_LEVEL, "rx %s %s", name, frame.signals)
        self.counters.rx_commands += 1
        self._apply(name, frame, t)
        return frame

    def recv(self, timeout_s: float = 0.0) -> can.Message | None:
        """One frame from the bus (None after ``timeout_s``); raises :class:`LinkError` if the link is dead."""
        return self._recv(timeout_s)

    def _recv(self, timeout_s: float = 0.0) -> can.Message | None:
        try:
            return self.bus.recv(timeout=timeout_s)
        except _LINK_ERRORS as e:
            raise LinkError(f"CAN receive on {self.bus.channel_info} failed: {type(e).__name__}: {e}") from e

    def _apply(self, name: str, frame: DecodedFrame, t: float) -> None:
        sig = frame.signals
        rig = self.rig
        if name == "PUMP_CMD":
            self._last_pump_t = t
            rig.set_flow(sig["flow_setpoint"])
            rig.enable_pump(sig["enable"] >= 0.5)
            return
        self._last_cmd_t[name] = t
        self._last_cmd_wall[name] = time.monotonic()
        reset = sig["reset"] >= 0.5
        rising = reset and not self._reset_bit[name]
        self._reset_bit[name] = reset
        if name == "HOIST_CMD":
            if rising:
                logger.info("hoist reset at rig time %.3f s", t)
                rig.reset_hoist()
            rig.set_hoist_velocity(sig["velocity_setpoint"])
            rig.enable_hoist(sig["enable"] >= 0.5)
        else:
            if rising:
                logger.info("top-drive reset at rig time %.3f s", t)
                rig.reset_topdrive()
            rig.set_rpm(sig["rpm_setpoint"])
            rig.enable_topdrive(sig["enable"] >= 0.5)

    def _silence_expires(self, t: float, last: float | None) -> bool:
        """Whether the silence since ``last`` reaches COMMAND_TIMEOUT_S by the end of this step.

        Tripping at the start of that step (not one step after it has passed) means the frames sent
        at its end, stamped ``last + COMMAND_TIMEOUT_S``, already show the drive holding.
        """
        return last is not None and t + self.STEP_S - last >= self.COMMAND_TIMEOUT_S - 1e-9

    def _watchdogs(self, t: float) -> None:
        last_pump = self._last_pump_t
        if last_pump is not None and t + self.STEP_S - last_pump >= self.PUMP_TIMEOUT_S - 1e-9:
            logger.warning("PUMP_CMD: no valid frame for %.0f ms rig time: pump stops", (t - last_pump) * 1000)
            self.rig.enable_pump(False)
            self.counters.command_timeouts["PUMP_CMD"] += 1
            self._last_pump_t = None
            self._tracker.reset(self.codec.frame_id("PUMP_CMD"))
        for name, last in self._last_cmd_t.items():
            if not self._silence_expires(t, last):
                continue
            hoist = name == "HOIST_CMD"
            logger.warning("%s: no valid frame for %.0f ms rig time: %s", name, (t - last) * 1000,
                           "hoist holds" if hoist else "top drive ramps to 0")
            self.rig.trip_comm_timeout(hoist=hoist, topdrive=not hoist)
            self.counters.command_timeouts[name] += 1
            self._last_cmd_t[name] = None  # re-armed by the next valid frame
            self._tracker.reset(self.codec.frame_id(name))  # a restarted master may restart its counter

    def _apply_faults(self, t: float) -> None:
        """Scheduled faults (``--fault``) that begin or end in this step: e-stop, drive faults."""
        for line in self.faults.changes(t, t + self.STEP_S):
            logger.warning("%s (rig step %.3f-%.3f s)", line, t, t + self.STEP_S)
        for action in self.faults.events(t, t + self.STEP_S):
            if action is FaultAction.PRESS_ESTOP:
                self.press_estop()
            elif action is FaultAction.RELEASE_ESTOP:
                self.release_estop()
            else:
                self.rig.trip_drive_fault(hoist=action is FaultAction.HOIST_DRIVE_FAULT,
                                          topdrive=action is FaultAction.TOPDRIVE_DRIVE_FAULT)

    # --- transmit ----------------------------------------------------------------------------
    def _transmit(self) -> None:
        s = self.rig.state
        n = self.steps
        frames: list[tuple[str, dict[str, float]]] = []
        due = self._cycle_steps
        faults = self.faults
        if n % due["RIG_CLOCK"] == 0:
            # RIG_CLOCK time wraps modulo its 32-bit range instead of saturating (consumers unwrap).
            self.clock_sent_s = wrap_time_s(faults.clock_time(s.t_s))
            frames.append(("RIG_CLOCK", {"time": self.clock_sent_s, "speed": faults.clock_speed(s.t_s, self.speed),
                                         "lockstep": int(self.lockstep)}))
        if n % due["INTERLOCKS"] == 0:
            frames.append(("INTERLOCKS", {"upper_limit": s.upper_limit, "lower_limit": s.lower_limit,
                                          "estop": s.estop, "target_depth": s.target_depth}))
        # PUMP_STATUS before the drive and load-cell frames: the gateway's cycle runs on the last
        # of those, so the step's pump reading is already in (lock-step: nothing of a step after its cycle).
        if n % due["PUMP_STATUS"] == 0:
            frames.append(("PUMP_STATUS", {"flow": s.flow_lpm, "pressure": s.pressure_bar,
                                           "state": int(s.pump_state)}))
        cia402 = self.drives is not None  # then the CiA 402 TPDOs carry the drive status
        if n % due["HOIST_STATUS"] == 0 and not cia402:
            frames.append(("HOIST_STATUS", {"position": s.block_pos_m, "velocity": s.hoist_vel_m_s,
                                            "state": int(s.hoist_state), "fault": int(s.hoist_fault)}))
        if n % due["TOPDRIVE_STATUS"] == 0 and not cia402:
            frames.append(("TOPDRIVE_STATUS", {"rpm": s.rpm, "torque": s.torque_nm,
                                               "state": int(s.topdrive_state), "fault": int(s.topdrive_fault)}))
        if n % due["LOADCELL"] == 0:
            frames.append(("LOADCELL", {"hookload": s.hookload_kg,
                                        "overload": s.overload or faults.overload(s.t_s)}))
        for name, signals in frames:
            if faults and faults.silenced(name, s.t_s):
                continue
            self._send(name, signals, s.t_s)
        if self.drives is not None:  # the CiA 402 TPDOs carry the drive status instead
            self.drives.transmit(silent={n for n in ("HOIST_STATUS", "TOPDRIVE_STATUS")
                                         if faults and faults.silenced(n, s.t_s)})

    def send_frame(self, name: str, signals: dict[str, float]) -> None:
        """Send one frame now, stamped with the current rig time (range-clamped like every frame)."""
        self._send(name, signals, self.rig.t_s)

    def _send(self, name: str, signals: dict[str, float], t: float) -> None:
        ranges = self._ranges
        clamped = {}
        for key, value in signals.items():
            lo, hi = ranges[(name, key)]
            clamped[key] = min(max(float(value), lo), hi)  # a reading outside the DBC range saturates
        try:
            msg = self.codec.encode_message(name, clamped, self._tx.next(name), timestamp=t)
        except FrameError as e:  # our own bug, not the bus's: count it and keep the rig running
            self.counters.tx_errors += 1
            logger.error("cannot encode %s at rig time %.3f s: %s", name, t, e)
            return
        try:
            self.bus.send(msg)
        except _LINK_ERRORS as e:
            self._link_lost("send", LinkError(f"CAN send of {name} failed: {type(e).__name__}: {e}"))
            return
        self.counters.tx_frames += 1

    def link_lost(self, what: str, error: LinkError) -> None:
        """Count and (rate-limited) log a lost link."""
        self._link_lost(what, error)

    def _link_lost(self, what: str, error: LinkError) -> None:
        self.counters.link_errors += 1
        t = self.rig.t_s
        if t - self._last_link_log_t >= self.LINK_LOG_INTERVAL_S:
            self._last_link_log_t = t
            logger.error("CAN link lost on %s at rig time %.3f s (%d link errors so far): %s",
                         what, t, self.counters.link_errors, error)

    # --- pacing ------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, stop: threading.Event | None = None) -> int:
        """Step at wall time × ``speed`` for ``duration_s`` of rig time (or until ``stop``).

        Returns the number of steps run. If the machine cannot keep up it runs flat out; after a
        lag of more than ``MAX_LAG_RIG_S`` it re-bases instead of bursting to catch up (rig time
        then runs a little slower than ``speed``; RIG_CLOCK tells consumers the truth).
        """
        limit = None if duration_s is None else max(0, round(duration_s / self.STEP_S))
        period = self.STEP_S / self.speed
        max_lag_s = self.MAX_LAG_RIG_S / self.speed
        base = time.monotonic()
        done = 0
        while limit is None or done < limit:
            if stop is not None and stop.is_set():
                break
            if self.MIN_SILENCE_WALL_S > 0.0 and self._await_late_commands(stop):
                base = time.monotonic() - done * period  # rig time stood still: no catching up
            self.step()
            done += 1
            delay = base + done * period - time.monotonic()
            if delay > 0.0:
                if stop is not None:
                    stop.wait(delay)
                else:
                    time.sleep(delay)
            else:
                if delay < -max_lag_s:
                    base = time.monotonic() - done * period
                time.sleep(0)  # let other threads (an in-process CAN server) deliver commands
        return done

    def _await_late_commands(self, stop: threading.Event | None) -> bool:
        """Hold rig time while a watchdog would trip on less than MIN_SILENCE_WALL_S of wall silence.

        Returns whether it waited. Bounded by MIN_SILENCE_WALL_S (1 ms polls).
        """
        waited = False
        for _ in range(int(self.MIN_SILENCE_WALL_S / 0.001) + 2):
            t = self.rig.t_s
            now = time.monotonic()
            late = any(self._silence_expires(t, last)
                       and now - self._last_cmd_wall[name] < self.MIN_SILENCE_WALL_S
                       for name, last in self._last_cmd_t.items())
            if not late or (stop is not None and stop.is_set()):
                break
            if not waited:
                self.counters.late_master_waits += 1
                waited = True
            self._receive(t)
            time.sleep(0.001)
        return waited
