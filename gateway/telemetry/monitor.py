"""Live terminal view of one rig: latest ``meas``, ``state/*`` and command maps, liveliness, rates, gaps.

:class:`MonitorView` is pure (callers pass ``now_s``, a monotonic clock) and renders a text
frame; :func:`run_monitor` is the thin Zenoh loop that feeds it and redraws a few times a
second, bounded by ``duration_s``. With ``ansi`` the screen is cleared and redrawn in place
(plain ANSI, no curses); without it frames are appended, separated by a rule (for logs, pipes
and tests).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, TextIO

import zenoh

from gateway.contract.errors import ConfigError, PayloadError
from gateway.contract.keys import RigKeys, parse_key
from gateway.contract.payloads import get_seq, telemetry
from gateway.telemetry.recorder import sample_source
from gateway.telemetry.sequence import SequenceTracker

logger = logging.getLogger(__name__)

CLEAR = "\x1b[H\x1b[2J"
#: Keys shown first, in this order; any other key of the rig follows, sorted.
PRIORITY = ("meas", "state/gateway", "state/controller")
#: Liveliness tokens always listed (absent until seen).
TOKENS = ("gateway", "controller")
#: A key not heard from for longer than this is marked STALE, s.
STALE_S = 2.0
LINE_WIDTH = 100


@dataclass(slots=True)
class KeyView:
    """Latest payload of one key and its arrival statistics."""

    obj: dict[str, Any] = field(default_factory=dict)
    last_s: float = 0.0
    count: int = 0
    bad: int = 0
    arrivals_s: deque[float] = field(default_factory=deque)  # arrival times inside the rate window


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def _flat_items(obj: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    items: list[tuple[str, Any]] = []
    for name, value in obj.items():
        if isinstance(value, dict):
            items.extend(_flat_items(value, f"{prefix}{name}."))
        else:
            items.append((prefix + name, value))
    return items


def _wrap(cells: list[str], indent: str = "  ", width: int = LINE_WIDTH) -> list[str]:
    lines, line = [], indent
    for cell in cells:
        if len(line) + len(cell) + 2 > width and line.strip():
            lines.append(line.rstrip())
            line = indent
        line += cell + "  "
    if line.strip():
        lines.append(line.rstrip())
    return lines


#: Figures with a trend (sparkline): (key suffix, field), in display order.
TREND_FIELDS = (("meas", "wob_kg"), ("state/controller", "wob0_kg"), ("state/controller", "rop_m_h"),
                ("meas", "torque_nm"), ("meas", "rpm"), ("meas", "block_pos_m"))
#: One trend point per this many seconds of arrivals (a 10x bench sends 500 meas/s).
TREND_STEP_S = 0.25
#: Points kept per trend (30 s at TREND_STEP_S).
TREND_POINTS = 120


class MonitorView:
    """State of the monitor; feed it samples, render it at any time."""

    #: Window over which arrival rates are averaged, s.
    RATE_WINDOW_S = 1.0

    def __init__(self, rig_id: str) -> None:
        self.keys = RigKeys(rig_id)
        self.views: dict[str, KeyView] = {}
        self.alive: dict[str, bool | None] = {name: None for name in TOKENS}
        self.tracker = SequenceTracker()
        self.trends: dict[str, deque[float]] = {f: deque(maxlen=TREND_POINTS) for _, f in TREND_FIELDS}
        self._trend_s: dict[str, float] = {}
        self._lock = threading.Lock()  # zenoh delivers from its own threads

    def on_payload(self, suffix: str, publisher: str, payload: bytes, now_s: float) -> None:
        """Account one sample of ``rig/<id>/<suffix>``; a bad payload is counted, not shown."""
        with self._lock:
            view = self.views.setdefault(suffix, KeyView())
            try:
                obj = telemetry(payload)
            except PayloadError as e:
                view.bad += 1
                logger.debug("%s: bad payload: %s", suffix, e)
                return
            view.obj, view.last_s = obj, now_s
            view.count += 1
            view.arrivals_s.append(now_s)
            if now_s - self._trend_s.get(suffix, -1e9) >= TREND_STEP_S:
                self._trend_s[suffix] = now_s
                for key, name in TREND_FIELDS:
                    value = obj.get(name)
                    if key == suffix and isinstance(value, (int, float)) and not isinstance(value, bool):
                        self.trends[name].append(float(value))
            try:
                self.tracker.observe(suffix, publisher, get_seq(obj))
            except PayloadError:
                self.tracker.observe_without_seq(suffix)

    def on_liveliness(self, suffix: str, alive: bool) -> None:
        name = suffix.removeprefix("alive/")
        with self._lock:
            self.alive[name] = alive

    def rate_hz(self, view: KeyView, now_s: float) -> float:
        """Arrivals in the last ``RATE_WINDOW_S`` divided by the window."""
        arrivals = view.arrivals_s
        while arrivals and arrivals[0] <= now_s - self.RATE_WINDOW_S:
            arrivals.popleft()
        return len(arrivals) / self.RATE_WINDOW_S

    def snapshot(self, now_s: float) -> dict[str, Any]:
        """A consistent copy of what the views show (for :mod:`~gateway.telemetry.monitor_rich`)."""
        with self._lock:
            keys = {}
            for suffix, view in self.views.items():
                stats = self.tracker.keys.get(suffix)
                age = now_s - view.last_s if view.count else None
                keys[suffix] = {"obj": dict(view.obj), "count": view.count, "bad": view.bad, "age_s": age,
                                "stale": age is None or age > STALE_S, "rate_hz": self.rate_hz(view, now_s),
                                "gaps": stats.gaps if stats else 0, "missed": stats.missed if stats else 0,
                                "last_seq": stats.last_seq if stats else None}
            return {"rig_id": self.keys.rig_id, "keys": keys, "alive": dict(self.alive),
                    "trends": {name: list(values) for name, values in self.trends.items()}}

    def _summary(self) -> str:
        """Gateway state and reasons, controller phase: the line an operator reads first."""
        gw = self.views.get("state/gateway")
        ctl = self.views.get("state/controller")
        gw_text = "-"
        if gw is not None and gw.obj:
            reasons = gw.obj.get("reasons")
            gw_text = f"{gw.obj.get('state', '?')}"
            if isinstance(reasons, list) and reasons:
                gw_text += " (" + ", ".join(str(r) for r in reasons) + ")"
        ctl_text = "-"
        if ctl is not None and ctl.obj:
            ctl_text = str(ctl.obj.get("phase", ctl.obj.get("state", "?")))
        return f"gateway {gw_text}   controller {ctl_text}"

    def render(self, now_s: float) -> str:
        """One text frame."""
        with self._lock:
            meas = self.views.get("meas")
            rig_t = _fmt(meas.obj.get("t")) if meas and meas.obj else "-"
            live = "  ".join(f"{name}: {'ALIVE' if a else ('GONE' if a is False else 'absent')}"
                             for name, a in self.alive.items())
            lines = [f"rig {self.keys.rig_id}   rig time {rig_t} s   {live}", self._summary()]
            order = [k for k in PRIORITY if k in self.views] + sorted(k for k in self.views if k not in PRIORITY)
            for suffix in order:
                view = self.views[suffix]
                stats = self.tracker.keys.get(suffix)
                age = now_s - view.last_s if view.count else float("inf")
                flag = "  STALE" if age > STALE_S else ""
                seq = stats.last_seq if stats else None
                gaps = f"gaps {stats.gaps} ({stats.missed} missed)" if stats else "gaps -"
                lines.append(f"{suffix:<17} seq {seq}  {self.rate_hz(view, now_s):5.1f} Hz  age {age:.2f} s  {gaps}"
                             f"  bad {view.bad}{flag}")
                cells = [f"{name}={_fmt(value)}" for name, value in _flat_items(view.obj)
                         if name not in ("seq",)]
                lines.extend(_wrap(cells))
            if not self.views:
                lines.append(f"(no samples on {self.keys.everything} yet)")
            return "\n".join(lines) + "\n"


def run_monitor(session: zenoh.Session, rig_id: str, out: TextIO, *, duration_s: float | None = None,
                refresh_hz: float = 4.0, ansi: bool = False, stop: threading.Event | None = None,
                rich: bool = False) -> MonitorView:
    """Subscribe to the rig and redraw ``out`` until ``duration_s`` has passed or ``stop`` is set.

    ``rich``: the coloured view of :mod:`~gateway.telemetry.monitor_rich`; else plain text frames
    (``ansi``: redrawn in place).
    """
    view = MonitorView(rig_id)
    draw = None
    if rich:
        from gateway.telemetry.monitor_rich import RichScreen

        draw = RichScreen(out)
    stop = stop or threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            _, suffix = parse_key(str(sample.key_expr))
        except ConfigError:
            return
        view.on_payload(suffix, sample_source(sample)[0], sample.payload.to_bytes(), time.monotonic())

    def on_token(sample: zenoh.Sample) -> None:
        suffix = view.keys.suffix(str(sample.key_expr))
        if suffix is not None:
            view.on_liveliness(suffix, sample.kind == zenoh.SampleKind.PUT)

    sub = session.declare_subscriber(view.keys.everything, on_sample)
    tokens = session.liveliness().declare_subscriber(view.keys.alive_all, on_token, history=True)
    period_s = 1.0 / max(refresh_hz, 0.1)
    start = time.monotonic()
    try:
        while not stop.is_set():
            now = time.monotonic()
            if draw is not None:
                draw.update(view, now)
            else:
                frame = view.render(now)
                out.write(CLEAR + frame if ansi else f"---- {now - start:.1f} s ----\n{frame}")
                out.flush()
            if duration_s is not None and now - start >= duration_s:
                break
            wait = period_s if duration_s is None else min(period_s, max(0.0, start + duration_s - now))
            stop.wait(wait)
    finally:
        if draw is not None:
            draw.close()
        tokens.undeclare()
        sub.undeclare()
    return view
