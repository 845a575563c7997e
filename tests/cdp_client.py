"""A small Chrome DevTools Protocol client for Debian's headless chromium (tests only).

``async with Browser.launch(tmp_dir) as browser: page = await browser.page()`` starts
``chromium --headless --no-sandbox --remote-debugging-port=0`` (no browser download: the system
package), reads the DevTools URL it prints, and talks CDP over aiohttp's WebSocket client.
:class:`Page` collects console errors and uncaught exceptions, evaluates JavaScript, navigates
and takes PNG screenshots. Every wait is bounded.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import aiohttp

CHROMIUM_NAMES = ("chromium", "chromium-browser")
START_TIMEOUT_S = 30.0
CALL_TIMEOUT_S = 20.0


def chromium_path() -> str | None:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Page:
    """One page target: CDP calls, events, console errors."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        self.ws = ws
        self._next = 0
        self._pending: dict[int, asyncio.Future[Any]] = {}
        self.console_errors: list[str] = []
        self.events: list[dict[str, Any]] = []
        self._reader = asyncio.create_task(self._read())

    async def _read(self) -> None:
        async for msg in self.ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                continue
            data = json.loads(msg.data)
            if "id" in data:
                fut = self._pending.pop(data["id"], None)
                if fut is not None and not fut.done():
                    fut.set_result(data)
                continue
            self._on_event(data.get("method", ""), data.get("params", {}))

    def _on_event(self, method: str, params: dict[str, Any]) -> None:
        self.events.append({"method": method, "params": params})
        if method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            description = details.get("exception", {}).get("description")
            self.console_errors.append(f"exception: {details.get('text')} {description}")
        elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            self.console_errors.append("console.error: " + " ".join(str(a.get("value", a.get("description")))
                                                                    for a in params.get("args", [])))
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            self.console_errors.append(f"log: {entry.get('text')} {entry.get('url', '')}")

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._next += 1
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._pending[self._next] = fut
        await self.ws.send_str(json.dumps({"id": self._next, "method": method, "params": params}))
        reply = await asyncio.wait_for(fut, CALL_TIMEOUT_S)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    async def evaluate(self, expression: str) -> Any:
        result = await self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result.get("result", {}).get("value")

    async def wait_for(self, expression: str, timeout_s: float, poll_s: float = 0.05) -> float:
        """Poll ``expression`` until truthy; return the seconds it took (raise on timeout)."""
        start = time.monotonic()
        while time.monotonic() - start < timeout_s:
            if await self.evaluate(expression):
                return time.monotonic() - start
            await asyncio.sleep(poll_s)
        raise TimeoutError(f"not true after {timeout_s} s: {expression}")

    async def goto(self, url: str) -> None:
        await self.call("Page.navigate", url=url)
        await self.wait_for("document.readyState === 'complete'", 20.0)

    async def screenshot(self, path: Path) -> Path:
        result = await self.call("Page.captureScreenshot", format="png")
        path.write_bytes(base64.b64decode(result["data"]))
        return path

    async def close(self) -> None:
        self._reader.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self._reader
        await self.ws.close()


class Browser:
    """A headless chromium process and its DevTools endpoint."""

    def __init__(self, proc: subprocess.Popen[bytes], http: str, session: aiohttp.ClientSession) -> None:
        self.proc, self.http, self.session = proc, http, session
        self.pages: list[Page] = []

    @classmethod
    @contextlib.asynccontextmanager
    async def launch(cls, user_dir: Path, width: int = 1440, height: int = 1000) -> Any:
        exe = chromium_path()
        if exe is None:
            raise FileNotFoundError("chromium")
        proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
             "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
             "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
             f"--user-data-dir={user_dir}", f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        session = aiohttp.ClientSession()
        browser = None
        try:
            port_file = user_dir / "DevToolsActivePort"
            deadline = time.monotonic() + START_TIMEOUT_S
            while not port_file.exists() or len(port_file.read_text().splitlines()) < 2:
                if proc.poll() is not None or time.monotonic() > deadline:
                    err = proc.stderr.read().decode(errors="replace") if proc.poll() is not None else ""
                    raise RuntimeError(f"chromium did not start its DevTools endpoint: {err[-2000:]}")
                await asyncio.sleep(0.05)
            port = int(port_file.read_text().splitlines()[0])
            browser = cls(proc, f"http://127.0.0.1:{port}", session)
            yield browser
        finally:
            if browser is not None:
                for page in browser.pages:
                    await page.close()
            await session.close()
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)

    async def page(self) -> Page:
        async with self.session.put(f"{self.http}/json/new?about:blank") as resp:
            target = await resp.json(content_type=None)
        ws = await self.session.ws_connect(target["webSocketDebuggerUrl"], max_msg_size=64 * 1024 * 1024)
        page = Page(ws)
        self.pages.append(page)
        for domain in ("Page", "Runtime", "Log"):
            await page.call(f"{domain}.enable")
        await page.call("Emulation.setDeviceMetricsOverride", width=1440, height=1000, deviceScaleFactor=1,
                        mobile=False)
        return page


async def check_live_dashboard(url: str, user_dir: Path, screenshot: Path, timeout_s: float = 60.0) -> dict[str, Any]:
    """Open the dashboard of a running rig: no console errors, a WOB reading that keeps changing
    (each new value within 1 s), charts that grow; save a screenshot. Returns what it measured."""
    async with Browser.launch(user_dir) as browser:
        page = await browser.page()
        await page.goto(url)
        wob = "document.getElementById('wob-value').textContent"
        await page.wait_for(f"{wob} !== '-'", timeout_s)
        await page.wait_for("rigbus.charts.wob.data[1].filter(v => v != null).length > 20", timeout_s)
        points0 = await page.evaluate("rigbus.points('wob')")
        gaps_s = []
        for _ in range(5):
            before = await page.evaluate(wob)
            gaps_s.append(await page.wait_for(f"{wob} !== {json.dumps(before)}", 5.0, poll_s=0.02))
        await asyncio.sleep(1.0)
        points1 = await page.evaluate("rigbus.points('wob')")
        await page.screenshot(screenshot)
        return {"update_gaps_s": gaps_s, "points": (points0, points1), "console_errors": list(page.console_errors),
                "badge": await page.evaluate("document.getElementById('gw-badge').textContent")}
