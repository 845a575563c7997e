"""The gateway's side of lock-step rig time (pure: callers pass the monotonic wall time).

A simulated rig asks for lock-step with RIG_CLOCK ``lockstep = 1`` (``rig.dbc``); a real rig never
does, and then nothing here acts. In lock-step:

* **start**: the rig sends RIG_CLOCK ``time 0`` alone until it gets STEP_ACK ``time 0``; the
  gateway answers once a controller is present (``alive/controller``), or after
  ``start_timeout_s`` without one, so rig time starts at the same point in every run.
* **each step**: after the cycle of step k (drive commands sent, ``meas`` published) the gateway
  sends STEP_ACK ``time t_k`` and, while its controller answers, *holds* every CAN frame that
  follows (the rig's step k+1) until the controller's ``lockstep/controller`` reply for
  ``t_k`` has arrived, with the commands it names handled. So step k+1's cycle acts on exactly
  the controller's answer to ``meas`` k, whatever the scheduling.
* **timeouts**: no reply within ``reply_timeout_s`` of wall time (controller stopped, hung), or
  its liveliness token gone (killed): the held frames go through, rig time runs on and the
  gateway's rig-time watchdog acts as on a rig. The controller counts as absent (no more
  waiting) until its next reply.

:class:`LockstepGate` keeps that state; :class:`~gateway.bridge.Gateway` holds the frames and
sends the ACKs.
"""

from __future__ import annotations

from dataclasses import dataclass

#: RIG_CLOCK ``time`` resolution (DBC scale): a reply matches a step within half of it.
TIME_RESOLUTION_S = 0.001


@dataclass(frozen=True)
class LockstepConfig:
    """``[lockstep]`` of the gateway config (wall seconds: they bound waiting, not rig behaviour)."""

    #: Honour a rig's lock-step request at all. Off on a real rig's gateway (the default): a rig
    #: that sets RIG_CLOCK ``lockstep`` then gets no STEP_ACK and, more important, cannot switch
    #: off the own-time watchdog and clock checks. ``simrig bench`` turns it on for its own gateway.
    allowed: bool = False
    reply_timeout_s: float = 1.0  # wait this long for the controller's answer to a step, then run on
    start_timeout_s: float = 60.0  # start rig time without a controller after this long
    clock_timeout_s: float = 5.0  # rig silent this long after its last step or our release: it is gone


@dataclass
class LockstepStats:
    """Counters for ``state/gateway`` ``lockstep``."""

    acks: int = 0
    replies: int = 0
    late_replies: int = 0  # for a step already released (after a timeout)
    reply_timeouts: int = 0
    controller_gone: int = 0  # releases because the controller's token went away
    wait_wall_s: float = 0.0  # wall time spent holding the rig for the controller


