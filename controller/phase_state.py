"""Per-phase state of the drilling program: one small object per phase that needs memory.

:class:`~controller.program.DrillingProgram` makes a fresh object each time it enters a phase
(:func:`fresh_state`), so nothing a phase remembers can leak into a later visit of that phase or
into another phase; what several phases share (the off-bottom WOB level and depth datum found by
tagging, the ramped setpoints) stays on the program. Pure data, no behaviour beyond small helpers.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.program_types import Phase


@dataclass
class TareState:
    """TARE: lift off bottom (bounded), stand still, then the tare query and its retries."""

    #: No (further) tare is needed on this visit: only stand still before tagging.
    done: bool = False
    #: A tare query is out; its reply comes through ``DrillingProgram.on_tare_result``.
    pending: bool = False
    #: Rig time the pending query was asked for, s.
    sent_t_s: float = 0.0
    tries: int = 0
    #: Block position where lifting started, m (bounds the lift to ``tare_max_lift_m``).
    lift_start_pos_m: float | None = None
    #: Rig time since which the hoist and top drive stand still, s.
    still_since_s: float | None = None


@dataclass
class TagState:
    """TAG_BOTTOM: the off-bottom WOB level, averaged while standing still before the approach."""

    baseline_sum_kg: float = 0.0
    baseline_n: int = 0

    def add(self, wob_kg: float) -> None:
        self.baseline_sum_kg += wob_kg
        self.baseline_n += 1

    @property
    def baseline_kg(self) -> float:
        return self.baseline_sum_kg / self.baseline_n if self.baseline_n else 0.0


@dataclass
class PullOffState:
    """PULL_OFF: where the bit left bottom (the lift counts ``pull_off_clearance_m`` from there)."""

    off_bottom_pos_m: float | None = None


@dataclass
class StopRotationState:
    """STOP_ROTATION: since when the top drive reads stopped (confirmed after ``stopped_confirm_s``)."""

    still_since_s: float | None = None


@dataclass
class NoState:
    """Phases that remember nothing of their own."""


PhaseState = TareState | TagState | PullOffState | StopRotationState | NoState

_STATE_OF: dict[Phase, type[PhaseState]] = {
    Phase.TARE: TareState,
    Phase.TAG_BOTTOM: TagState,
    Phase.PULL_OFF: PullOffState,
    Phase.STOP_ROTATION: StopRotationState,
}


def fresh_state(phase: Phase) -> PhaseState:
    """A new, empty state object for a visit of ``phase``."""
    return _STATE_OF.get(phase, NoState)()
