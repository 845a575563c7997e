"""Sequence-gap accounting: exact per key and per publisher, restarts and duplicates apart."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from gateway.telemetry.sequence import RESTART_SEQ_MAX, SeqEvent, SequenceTracker


def test_in_order_stream_has_no_gaps() -> None:
    tr = SequenceTracker()
    events = [tr.observe("meas", "A", s)[0] for s in range(100, 200)]
    assert events[0] is SeqEvent.FIRST and set(events[1:]) == {SeqEvent.IN_ORDER}
    st_ = tr.keys["meas"]
    assert (st_.samples, st_.gaps, st_.missed, st_.restarts, st_.duplicates) == (100, 0, 0, 0, 0)
    assert st_.last_seq == 199


def test_gap_counts_the_missing_samples() -> None:
    tr = SequenceTracker()
    for s in (0, 1, 2, 5, 6, 10):
        tr.observe("meas", "A", s)
    assert tr.keys["meas"].gaps == 2
    assert tr.keys["meas"].missed == 2 + 3
    assert tr.total_missed == 5


def test_keys_and_publishers_are_separate_streams() -> None:
    tr = SequenceTracker()
    for s in range(10):
        tr.observe("meas", "A", s)
        tr.observe("state/gateway", "A", 1000 + s)
    assert tr.total_gaps == 0
    assert tr.observe("meas", "B", 500) == (SeqEvent.RESTART, 0)  # a new process (new zid) on the key
    assert tr.observe("meas", "B", 501) == (SeqEvent.IN_ORDER, 0)
    assert tr.observe("meas", "A", 10) == (SeqEvent.IN_ORDER, 0)
    assert tr.keys["meas"].publishers == 2 and tr.total_gaps == 0


def test_seq_drop_to_a_small_number_is_a_restart() -> None:
    tr = SequenceTracker()
    for s in range(50):
        tr.observe("meas", "A", s)
    assert tr.observe("meas", "A", 0) == (SeqEvent.RESTART, 0)
    assert tr.observe("meas", "A", 1) == (SeqEvent.IN_ORDER, 0)
    assert tr.keys["meas"].restarts == 1 and tr.keys["meas"].gaps == 0


def test_old_sample_is_a_duplicate_and_does_not_cause_a_gap() -> None:
    tr = SequenceTracker()
    for s in range(100):
        tr.observe("meas", "A", s)
    assert tr.observe("meas", "A", 97) == (SeqEvent.DUPLICATE, 0)
    assert tr.observe("meas", "A", 100) == (SeqEvent.IN_ORDER, 0)
    assert tr.keys["meas"].duplicates == 1 and tr.keys["meas"].gaps == 0


def test_restart_threshold_is_a_tunable() -> None:
    tr = SequenceTracker(restart_seq_max=0)
    for s in range(100, 105):
        tr.observe("k", "A", s)
    assert tr.observe("k", "A", RESTART_SEQ_MAX)[0] is SeqEvent.DUPLICATE
    assert tr.observe("k", "A", 0)[0] is SeqEvent.RESTART


def test_samples_without_seq_are_counted_apart() -> None:
    tr = SequenceTracker()
    tr.observe_without_seq("meas")
    tr.observe("meas", "A", 3)
    assert tr.keys["meas"].no_seq == 1 and tr.keys["meas"].samples == 2 and tr.total_gaps == 0


@given(st.lists(st.integers(min_value=1, max_value=5), min_size=1, max_size=200), st.integers(0, 10**6))
def test_missed_equals_the_holes_in_an_increasing_stream(steps: list[int], start: int) -> None:
    tr = SequenceTracker()
    seq = start + RESTART_SEQ_MAX + 1
    tr.observe("meas", "A", seq)
    for step in steps:
        seq += step
        tr.observe("meas", "A", seq)
    assert tr.keys["meas"].missed == sum(steps) - len(steps)
    assert tr.keys["meas"].gaps == sum(1 for s in steps if s > 1)
