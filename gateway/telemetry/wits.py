"""WITS-0 ASCII feed over TCP: ``telemetry wits --listen 127.0.0.1:PORT`` (record 01, time based).

Every ``period_s`` each connected client gets one WITS level-0 record::

    &&
    0101<well id = rig id>
    0105<YYMMDD>          (UTC)
    0106<HHMMSS>          (UTC)
    0108<bit depth, M>    0110<hole depth, M>   0112<block position, M>  0113<ROP, M/HR>
    0114<hook load, KDN>  0116<WOB, KDN>        0118<torque, KNM>        0120<RPM>
    !!

lines ended by CR LF, values in WITS metric units (:data:`gateway.telemetry.units.WITS_ITEMS`).
Values come from the latest ``meas`` (block position, hook load, WOB, torque, RPM) and
``state/controller`` (ROP, and depths relative to the first tag point); an item whose source is
absent is left out. When ``meas`` has been silent for :data:`STALE_S` nothing is sent: a rig
display must see the data stop, not a frozen value. Read-only on Zenoh; what clients send is
ignored. :func:`wits0_record` and :class:`WitsValues` are pure; :class:`WitsServer` is the thin
TCP loop.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from datetime import UTC, datetime
from typing import Any

import zenoh

from gateway.contract.errors import ConfigError, PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import telemetry
from gateway.telemetry.units import WITS_FEED, WITS_ITEMS

logger = logging.getLogger(__name__)

#: No record is sent once ``meas`` has been silent this long, s.
STALE_S = 2.0
#: A client that does not take a record within this is dropped, s.
SEND_TIMEOUT_S = 1.0
CRLF = "\r\n"


def _num(value: Any) -> float | None:
    return None if isinstance(value, bool) or not isinstance(value, (int, float)) else float(value)


def wits0_record(values: dict[str, float | None], wall_s: float, well_id: str) -> bytes:
    """One WITS-0 record 01 of ``values`` (rigbus columns -> rigbus units) at UNIX time ``wall_s``."""
    stamp = datetime.fromtimestamp(wall_s, UTC)
    lines = ["&&", f"0101{well_id}", f"0105{stamp:%y%m%d}", f"0106{stamp:%H%M%S}"]
    for column in WITS_FEED:
        value = values.get(column)
        if value is None:
            continue
        item = WITS_ITEMS[column]
        lines.append(f"{item.item}{value * item.factor:.{item.decimals}f}")
    lines.append("!!")
    return (CRLF.join(lines) + CRLF).encode("ascii")


def parse_wits0(data: bytes) -> list[dict[str, str]]:
    """Records of a WITS-0 byte stream: ``{"0116": "0.02452", ...}`` each (for tests and tools)."""
    records, current = [], None
    for line in data.decode("ascii").split(CRLF):
        if line == "&&":
            current = {}
        elif line == "!!" and current is not None:
            records.append(current)
            current = None
        elif current is not None and len(line) >= 4:
            current[line[:4]] = line[4:]
    return records


class WitsValues:
    """Latest meas and controller values, thread-safe; the receiver's monotonic clock is passed in."""

    def __init__(self) -> None:
        self._meas: dict[str, Any] = {}
        self._ctl: dict[str, Any] = {}
        self._meas_mono_s: float | None = None
        self._lock = threading.Lock()

    def on_meas(self, obj: dict[str, Any], mono_s: float) -> None:
        with self._lock:
            self._meas, self._meas_mono_s = obj, mono_s

    def on_controller(self, obj: dict[str, Any]) -> None:
        with self._lock:
            self._ctl = obj

    def values(self, mono_s: float) -> dict[str, float | None] | None:
        """The feed's values, or None when ``meas`` is absent or stale."""
        with self._lock:
            if self._meas_mono_s is None or mono_s - self._meas_mono_s > STALE_S:
                return None
            m, c = self._meas, self._ctl
            bit = _num(m.get("bit_depth_m")) if "bit_depth_m" in m else _num(c.get("depth_m"))
            hole = _num(m.get("hole_depth_m")) if "hole_depth_m" in m else _num(c.get("max_depth_m"))
            return {"bit_depth_m": bit, "hole_depth_m": hole, "block_pos_m": _num(m.get("block_pos_m")),
                    "rop_m_h": _num(c.get("rop_m_h")), "hookload_kg": _num(m.get("hookload_kg")),
                    "wob_kg": _num(m.get("wob_kg")), "torque_nm": _num(m.get("torque_nm")),
                    "rpm": _num(m.get("rpm"))}


def parse_listen(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"--listen must be HOST:PORT, e.g. 127.0.0.1:7890, got {text!r}")
    return host.strip("[]"), int(port)


class WitsServer:
    """TCP server sending WITS-0 records to every connected client."""

    def __init__(self, listen: str) -> None:
        host, port = parse_listen(listen)
        try:
            self.sock = socket.create_server((host, port))
        except OSError as e:
            raise ConfigError(f"cannot listen for WITS clients on {listen}: {e.strerror or e}") from e
        self.address = self.sock.getsockname()[:2]
        self.clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._accept, name="wits-accept", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                conn, peer = self.sock.accept()
            except OSError:
                return  # closed
            conn.settimeout(SEND_TIMEOUT_S)
            logger.info("WITS client %s connected", peer)
            with self._lock:
                self.clients.append(conn)

    def broadcast(self, data: bytes) -> int:
        """Send ``data`` to every client; drop those that fail. Returns the clients reached."""
        with self._lock:
            clients = list(self.clients)
        sent = 0
        for conn in clients:
            try:
                conn.sendall(data)
                sent += 1
            except OSError as e:
                logger.info("dropping WITS client: %s", e)
                with self._lock:
                    self.clients.remove(conn)
                conn.close()
        return sent

    def close(self) -> None:
        self.sock.close()
        with self._lock:
            for conn in self.clients:
                with contextlib.suppress(OSError):
                    conn.close()
            self.clients.clear()


def run_wits(session: zenoh.Session, rig_id: str, listen: str, stop: threading.Event, period_s: float = 1.0,
             ready: Any = None) -> int:
    """Serve the feed until ``stop``; return the number of records sent (to at least one client)."""
    keys = RigKeys(rig_id)
    values = WitsValues()

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            obj = telemetry(sample.payload.to_bytes())
        except PayloadError:
            return
        if str(sample.key_expr) == keys.meas:
            values.on_meas(obj, time.monotonic())
        else:
            values.on_controller(obj)

    server = WitsServer(listen)
    subs = [session.declare_subscriber(keys.meas, on_sample),
            session.declare_subscriber(keys.state_controller, on_sample)]
    if ready is not None:
        ready(f"{server.address[0]}:{server.address[1]}")
    records = 0
    try:
        while not stop.wait(period_s):
            current = values.values(time.monotonic())
            if current is not None and server.broadcast(wits0_record(current, time.time(), rig_id)):
                records += 1
    finally:
        for sub in subs:
            sub.undeclare()
        server.close()
    return records
