"""Plot a recording to PNG in the style of the thesis' Article 2 Figs. 6-9 (stacked tracks vs rig time).

Tracks, top to bottom: WOB (raw grey, filtered, controller ``wob_sp_kg`` and ``WOB0``), ROP
(derived from the block position in grey, the controller's ``rop_m_h`` in blue), objective (MSE
on a twin axis), gradient(s) (``grad_*``; torque gradients on a twin axis), torque (raw,
``torque_filt_nm``, the controller's ``torque_avg_nm``, ``torque_limit_nm`` if published; boolean
controller flags shaded, ``*_active`` ones first), and RPM with ``RPM0``. Missing
fields leave a track empty with a "no data" note, never an error. matplotlib runs headless (Agg).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on rigs and CI

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gateway.telemetry.tables import MEAS, STATE_CONTROLLER, flatten_controller, iter_telemetry  # noqa: E402

logger = logging.getLogger(__name__)

#: Window of the block-position derivative used as "raw" ROP, s.
ROP_WINDOW_S = 1.0
#: Most boolean controller flags shaded on the torque track.
MAX_FLAGS = 3
FIGSIZE_IN = (10.0, 12.0)
DPI = 100


@dataclass
class Series:
    """Columns of one key as lists, NaN where a row lacks the field."""

    t: list[float] = field(default_factory=list)
    cols: dict[str, list[Any]] = field(default_factory=dict)

    def add(self, t: float, row: dict[str, Any]) -> None:
        n = len(self.t)
        self.t.append(t)
        for name, value in row.items():
            col = self.cols.get(name)
            if col is None:
                col = self.cols[name] = [None] * n
            col.append(value)
        for col in self.cols.values():
            if len(col) == n:
                col.append(None)

    def numeric(self, name: str) -> np.ndarray | None:
        """Float array of a column (bools as 0/1, non-numbers NaN), or None if never numeric."""
        col = self.cols.get(name)
        if col is None:
            return None
        arr = np.array([float(v) if isinstance(v, (int, float)) else np.nan for v in col], dtype=float)
        return None if np.all(np.isnan(arr)) else arr

    def flags(self) -> list[str]:
        """Boolean columns, constraint-like ones (``*_active``, ``*limit*``) first."""
        names = [n for n, col in self.cols.items() if any(isinstance(v, bool) for v in col)
                 and all(v is None or isinstance(v, bool) for v in col)]
        return sorted(names, key=lambda n: not (n.endswith("_active") or "limit" in n))


def load_series(path: str | os.PathLike[str]) -> tuple[Series, Series]:
    """(meas, controller) series of a recording."""
    meas, ctl = Series(), Series()
    for sample in iter_telemetry(path):
        if sample.suffix == MEAS:
            meas.add(sample.t, {k: v for k, v in sample.obj.items() if not isinstance(v, (dict, list))})
        elif sample.suffix == STATE_CONTROLLER:
            ctl.add(sample.t, flatten_controller(sample.obj))
    return meas, ctl


def block_rop_m_h(t_s: np.ndarray, block_pos_m: np.ndarray, window_s: float = ROP_WINDOW_S) -> np.ndarray:
    """ROP from the block position: displacement over ``window_s`` (downward positive), m/h."""
    rop = np.full(len(t_s), np.nan)
    if len(t_s) < 2:
        return rop
    j = np.searchsorted(t_s, t_s - window_s, side="left")
    dt = t_s - t_s[j]
    ok = dt > 0
    rop[ok] = (block_pos_m[ok] - block_pos_m[j[ok]]) / dt[ok] * 3600.0
    return rop


def _plot_or_note(ax: Any, drawn: bool, label: str) -> None:
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(loc="upper left", fontsize="small")
    else:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="grey")


def _line(ax: Any, t: np.ndarray, y: np.ndarray | None, label: str, **kw: Any) -> bool:
    if y is None or len(t) == 0:
        return False
    ax.plot(t, y, label=label, **kw)
    return True


def plot_recording(path: str | os.PathLike[str], png_path: str | os.PathLike[str]) -> int:
    """Render ``path`` to ``png_path``; return the number of measurement points plotted."""
    meas, ctl = load_series(path)
    mt = np.asarray(meas.t, dtype=float)
    ct = np.asarray(ctl.t, dtype=float)
    if len(ct) > 1 and np.any(np.diff(ct) < 0):
        order = np.argsort(ct, kind="stable")
        ct = ct[order]
        ctl.t = list(ct)
        ctl.cols = {k: [v[i] for i in order] for k, v in ctl.cols.items()}
    fig, axes = plt.subplots(6, 1, sharex=True, figsize=FIGSIZE_IN)
    try:
        ax = axes[0]
        drawn = _line(ax, mt, meas.numeric("wob_kg"), "WOB (raw)", color="0.7", lw=0.5)
        drawn |= _line(ax, mt, meas.numeric("wob_filt_kg"), "WOB (filtered)", color="tab:blue", lw=1)
        drawn |= _line(ax, ct, ctl.numeric("wob_sp_kg"), "WOB setpoint", color="tab:olive", lw=0.7, ls="--")
        drawn |= _line(ax, ct, ctl.numeric("wob0_kg"), "WOB0", color="tab:red", lw=1.5)
        _plot_or_note(ax, drawn, "WOB [kg]")

        ax = axes[1]
        pos = meas.numeric("block_pos_m")
        drawn = pos is not None and _line(ax, mt, block_rop_m_h(mt, pos), "ROP (block)", color="0.6", lw=0.7)
        drawn |= _line(ax, ct, ctl.numeric("rop_m_h"), "ROP (controller)", color="tab:blue", lw=1)
        _plot_or_note(ax, drawn, "ROP [m/h]")

        ax = axes[2]
        drawn = _line(ax, ct, ctl.numeric("objective"), "objective", color="tab:green", lw=1)
        mse = ctl.numeric("mse_mpa")
        if mse is not None:
            # MSE has its own scale (MPa); the objective may be MSE-based or ROP-based.
            twin = ax.twinx()
            twin.plot(ct, mse, color="tab:purple", lw=0.8, alpha=0.7)
            twin.set_ylabel("MSE [MPa]", color="tab:purple")
            drawn = True
        _plot_or_note(ax, drawn, "objective")

        ax = axes[3]
        drawn = False
        grads = sorted(c for c in ctl.cols if c.startswith("grad_"))
        for i, name in enumerate(g for g in grads if "torque" not in g):
            drawn |= _line(ax, ct, ctl.numeric(name), name[len("grad_"):], color=f"C{i}", lw=1)
        torque_grads = [g for g in grads if "torque" in g and ctl.numeric(g) is not None]
        if torque_grads:
            # The torque gradient (N·m/kg, Fig. 7) has its own scale.
            twin = ax.twinx()
            for name in torque_grads:
                twin.plot(ct, ctl.numeric(name), color="tab:brown", lw=0.8, alpha=0.8)
            twin.set_ylabel(", ".join(g[len("grad_"):] for g in torque_grads), color="tab:brown")
            drawn = True
        if drawn:
            ax.axhline(0.0, color="k", lw=0.5)
        _plot_or_note(ax, drawn, "gradient")

        ax = axes[4]
        drawn = _line(ax, mt, meas.numeric("torque_nm"), "torque", color="tab:orange", lw=0.6)
        drawn |= _line(ax, mt, meas.numeric("torque_filt_nm"), "torque (filtered)", color="tab:brown", lw=1)
        drawn |= _line(ax, ct, ctl.numeric("torque_avg_nm"), "torque avg (controller)", color="k", lw=1)
        limit = ctl.numeric("torque_limit_nm")
        drawn |= _line(ax, ct, limit, "torque limit", color="k", ls="--", lw=1)
        for i, name in enumerate(ctl.flags()[:MAX_FLAGS]):
            on = np.array([bool(v) for v in ctl.cols[name]])
            if on.any() and len(ct):
                ax.fill_between(ct, 0, 1, where=on, step="post", alpha=0.15, color=f"C{i + 5}",
                                transform=ax.get_xaxis_transform(), label=name)
                drawn = True
        _plot_or_note(ax, drawn, "torque [N·m]")

        ax = axes[5]
        drawn = _line(ax, mt, meas.numeric("rpm"), "RPM", color="tab:cyan", lw=0.7)
        drawn |= _line(ax, ct, ctl.numeric("rpm0"), "RPM0", color="tab:red", lw=1.5)
        _plot_or_note(ax, drawn, "RPM")
        ax.set_xlabel("rig time [s]")

        fig.suptitle(f"{os.path.basename(os.fspath(path))}: {len(mt)} meas, {len(ct)} controller states")
        fig.tight_layout()
        fig.savefig(png_path, dpi=DPI)
    finally:
        plt.close(fig)
    logger.info("plotted %d meas and %d controller states to %s", len(mt), len(ct), png_path)
    return len(mt)
