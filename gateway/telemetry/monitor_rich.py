"""The monitor for people: key figures with units and trends on top, coloured states (rich).

:func:`render` turns a :meth:`MonitorView.snapshot <gateway.telemetry.monitor.MonitorView.snapshot>`
into a rich renderable (pure: no clock, no I/O); :class:`RichScreen` redraws it in place with
``rich.live.Live``. rich is the ``monitor`` extra; ``telemetry monitor --plain`` needs nothing.
Layout, top to bottom: rig, rig time and liveliness; the gateway state (green ACTIVE, yellow
SAFE_STOP, red ESTOP/LINK_LOST) with its reasons and the controller phase; the key figures
(WOB, WOB0, ROP, torque with its limit, RPM, block position, depth) with units and a sparkline of
their last 30 s; then one line per key: rate, age, seq, gaps, bad payloads, STALE.
"""

from __future__ import annotations

from typing import Any, TextIO

from gateway.contract.errors import ConfigError

try:
    from rich.console import Console, Group
    from rich.live import Live
    from rich.table import Table
    from rich.text import Text
except ImportError:  # the [monitor] extra
    Console = None  # type: ignore[assignment,misc]

SPARKS = "▁▂▃▄▅▆▇█"
STATE_STYLES = {"ACTIVE": "bold white on green", "IDLE": "bold white on grey39", "SAFE_STOP": "bold black on yellow",
                "ESTOP": "bold white on red", "LINK_LOST": "bold white on red"}
#: (label, key suffix, field, unit, format, trend field)
FIGURES = (
    ("WOB", "meas", "wob_kg", "kg", "{:.1f}", "wob_kg"),
    ("WOB0", "state/controller", "wob0_kg", "kg", "{:.1f}", "wob0_kg"),
    ("ROP", "state/controller", "rop_m_h", "m/h", "{:.2f}", "rop_m_h"),
    ("Torque", "meas", "torque_nm", "N·m", "{:.2f}", "torque_nm"),
    ("RPM", "meas", "rpm", "rpm", "{:.0f}", "rpm"),
    ("Block", "meas", "block_pos_m", "m", "{:.4f}", "block_pos_m"),
    ("Depth", "state/controller", "depth_m", "m", "{:.4f}", None),
)


def require_rich() -> None:
    if Console is None:
        raise ConfigError("the monitor needs rich: install rigbus[monitor] (or use --plain)")


def sparkline(values: list[float], width: int = 30) -> str:
    """The last ``width`` values as block characters scaled between their min and max."""
    values = values[-width:]
    if not values:
        return ""
    lo, hi = min(values), max(values)
    if hi - lo < 1e-12:
        return SPARKS[3] * len(values)
    return "".join(SPARKS[min(len(SPARKS) - 1, int((v - lo) / (hi - lo) * len(SPARKS)))] for v in values)


def _num(value: Any) -> float | None:
    return None if isinstance(value, bool) or not isinstance(value, (int, float)) else float(value)


def render(snap: dict[str, Any]) -> Any:
    """The rich renderable of one snapshot."""
    require_rich()
    keys = snap["keys"]
    meas = keys.get("meas", {})
    m = meas.get("obj", {})
    gw = keys.get("state/gateway", {})
    ctl = keys.get("state/controller", {})
    head = Text()
    head.append(f"rig {snap['rig_id']}", style="bold")
    t = _num(m.get("t"))
    head.append(f"   rig time {t:.1f} s" if t is not None and not meas.get("stale") else "   rig time -")
    for name, alive in snap["alive"].items():
        style, word = ("green", "ALIVE") if alive else (("red", "GONE") if alive is False else ("grey50", "absent"))
        head.append(f"   {name} ")
        head.append(word, style=style)

    status = Text()
    status.append("gateway ")
    if gw and not gw.get("stale"):
        state = str(gw["obj"].get("state", "?"))
        status.append(f" {state} ", style=STATE_STYLES.get(state, "bold black on yellow"))
        reasons = gw["obj"].get("reasons") or []
        if reasons:
            status.append("  " + ", ".join(map(str, reasons)), style="yellow")
    else:
        status.append(" NO DATA " if not gw else " STALE ", style="bold white on grey39")
    status.append("    controller ")
    if ctl and not ctl.get("stale"):
        c = ctl["obj"]
        status.append(f" {str(c.get('phase', '?')).upper()} ", style="bold white on blue")
        if c.get("reason"):
            status.append(f"  {c['reason']}", style="grey62")
        flags = [f.removesuffix("_active") for f in ("predictive_active", "reactive_active", "apriori_active",
                                                     "rop_limit_active") if c.get(f)]
        if flags:
            status.append("  constraints: " + ", ".join(flags), style="bold magenta")
    else:
        status.append(" NO DATA " if not ctl else " STALE ", style="bold white on grey39")
    for flag in ("estop", "stall"):
        if m.get(flag) and not meas.get("stale"):
            status.append(f"  {flag.upper()}", style="bold red")

    figures = Table(box=None, expand=False, pad_edge=False, show_header=True, header_style="grey62")
    for col in ("", "value", "", "trend (30 s)"):
        figures.add_column(col, justify="right" if col == "value" else "left")
    for label, suffix, name, unit, fmt, trend in FIGURES:
        info = keys.get(suffix, {})
        value = _num(info.get("obj", {}).get(name))
        stale = not info or info.get("stale")
        text = "-" if value is None or stale else fmt.format(value)
        extra = ""
        if name == "torque_nm":
            limit = _num(ctl.get("obj", {}).get("torque_limit_nm")) if ctl else None
            extra = f" / {limit:.2f}" if limit is not None else ""
        points = snap["trends"].get(trend, [])[-30:] if trend else []
        spark = Text(sparkline(points), style="cyan")
        if points:
            spark.append(f"  {fmt.format(min(points))} … {fmt.format(max(points))}", style="grey50")
        figures.add_row(Text(label, style="bold"), Text(text + extra, style="grey50" if stale else "bold cyan"),
                        unit, spark)

    table = Table(box=None, show_header=True, header_style="grey62", pad_edge=False)
    for col in ("key", "rate Hz", "age s", "seq", "gaps (missed)", "bad", ""):
        table.add_column(col, justify="left" if col in ("key", "") else "right")
    order = [k for k in ("meas", "state/gateway", "state/controller") if k in keys]
    order += sorted(k for k in keys if k not in order)
    for suffix in order:
        k = keys[suffix]
        age = "-" if k["age_s"] is None else f"{k['age_s']:.2f}"
        gaps = Text(f"{k['gaps']} ({k['missed']})", style="yellow" if k["gaps"] else "")
        table.add_row(suffix, f"{k['rate_hz']:.1f}", age, str(k["last_seq"]), gaps,
                      Text(str(k["bad"]), style="red" if k["bad"] else ""),
                      Text("STALE", style="bold red") if k["stale"] else Text("ok", style="green"))
    if not keys:
        return Group(head, status, Text(f"no samples on rig/{snap['rig_id']}/** yet", style="bold yellow"))
    return Group(head, status, Text(""), figures, Text(""), table)


class RichScreen:
    """Redraws the monitor in place on ``out`` (``rich.live.Live``)."""

    def __init__(self, out: TextIO, width: int | None = None) -> None:
        require_rich()
        self.console = Console(file=out, width=width, force_terminal=None)
        self.live = Live(console=self.console, auto_refresh=False, transient=False)
        self.live.start()

    def update(self, view: Any, now_s: float) -> None:
        self.live.update(render(view.snapshot(now_s)), refresh=True)

    def close(self) -> None:
        self.live.stop()
