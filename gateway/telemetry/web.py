"""Live web dashboard of one rig: ``telemetry web [--http 127.0.0.1:8080]`` (aiohttp, uPlot).

One process holds a Zenoh session with two subscribers (``rig/<id>/**`` and liveliness on
``rig/<id>/alive/**``) and an aiohttp server. Zenoh's threads feed a
:class:`~gateway.telemetry.dashboard.DashboardState`; the server's event loop sends a frame of
it to every connected browser over a WebSocket (``/ws``) every :data:`FRAME_PERIOD_S`.
Read-only: it declares no publisher, queryable or query, and ignores what browsers send. The
page and uPlot (vendored under ``web_static/vendor/uplot``, MIT) are served from the package:
no CDN, the rig LAN has no internet.

Routes: ``/`` the page, ``/static/...`` its files, ``/ws`` frames, ``/api/frame`` one frame as
JSON (scripts, tests), ``/healthz``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from gateway.contract.errors import ConfigError, PayloadError
from gateway.contract.keys import RigKeys
from gateway.contract.payloads import telemetry
from gateway.telemetry.dashboard import DashboardState

try:
    from aiohttp import WSMsgType, web
except ImportError:  # the [web] extra
    web = None  # type: ignore[assignment]

logger = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).with_name("web_static")
DEFAULT_HTTP = "127.0.0.1:8080"
#: Frames per second sent to browsers (a WOB reading is at most this old plus the network).
FRAME_PERIOD_S = 0.2


def require_aiohttp() -> None:
    if web is None:
        raise ConfigError("the web dashboard needs aiohttp: install rigbus[web] (pip install 'rigbus[web]')")


def parse_http(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); raises :class:`ConfigError`."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"--http must be HOST:PORT, e.g. {DEFAULT_HTTP}, got {text!r}")
    return host.strip("[]"), int(port)


class ZenohFeed:
    """The dashboard's Zenoh side: two subscribers feeding a :class:`DashboardState`."""

    def __init__(self, session: zenoh.Session, rig_id: str) -> None:
        self.keys = RigKeys(rig_id)
        self.state = DashboardState(rig_id)
        self._subs = [
            session.declare_subscriber(self.keys.everything, self._on_sample),
            session.liveliness().declare_subscriber(self.keys.alive_all, self._on_token, history=True),
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        suffix = self.keys.suffix(str(sample.key_expr))
        if suffix is None or sample.kind != zenoh.SampleKind.PUT or suffix.startswith("alive/"):
            return
        try:
            obj: dict[str, Any] | None = telemetry(sample.payload.to_bytes())
        except PayloadError as e:
            logger.debug("%s: bad payload: %s", suffix, e)
            obj = None
        self.state.on_sample(suffix, obj, time.time(), time.monotonic())

    def _on_token(self, sample: zenoh.Sample) -> None:
        suffix = self.keys.suffix(str(sample.key_expr))
        if suffix is not None:
            self.state.on_liveliness(suffix.removeprefix("alive/"), sample.kind == zenoh.SampleKind.PUT)

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(zenoh.ZError):
                sub.undeclare()


def build_app(feed: ZenohFeed) -> Any:
    """The aiohttp application serving ``feed``."""
    require_aiohttp()
    app = web.Application()
    clients: set[Any] = set()

    async def index(request: Any) -> Any:
        return web.FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    async def api_frame(request: Any) -> Any:
        return web.json_response(feed.state.frame(time.monotonic(), time.time()))

    async def healthz(request: Any) -> Any:
        return web.json_response({"ok": True, "rig_id": feed.state.rig_id, "clients": len(clients)})

    async def ws_handler(request: Any) -> Any:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        clients.add(ws)
        try:
            async for msg in ws:  # read-only: whatever a browser sends is ignored
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            clients.discard(ws)
        return ws

    async def broadcaster(app: Any) -> Any:
        async def loop() -> None:
            while True:
                await asyncio.sleep(FRAME_PERIOD_S)
                if not clients:
                    continue
                text = json.dumps(feed.state.frame(time.monotonic(), time.time()), separators=(",", ":"))
                for ws in list(clients):
                    try:
                        await ws.send_str(text)
                    except (ConnectionError, RuntimeError) as e:
                        logger.info("dropping a browser: %s", e)
                        clients.discard(ws)

        task = asyncio.create_task(loop())
        yield
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        for ws in list(clients):
            await ws.close()

    app.cleanup_ctx.append(broadcaster)
    app.router.add_get("/", index)
    app.router.add_get("/api/frame", api_frame)
    app.router.add_get("/healthz", healthz)
    app.router.add_get("/ws", ws_handler)
    app.router.add_static("/static/", STATIC_DIR, show_index=False)
    return app


def serve(session: zenoh.Session, rig_id: str, http: str, stop: threading.Event,
          ready: Any = None) -> None:
    """Serve the dashboard until ``stop`` is set; ``ready(url)`` is called once listening."""
    require_aiohttp()
    host, port = parse_http(http)
    feed = ZenohFeed(session, rig_id)

    async def main() -> None:
        runner = web.AppRunner(build_app(feed), access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as e:
            await runner.cleanup()
            raise ConfigError(f"cannot serve the dashboard on {http}: {e.strerror or e}") from e
        bound = runner.addresses[0][1] if runner.addresses else port
        url = f"http://{host}:{bound}/"
        if ready is not None:
            ready(url)
        try:
            while not stop.is_set():
                await asyncio.sleep(0.1)
        finally:
            await runner.cleanup()

    try:
        asyncio.run(main())
    finally:
        feed.close()
