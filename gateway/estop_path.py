"""The e-stop's own path from the Zenoh callback to the control thread: never full, never behind a flood.

Every other event (CAN frames, commands, link events, tare queries) goes through one bounded
queue, and a flood fills it: what does not fit is dropped and counted. ``cmd/estop`` must not be
among the dropped, and must not wait behind 10,000 queued frames either. :class:`EstopPath`
holds e-stop payloads apart from that queue:

* an **active** e-stop (``active: true``) goes to a one-slot mailbox that is never full: a newer
  one replaces an older one (one is enough to latch; an active e-stop is never rejected for age
  or order);
* anything else on ``cmd/estop`` (a release, a malformed payload) goes to a small bounded queue
  of its own, so a flood of garbage on ``cmd/estop`` cannot push the real e-stop out.

The control thread takes the e-stops (:meth:`take`) before every other event it handles. Each
payload carries the *arrival number* the bridge gave it, so the bridge can tell a ``cmd/reset``
that was sent before the e-stop it is now behind (and must not clear it).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from gateway.contract.errors import PayloadError
from gateway.contract.payloads import EstopCommand


@dataclass(frozen=True, slots=True)
class EstopEvent:
    arrival: int  # the bridge's arrival number (orders it against the main queue's events)
    data: bytes
    active: bool  # parsed as an active e-stop (a malformed payload is not)


class EstopPath:
    """Thread-safe: :meth:`post` from Zenoh callback threads, :meth:`take` from the control thread."""

    #: Non-active ``cmd/estop`` payloads held at most (releases, garbage); more are dropped and counted.
    QUEUE_SIZE = 100

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._active: EstopEvent | None = None
        self._other: deque[EstopEvent] = deque()
        self.dropped = 0
        self.superseded = 0  # active e-stops replaced by a newer one before the control thread took them
        self.posted_active = 0

    def post(self, arrival: int, data: bytes) -> bool:
        """Hold one ``cmd/estop`` payload; returns whether it was an active e-stop."""
        try:
            active = EstopCommand.from_payload(data).active
        except PayloadError:
            active = False  # judged (and counted as malformed) by the control thread
        event = EstopEvent(arrival, data, active)
        with self._lock:
            if active:
                if self._active is not None:
                    self.superseded += 1
                self._active = event
                self.posted_active += 1
            elif len(self._other) < self.QUEUE_SIZE:
                self._other.append(event)
            else:
                self.dropped += 1
        return active

    @property
    def pending(self) -> bool:
        return self._active is not None or bool(self._other)

    def take(self) -> list[EstopEvent]:
        """Everything held, the active e-stop first; empties the path."""
        with self._lock:
            events = [self._active] if self._active is not None else []
            events.extend(self._other)
            self._active = None
            self._other.clear()
        return events
