"""What the web dashboard shows, as data: chart rows, latest maps, liveliness, ages (pure).

:class:`DashboardState` is fed decoded samples with the receiver's clocks passed in (``wall_s``
for the charts' time axis, ``mono_s`` for ages) and never reads a clock itself. The web server
(:mod:`~gateway.telemetry.web`) calls :meth:`DashboardState.frame` a few times a second and
sends the result to every browser as JSON.

Chart rows are one per ``meas`` sample (decimated to at most :data:`MAX_ROWS_PER_FRAME` per
frame), with the latest controller and gateway values joined on (as-of, by arrival), so every
strip chart has one time axis: the receive wall time (robust to gateway restarts and replays,
whose rig time starts again). Columns are :data:`ROW_COLUMNS`.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

#: Columns of a chart row, in order (``ts`` = receive wall time, s; ``t`` = rig time, s).
ROW_COLUMNS = ("ts", "t", "wob_kg", "wob_filt_kg", "wob0_kg", "wob_sp_kg", "rop_m_h", "rop_block_m_h",
               "torque_nm", "torque_filt_nm", "torque_limit_nm", "rpm", "rpm0", "rpm_sp", "block_pos_m",
               "hookload_kg")
#: Most chart rows sent per frame (a 10x bench publishes 500 meas/s; a browser needs far fewer).
MAX_ROWS_PER_FRAME = 25
#: A key silent for longer than this is shown as stale / "no data", s.
STALE_S = 2.0
#: Window of the block-position ROP, rig s.
ROP_WINDOW_S = 1.0
_CTL_COLUMNS = {"wob0_kg": "wob0_kg", "rop_m_h": "rop_m_h", "torque_limit_nm": "torque_limit_nm",
                "rpm0": "rpm0", "rpm_sp": "rpm_sp", "wob_sp_kg": "wob_sp_kg"}


def _num(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


@dataclass(slots=True)
class KeyInfo:
    """Latest payload of one key and when it came."""

    obj: dict[str, Any] = field(default_factory=dict)
    count: int = 0
    bad: int = 0
    last_mono_s: float | None = None
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=64))


class DashboardState:
    """Thread-safe: zenoh callbacks feed it, the server's loop reads frames from it."""

    def __init__(self, rig_id: str) -> None:
        self.rig_id = rig_id
        self.keys: dict[str, KeyInfo] = {}
        self.alive: dict[str, bool] = {}
        self._rows: list[list[float | None]] = []
        self._dropped_rows = 0
        self._ctl: dict[str, float | None] = {}
        self._pos: deque[tuple[float, float]] = deque()
        self._last_t: float | None = None
        self.restarts = 0  # rig time went backwards: a gateway restart or a new replay pass
        self._lock = threading.Lock()

    # --- feeding (zenoh threads) ----------------------------------------------------------
    def on_sample(self, suffix: str, obj: dict[str, Any] | None, wall_s: float, mono_s: float) -> None:
        """One sample of ``rig/<id>/<suffix>`` (``obj`` None: the payload was not readable)."""
        with self._lock:
            info = self.keys.setdefault(suffix, KeyInfo())
            if obj is None:
                info.bad += 1
                return
            info.obj, info.count, info.last_mono_s = obj, info.count + 1, mono_s
            info.arrivals.append(mono_s)
            if suffix == "meas":
                self._add_row(obj, wall_s)
            elif suffix == "state/controller":
                for column, name in _CTL_COLUMNS.items():
                    self._ctl[column] = _num(obj.get(name))
            elif suffix == "state/gateway" and self._ctl.get("wob_sp_kg") is None:
                self._ctl["wob_sp_gw"] = _num(obj.get("wob_setpoint_kg"))

    def on_liveliness(self, token: str, alive: bool) -> None:
        with self._lock:
            self.alive[token] = alive

    def _add_row(self, obj: dict[str, Any], wall_s: float) -> None:
        t = _num(obj.get("t"))
        pos = _num(obj.get("block_pos_m"))
        if t is not None and self._last_t is not None and t < self._last_t - 1.0:
            self.restarts += 1
            self._pos.clear()
        if t is not None:
            self._last_t = t
        rop_block = None
        if t is not None and pos is not None:
            self._pos.append((t, pos))
            while self._pos and self._pos[0][0] < t - ROP_WINDOW_S:
                self._pos.popleft()
            t0, p0 = self._pos[0]
            if t - t0 > 0.5 * ROP_WINDOW_S:
                rop_block = (pos - p0) / (t - t0) * 3600.0  # block_pos_m increases downward
        ctl = self._ctl
        sp = ctl.get("wob_sp_kg") if ctl.get("wob_sp_kg") is not None else ctl.get("wob_sp_gw")
        row = [wall_s, t, _num(obj.get("wob_kg")), _num(obj.get("wob_filt_kg")), ctl.get("wob0_kg"), sp,
               ctl.get("rop_m_h"), rop_block, _num(obj.get("torque_nm")), _num(obj.get("torque_filt_nm")),
               ctl.get("torque_limit_nm"), _num(obj.get("rpm")), ctl.get("rpm0"), ctl.get("rpm_sp"), pos,
               _num(obj.get("hookload_kg"))]
        self._rows.append(row)
        if len(self._rows) > 4 * MAX_ROWS_PER_FRAME:
            # Keep every other row: bounded memory between frames, evenly thinned.
            self._dropped_rows += len(self._rows) // 2
            self._rows = self._rows[1::2]

    # --- reading (server loop) ------------------------------------------------------------
    def frame(self, mono_s: float, wall_s: float) -> dict[str, Any]:
        """Everything new since the last frame, plus the latest state of every key (``now_s`` =
        ``wall_s``: the right edge of the browser's charts, on the server's clock)."""
        with self._lock:
            rows, self._rows = self._rows, []
            if len(rows) > MAX_ROWS_PER_FRAME:
                step = len(rows) / MAX_ROWS_PER_FRAME
                picked = [rows[int(i * step)] for i in range(MAX_ROWS_PER_FRAME - 1)]
                rows = [*picked, rows[-1]]  # always the newest: the reading must be current
            keys = {}
            for suffix, info in self.keys.items():
                age = None if info.last_mono_s is None else mono_s - info.last_mono_s
                window = [a for a in info.arrivals if a > mono_s - 2.0]
                keys[suffix] = {"latest": info.obj, "count": info.count, "bad": info.bad,
                                "age_s": age, "stale": age is None or age > STALE_S,
                                "rate_hz": len(window) / 2.0}
            return {"type": "frame", "rig_id": self.rig_id, "now_s": wall_s, "columns": list(ROW_COLUMNS), "rows": rows,
                    "keys": keys, "alive": dict(self.alive), "restarts": self.restarts}
