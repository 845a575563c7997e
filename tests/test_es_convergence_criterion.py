"""The time-to-95 % criterion of benchmarks/es_convergence.py (docs/controller_algorithms.md)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "es_convergence.py"
_spec = importlib.util.spec_from_file_location("es_convergence", _PATH)
assert _spec is not None and _spec.loader is not None
es_convergence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(es_convergence)
t95_of = es_convergence.t95_of


def test_dwell_needs_the_dwell_steps_in_a_row_and_to_end_needs_the_rest_of_the_run() -> None:
    trace = [False, True, False, True, True, True, False, True, True]
    dwell, to_end = t95_of(trace, 3, 2.0)
    assert dwell == 6.0  # steps 3-5: the first three in a row (a one-step touch at 1 does not count)
    assert to_end == 14.0  # steps 7-8: within until the end


def test_dwell_shorter_than_the_run_end_counts_the_remaining_steps() -> None:
    assert t95_of([False, False, True, True], 10, 1.0) == (2.0, 2.0)  # the block ended: in to the end
    dwell, to_end = t95_of([False, False], 3, 1.0)
    assert math.isnan(dwell) and math.isnan(to_end)
