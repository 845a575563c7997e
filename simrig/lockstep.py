"""Lock-step rig time: the simrig steps only when the gateway has answered the step before.

:class:`LockstepRunner` paces a :class:`~simrig.node.SimRigNode` by the gateway's STEP_ACK frames
instead of the wall clock (contract: ``rig.dbc`` RIG_CLOCK ``lockstep`` and STEP_ACK,
``docs/simrig.md`` "Lock-step"):

1. Start: RIG_CLOCK ``time 0, lockstep 1`` (no other frame) every ``HELLO_PERIOD_S`` of wall
   time until the gateway acknowledges time 0 (it does once its controller is there, see
   ``gateway/lockstep.py``). Nothing moves before: rig time starts at the same point every run.
2. Each step: watchdogs, physics, the step's frames (RIG_CLOCK ``lockstep 1``); then receive in
   bus order, applying every command, up to the STEP_ACK whose ``time`` is this step's. Frames
   after that ACK belong to the next step: they stay on the bus, so which commands a step sees
   never depends on scheduling.
3. No ACK within ``ack_timeout_s`` of wall time (gateway dead or hung): rig time runs on at
   ``speed`` (free-running, the drives' 100 ms rig-time command timeout acts as on a rig) until
   an ACK arrives again. The default is longer than the gateway's own wait for its controller
   (1 s), so a gateway that is waiting is never taken for a dead one.

``speed`` = ``math.inf`` steps as fast as the participants answer; a finite ``speed`` also keeps
rig time at most wall time × speed.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from dataclasses import dataclass

from gateway.contract.errors import LinkError
from simrig.node import SimRigNode

logger = logging.getLogger(__name__)

#: Wall time without a STEP_ACK after which rig time runs on without the gateway, s.
DEFAULT_ACK_TIMEOUT_S = 3.0
#: RIG_CLOCK ``time`` resolution (DBC scale): an ACK matches a step within half of it.
TIME_RESOLUTION_S = 0.001


@dataclass
class LockstepCounters:
    """What the lock-step pacing saw (printed at exit)."""

    acks: int = 0
    stale_acks: int = 0  # an ACK for another step (late, after a timeout)
    ack_timeouts: int = 0  # steps that ran on without an ACK
    hellos: int = 0
    wait_wall_s: float = 0.0  # wall time spent waiting for ACKs


def parse_speed(text: str) -> float:
    """``--speed``: a factor > 0, or ``max`` (math.inf: as fast as the lock-step participants answer)."""
    if text.strip().lower() == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0 or max, got {text}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0 or max, got {text}")
    return value


class LockstepRunner:
    """Run ``node`` in lock-step with the gateway (see the module docstring)."""

    #: Wall time between two start-up RIG_CLOCK frames while no gateway has answered, s.
    HELLO_PERIOD_S = 0.1
    #: Longest single blocking receive, s (bounds the reaction to ``stop``).
    RECV_SLICE_S = 0.05

    def __init__(self, node: SimRigNode, ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S) -> None:
        if not ack_timeout_s > 0.0:
            raise ValueError(f"ack_timeout_s must be > 0, got {ack_timeout_s}")
        self.node = node
        self.ack_timeout_s = ack_timeout_s
        self.counters = LockstepCounters()
        self.waiting = True  # False while rig time runs on without the gateway
        node.lockstep = True

    # --- start ----------------------------------------------------------------------------------
    def start(self, stop: threading.Event | None = None, timeout_s: float | None = None) -> bool:
        """Send start-up RIG_CLOCK frames until the gateway acknowledges time 0; False on stop/timeout."""
        node = self.node
        deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            node.send_frame("RIG_CLOCK", {"time": node.rig.t_s, "speed": node.speed, "lockstep": 1})
            self.counters.hellos += 1
            if self._await_ack(node.rig.t_s, self.HELLO_PERIOD_S, stop):
                logger.info("lock-step: gateway answered after %d start-up clock frames", self.counters.hellos)
                return True
        return False

    # --- stepping -------------------------------------------------------------------------------
    def step(self, stop: threading.Event | None = None) -> None:
        """One rig step, then wait for its ACK (applying commands in bus order) or time out."""
        node = self.node
        node.advance()
        waiting = self.waiting
        if not self._await_ack(node.clock_sent_s, self.ack_timeout_s if waiting else 0.0, stop):
            if waiting and not (stop is not None and stop.is_set()):
                logger.warning("lock-step: no STEP_ACK for rig time %.3f s in %.1f s wall: rig time runs on",
                               node.clock_sent_s, self.ack_timeout_s)
                self.waiting = False
            self.counters.ack_timeouts += 1

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None) -> int:
        """Start, then step for ``duration_s`` of rig time (or until ``stop``); returns steps run."""
        node = self.node
        if not self.start(stop):
            return 0
        limit = None if duration_s is None else max(0, round(duration_s / node.STEP_S))
        period = node.STEP_S / node.speed if math.isfinite(node.speed) else 0.0
        base = time.monotonic()
        done = 0
        while limit is None or done < limit:
            if stop is not None and stop.is_set():
                break
            self.step(stop)
            done += 1
            if period > 0.0:
                delay = base + done * period - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
                else:
                    base = time.monotonic() - done * period  # held back by a participant: no catching up
            elif not self.waiting:
                time.sleep(0)  # running on flat out: let an in-process CAN server deliver frames
        return done

    def _await_ack(self, t_s: float, timeout_s: float, stop: threading.Event | None) -> bool:
        """Receive (applying commands) until the STEP_ACK of rig time ``t_s``; False after ``timeout_s``."""
        node = self.node
        ack_id = node.codec.frame_id("STEP_ACK")
        start = time.monotonic()
        deadline = start + timeout_s
        try:
            while True:
                remaining = deadline - time.monotonic()
                if stop is not None and stop.is_set():
                    return False
                try:
                    msg = node.recv(min(max(remaining, 0.0), self.RECV_SLICE_S))
                except LinkError as e:
                    node.link_lost("receive", e)
                    time.sleep(min(max(remaining, 0.0), self.RECV_SLICE_S))
                    msg = None
                if msg is None:
                    if remaining <= 0.0:
                        return False
                    continue
                frame = node.handle_message(msg, node.rig.t_s)
                if frame is None or frame.frame_id != ack_id:
                    continue
                if not self.waiting:  # any ACK: the gateway is back; wait for it from the next step
                    logger.warning("lock-step: gateway answers again at rig time %.3f s", t_s)
                    self.waiting = True
                if abs(frame.signals["time"] - t_s) <= TIME_RESOLUTION_S / 2 + 1e-9:
                    self.counters.acks += 1
                    return True
                self.counters.stale_acks += 1
        finally:
            self.counters.wait_wall_s += time.monotonic() - start
