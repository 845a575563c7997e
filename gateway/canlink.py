"""The CAN link: open the bus, read it in a thread, detect link loss, reconnect with backoff, record.

:class:`CanLink` owns one python-can bus made by a factory (so any python-can interface works:
``socketcan``, ``remote``, ``virtual``...). Its reader thread only receives and hands messages to
``on_message``; sends come from the control thread. Every way the link can fail -- recv raising
(python-can-remote ``WebsocketClosed`` when that extra is installed, ``OSError`` of a downed
interface, ``CanError``), a send raising (``BrokenPipeError``) -- is translated into one link-down
event, the bus is shut down and reopened with exponential backoff (bounded) until it works again.
Optional raw recording of every received and sent frame with python-can's writers (``.blf``,
``.asc``, anything ``can.Logger`` knows).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can

from gateway.config import LinkConfig
from gateway.contract.errors import LinkError

logger = logging.getLogger(__name__)


def _remote_failures() -> tuple[type[BaseException], ...]:
    # python-can-remote (the [desk] extra) has its own "websocket closed"; a rig's gateway on
    # kernel CAN runs without it.
    try:
        from can_remote.websocket import WebsocketClosed
    except ImportError:
        return ()
    return (WebsocketClosed,)


#: Exceptions of python-can and its interfaces that mean "the link is gone".
BUS_FAILURES: tuple[type[BaseException], ...] = (can.CanError, OSError, ValueError, *_remote_failures())

BusFactory = Callable[[], can.BusABC]


def no_delay(bus: can.BusABC) -> None:
    """TCP_NODELAY on a bus carried over TCP (python-can-remote): without it Nagle's algorithm holds
    each small frame back until the previous one is acknowledged (tens of ms on loopback)."""
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket) and sock.family in (socket.AF_INET, socket.AF_INET6):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class CanLink:
    """A supervised python-can bus with a reader thread and automatic reconnect."""

    def __init__(
        self,
        bus_factory: BusFactory,
        cfg: LinkConfig,
        on_message: Callable[[can.Message], None],
        on_link: Callable[[bool, str], None],
        record_path: str | Path | None = None,
    ) -> None:
        self._factory = bus_factory
        self.cfg = cfg
        self._on_message = on_message
        self._on_link = on_link
        self._bus: can.BusABC | None = None
        self._lock = threading.Lock()  # guards _bus swaps and the writer
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer: can.Listener | None = can.Logger(str(record_path)) if record_path else None
        self.up = False
        self.backoff_s = cfg.reconnect_initial_s
        self.channel_info = ""
        self.send_failures = 0
        self.recv_failures = 0
        self.open_failures = 0
        self.error_frames = 0
        self.exception: BaseException | None = None

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the bus (retrying in the background if that fails) and start reading."""
        self._thread = threading.Thread(target=self._run_guarded, name="gateway-can-reader", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_bus()
        if self._writer is not None:
            with self._lock:
                self._writer.stop()
                self._writer = None

    def wait_up(self, timeout_s: float) -> bool:
        """Block until the link is up (for CLIs and tests)."""
        deadline = time.monotonic() + timeout_s
        while not self.up and time.monotonic() < deadline and not self._stop.is_set():
            time.sleep(0.005)
        return self.up

    # --- internals ------------------------------------------------------------------------------
    def _open(self) -> bool:
        try:
            bus = self._factory()
        except BUS_FAILURES as e:
            self.open_failures += 1
            logger.warning("cannot open CAN bus (retry in %.2f s): %s: %s", self.backoff_s, type(e).__name__, e)
            return False
        no_delay(bus)
        with self._lock:
            self._bus = bus
        self.channel_info = str(getattr(bus, "channel_info", ""))
        self.up = True
        self.backoff_s = self.cfg.reconnect_initial_s
        logger.warning("CAN link up: %s", self.channel_info)
        self._on_link(True, "connected")
        return True

    def _close_bus(self) -> None:
        with self._lock:
            bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except BUS_FAILURES as e:  # a dead server cannot be told goodbye
                logger.debug("CAN bus shutdown failed: %s: %s", type(e).__name__, e)

    def _link_down(self, cause: str) -> None:
        if not self.up:
            return
        self.up = False
        logger.error("CAN link lost: %s", cause)
        self._on_link(False, cause)

    def _run_guarded(self) -> None:
        try:
            self._run()
        except BaseException as e:  # stored for Gateway.check(), as python-can's Notifier does
            self.exception = e
            self.up = False
            logger.exception("CAN reader thread died")
            raise

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._bus is None and not self._open():
                self._stop.wait(self.backoff_s)
                self.backoff_s = min(self.cfg.reconnect_max_s, self.backoff_s * 2)
                continue
            msg = self.recv_now(self.cfg.recv_timeout_s)
            if msg is not None:
                self._on_message(msg)

    def open_now(self) -> bool:
        """Open the bus in the calling thread (manual mode, without :meth:`start`)."""
        return self._bus is not None or self._open()

    def recv_now(self, timeout_s: float = 0.0) -> can.Message | None:
        """Receive one frame (recorded, error frames counted); a failure takes the link down."""
        bus = self._bus
        if bus is None:
            return None
        try:
            msg = bus.recv(timeout=timeout_s)
        except BUS_FAILURES as e:
            self.recv_failures += 1
            self._link_down(f"recv failed: {type(e).__name__}: {e}")
            self._close_bus()
            return None
        if not self.up:  # a send failed meanwhile: reopen
            self._close_bus()
            return None
        if msg is None:
            return None
        if msg.is_error_frame:
            self.error_frames += 1
        self._record(msg)
        return msg

    def _record(self, msg: can.Message) -> None:
        if self._writer is not None:
            with self._lock:
                if self._writer is not None:
                    self._writer(msg)

    # --- sending --------------------------------------------------------------------------------
    def send(self, msg: can.Message) -> None:
        """Send one frame; raises :class:`LinkError` if the link is down or the send fails."""
        bus = self._bus
        if bus is None or not self.up:
            raise LinkError("CAN link is down")
        try:
            bus.send(msg, timeout=0.01)
        except BUS_FAILURES as e:
            self.send_failures += 1
            self._link_down(f"send failed: {type(e).__name__}: {e}")
            raise LinkError(f"send of 0x{msg.arbitration_id:03X} failed: {type(e).__name__}: {e}") from e
        if msg.timestamp == 0.0:
            msg.timestamp = time.time()
        self._record(msg)
