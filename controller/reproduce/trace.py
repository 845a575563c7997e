"""A recorded run: named columns sampled once per row, written as CSV and plotted in the thesis' track style."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Trace:
    """Rows of floats under fixed column names (the first column is ``time`` in s, from 0)."""

    columns: tuple[str, ...]
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def append(self, values: Sequence[float]) -> None:
        """Add one row; its length must match the columns."""
        if len(values) != len(self.columns):
            raise ValueError(f"trace row must have {len(self.columns)} values ({self.columns}), but got {len(values)}")
        self.rows.append(tuple(float(v) for v in values))

    def __len__(self) -> int:
        return len(self.rows)

    def column(self, name: str) -> np.ndarray:
        """One column as an array."""
        try:
            k = self.columns.index(name)
        except ValueError as e:
            raise KeyError(f"trace has no column {name!r}; columns are {self.columns}") from e
        return np.fromiter((r[k] for r in self.rows), dtype=float, count=len(self.rows))

    def write_csv(self, path: Path) -> Path:
        """Write a header line and one line per row (``repr``-exact floats); returns ``path``."""
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            for row in self.rows:
                writer.writerow(_fmt(v) for v in row)
        return path

    @classmethod
    def read_csv(cls, path: Path) -> Trace:
        """Read a CSV written by :meth:`write_csv`."""
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = tuple(next(reader))
            trace = cls(header)
            for line in reader:
                trace.append([float(v) for v in line])
        return trace


def _fmt(v: float) -> str:
    if math.isfinite(v) and v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


@dataclass(frozen=True)
class Track:
    """One subplot: columns drawn on a shared y axis, optional horizontal reference lines."""

    ylabel: str
    columns: tuple[str, ...]
    hlines: tuple[float, ...] = ()
    styles: tuple[str, ...] = ()
    #: Scale the y axis on samples from this time on (keeps a start-up transient from flattening the track), s.
    ylim_from_s: float | None = None


def plot_tracks(trace: Trace, tracks: Iterable[Track], path: Path, title: str) -> Path:
    """Stacked time tracks like the thesis figures (Agg backend, PNG); returns ``path``."""
    from gateway.contract.extras import import_extra

    matplotlib = import_extra("matplotlib", "plot")  # the [plot] extra; --no-plot runs without it
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tracks = list(tracks)
    t = trace.column("time")
    fig, axes = plt.subplots(len(tracks), 1, sharex=True, figsize=(8.0, 1.7 * len(tracks) + 0.8))
    axes = np.atleast_1d(axes)
    for ax, track in zip(axes, tracks, strict=True):
        for k, name in enumerate(track.columns):
            style = track.styles[k] if k < len(track.styles) else "-"
            ax.plot(t, trace.column(name), style, lw=0.8, label=name)
        for y in track.hlines:
            ax.axhline(y, ls=":", color="k", lw=0.8)
        if track.ylim_from_s is not None:
            sel = t >= track.ylim_from_s
            values = np.concatenate([trace.column(name)[sel] for name in track.columns] + [np.asarray(track.hlines)])
            values = values[np.isfinite(values)]
            if values.size:
                lo, hi = float(values.min()), float(values.max())
                pad = 0.05 * (hi - lo) or 1.0
                ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(track.ylabel)
        ax.grid(True, lw=0.3)
        if len(track.columns) > 1:
            ax.legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@dataclass(frozen=True)
class Figure:
    """A number the thesis reports beside the same number measured on this run."""

    label: str
    thesis: str
    run: float
    unit: str = ""


def format_figures(title: str, figures: Iterable[Figure]) -> str:
    """A "thesis vs run" table as text."""
    lines = [title, f"  {'quantity':<46} {'thesis':>16} {'run':>12}"]
    for f in figures:
        if not math.isfinite(f.run):
            run = "n/a"  # the (shortened) run does not reach this point
        else:
            run = f"{f.run:,.4g}" if abs(f.run) < 1e4 else f"{f.run:,.0f}"
        lines.append(f"  {f.label:<46} {f.thesis:>16} {run:>10} {f.unit}")
    return "\n".join(lines)


def mean_between(trace: Trace, name: str, t0_s: float, t1_s: float) -> float:
    """Mean of a column over ``t0_s <= time < t1_s``; NaN when the run has no samples there (shortened runs)."""
    t = trace.column("time")
    sel = (t >= t0_s) & (t < t1_s)
    if not sel.any():
        return float("nan")
    return float(trace.column(name)[sel].mean())


def value_at(trace: Trace, name: str, t_s: float) -> float:
    """The column's value at the last row with ``time <= t_s``; NaN if the run ends before ``t_s`` or it is NaN."""
    t = trace.column("time")
    if not len(t) or not t_s <= t[-1] + 1.0:
        return float("nan")
    k = int(np.searchsorted(t, t_s, side="right")) - 1
    return float(trace.column(name)[max(k, 0)])
