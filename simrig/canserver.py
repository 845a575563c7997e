"""Host a python-can-remote server on its own virtual CAN bus, in-process (no kernel CAN needed).

Clients in other processes open ``can.Bus(interface="remote", channel=server.url)``; the rig
node in this process opens ``can.Bus(interface="virtual", channel=server.channel)``. Each
websocket client gets its own virtual bus on that channel inside the server, so every frame
reaches every client and the node.

Rough edges of python-can-remote (``../shared/models.md`` §3): it binds 0.0.0.0 unless told
otherwise (we bind 127.0.0.1 by default), clients never reconnect, and a dead server makes
their next send vanish silently. Stopping the server closes the listening socket; connected
client threads are daemons and end with the process. Upstream, a client that vanishes
mid-send kills the server's sender thread with a traceback and leaves that client's virtual bus
open (its queue then grows with every frame); :class:`_ClientHandler` closes it instead.
"""

from __future__ import annotations

import logging
import socket
import threading
import uuid
from dataclasses import dataclass, field

from can_remote.server import ClientRequestHandler, RemoteServer, RemoteServerProtocol
from can_remote.websocket import WebSocket, WebsocketClosed, get_accept_key

from gateway.contract.errors import ConfigError

logger = logging.getLogger(__name__)

#: Default bind address: loopback only.
DEFAULT_HOST = "127.0.0.1"


class _ServerProtocol(RemoteServerProtocol):
    """python-can-remote's per-client protocol, closing its bus when the client's link dies."""

    def _send_to_client(self) -> None:
        try:
            super()._send_to_client()
        except (OSError, WebsocketClosed) as e:
            logger.info("python-can-remote client gone: %s: %s", type(e).__name__, e)
            self.running = False
        finally:
            self.bus.shutdown()  # idempotent; unregisters the client's virtual bus


class _ClientHandler(ClientRequestHandler):
    """``ClientRequestHandler.start_websocket`` with :class:`_ServerProtocol`."""

    def start_websocket(self) -> None:
        logger.info("python-can-remote connection from %s", self.address_string())
        # Each frame is one small write: without TCP_NODELAY Nagle holds it back until the previous
        # one is acknowledged (delayed ACK: tens of ms on loopback, per lock-step round trip).
        self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "can.json.v1").split(",")]
        protocol_name = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", protocol_name)
        self.end_headers()
        protocol = _ServerProtocol(self.server.config, WebSocket(None, protocol_name, sock=self.request))
        self.server.clients.append(protocol)
        try:
            protocol.run()
        finally:
            self.server.clients.remove(protocol)
            protocol.bus.shutdown()
        logger.info("python-can-remote connection from %s closed", self.address_string())


@dataclass
class CanServer:
    """A running python-can-remote server. ``url`` is what remote clients use as channel."""

    host: str
    port: int
    channel: str
    _server: RemoteServer = field(repr=False)
    _thread: threading.Thread = field(repr=False)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    def stop(self) -> None:
        """Stop serving and close the listening socket (idempotent)."""
        if self._thread.is_alive():
            self._server.shutdown()
            self._thread.join(timeout=5.0)
        self._server.server_close()
        logger.info("python-can-remote server %s stopped", self.url)

    def __enter__(self) -> CanServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, ``PORT``) -> (host, port); the host defaults to loopback."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f'Expected HOST:PORT for the CAN server, got "{text}"') from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"CAN server port must be in [0, 65535], got {port}")
    return host, port


def start_can_server(host: str = DEFAULT_HOST, port: int = 0, channel: str | None = None) -> CanServer:
    """Start a server on ``host:port`` (port 0 picks a free one) wrapping virtual ``channel``."""
    channel = channel or f"rigbus-simrig-{uuid.uuid4().hex[:12]}"
    try:
        server = RemoteServer(host, port, channel=channel, interface="virtual")
    except OSError as e:
        raise ConfigError(f"Cannot start the CAN server on {host}:{port}: {e}") from e
    server.RequestHandlerClass = _ClientHandler
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                              name=f"can-remote-{server.server_port}", daemon=True)
    thread.start()
    bound_host = server.server_address[0]
    logger.info("python-can-remote server on ws://%s:%d/ (virtual channel %s)", bound_host, server.server_port, channel)
    return CanServer(str(bound_host), int(server.server_port), channel, server, thread)
