"""The reproduction trace: strict rows, exact CSV round trip, thesis-vs-run formatting, window helpers, PNG."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from controller.reproduce.trace import Figure, Trace, Track, format_figures, mean_between, plot_tracks, value_at


def _trace() -> Trace:
    tr = Trace(("time", "a", "b"))
    for k in range(10):
        tr.append((k, 0.1 * k, 1.0 / 3.0 + k))
    return tr


def test_row_length_is_checked() -> None:
    with pytest.raises(ValueError, match="3 values"):
        _trace().append((1.0, 2.0))


def test_unknown_column_names_the_columns() -> None:
    with pytest.raises(KeyError, match="no column 'c'"):
        _trace().column("c")


def test_csv_round_trip_is_exact(tmp_path: Path) -> None:
    tr = _trace()
    tr.append((10, math.nan, -1e300))
    back = Trace.read_csv(tr.write_csv(tmp_path / "sub" / "t.csv"))
    assert back.columns == tr.columns
    assert back.rows[:10] == tr.rows[:10]
    assert math.isnan(back.rows[10][1]) and back.rows[10][2] == -1e300
    assert (tmp_path / "sub" / "t.csv").read_text().splitlines()[1] == "0,0,0.3333333333333333"


def test_window_helpers() -> None:
    tr = _trace()
    assert mean_between(tr, "a", 2, 5) == pytest.approx(0.3)  # rows 2, 3, 4
    assert math.isnan(mean_between(tr, "a", 50, 60))
    assert value_at(tr, "a", 4.5) == pytest.approx(0.4)
    assert math.isnan(value_at(tr, "a", 100.0))


def test_format_figures_marks_missing_values() -> None:
    text = format_figures("T", [Figure("x", "1", 1.23456, "kg"), Figure("y", "2", math.nan, "s")])
    lines = text.splitlines()
    assert lines[0] == "T" and "1.235 kg" in lines[2] and "n/a s" in lines[3]


def test_plot_writes_a_png(tmp_path: Path) -> None:
    path = plot_tracks(_trace(), [Track("a", ("a",), hlines=(0.5,), ylim_from_s=2), Track("b", ("a", "b"))],
                       tmp_path / "p.png", "title")  # fmt: skip
    assert path.read_bytes()[:4] == b"\x89PNG"