class LockstepGate:
    """When the gateway acknowledges and holds lock-step rig steps."""

    def __init__(self, cfg: LockstepConfig) -> None:
        self.cfg = cfg
        self.stats = LockstepStats()
        self.active = False  # the last RIG_CLOCK asked for lock-step
        self.started = False  # the start-up clock was acknowledged
        self.controller_present = False  # alive/controller token seen and not gone
        self.controller_answering = False  # replies expected (False after a timeout, until the next reply)
        self.awaiting_t: float | None = None  # meas t whose reply holds the rig
        self._deadline_mono = 0.0
        self._hold_start_mono = 0.0
        self._first_hello_mono: float | None = None
        self._reply_t: float | None = None  # reply received, waiting for its commands
        self._reply_cmd_seq = 0
        self._progress_mono = 0.0  # last lock-step RIG_CLOCK processed or hold released

    @property
    def holding(self) -> bool:
        """True while the rig's frames are held for the controller's reply."""
        return self.awaiting_t is not None

    # --- rig side -------------------------------------------------------------------------------
    def on_clock(self, lockstep: bool, now_mono_s: float) -> None:
        """Every RIG_CLOCK frame: does the rig ask for lock-step?"""
        self.active = lockstep
        self._progress_mono = now_mono_s
        if not lockstep:
            self.started = False
            self.awaiting_t = None

    def should_start(self, now_mono_s: float) -> bool:
        """A start-up clock frame arrived: acknowledge it now?"""
        if self._first_hello_mono is None:
            self._first_hello_mono = now_mono_s
        if self.controller_present or now_mono_s - self._first_hello_mono >= self.cfg.start_timeout_s:
            self.started = True
            self._first_hello_mono = None
            return True
        return False

    def acked(self, t_s: float, now_mono_s: float) -> None:
        """STEP_ACK for ``t_s`` sent (meas ``t_s`` published): hold if the controller answers."""
        self.stats.acks += 1
        if self.controller_present and self.controller_answering:
            self.awaiting_t = t_s
            self._hold_start_mono = now_mono_s
            self._deadline_mono = now_mono_s + self.cfg.reply_timeout_s

    # --- controller side ------------------------------------------------------------------------
    def on_controller(self, present: bool, now_mono_s: float) -> bool:
        """Token appeared / went; returns True if that released the hold."""
        self.controller_present = present
        self.controller_answering = present
        if not present and self.holding:
            self.stats.controller_gone += 1
            self._release(now_mono_s)
            return True
        return False

    def on_reply(self, t_s: float, cmd_seq: int, now_mono_s: float) -> None:
        """The controller's ``lockstep/controller`` reply: it has sent everything for meas ``t_s``."""
        self.stats.replies += 1
        self.controller_answering = True
        if self.awaiting_t is None or abs(t_s - self.awaiting_t) > TIME_RESOLUTION_S / 2:
            self.stats.late_replies += 1
            return
        self._reply_t, self._reply_cmd_seq = t_s, cmd_seq

    def ready(self, handled_cmd_seq: int, now_mono_s: float) -> bool:
        """Release now? (reply in with its commands handled, or the wall timeout passed)."""
        if self.awaiting_t is None:
            return False
        if self._reply_t is not None and handled_cmd_seq >= self._reply_cmd_seq:
            self._release(now_mono_s)
            return True
        if now_mono_s >= self._deadline_mono:
            self.stats.reply_timeouts += 1
            self.controller_answering = False
            self._release(now_mono_s)
            return True
        return False

    def clock_expected(self, now_mono_s: float) -> bool:
        """False while a lock-step rig may legitimately be silent (held, or stepping after our answer).

        The gateway's rig-clock fallback (extrapolation after ``link.clock_timeout_s``) then waits:
        a lock-step clock stands still whenever a participant is slow, and only a rig silent for
        ``clock_timeout_s`` after its last step (or our release) counts as gone.
        """
        if not self.active:
            return True
        return not self.holding and now_mono_s - self._progress_mono >= self.cfg.clock_timeout_s

    def deadline_mono_s(self) -> float | None:
        """When the hold times out (None when not holding)."""
        return self._deadline_mono if self.awaiting_t is not None else None

    def _release(self, now_mono_s: float) -> None:
        self.stats.wait_wall_s += max(0.0, now_mono_s - self._hold_start_mono)
        self._progress_mono = now_mono_s
        self.awaiting_t = None
        self._reply_t = None

    def snapshot(self) -> dict[str, object]:
        """``state/gateway`` ``lockstep`` map."""
        s = self.stats
        return {"active": self.active, "started": self.started, "holding": self.holding,
                "controller_present": self.controller_present, "controller_answering": self.controller_answering,
                "acks": s.acks, "replies": s.replies, "late_replies": s.late_replies,
                "reply_timeouts": s.reply_timeouts, "controller_gone": s.controller_gone,
                "wait_wall_s": round(s.wait_wall_s, 3),
                "reply_timeout_s": self.cfg.reply_timeout_s}
