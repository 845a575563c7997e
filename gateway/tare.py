"""When a tare may re-zero the load cell: a tare can never hide more than ``max_tare_drift_kg`` of WOB.

The gateway's WOB is ``hook load - tare``; the true WOB is ``hook load - loadcell.tare_kg`` (the
configured frame weight: guide frame and top drive). An attacker (or a confused controller) that
lowers the bit in small steps and asks for a tare each time would move the zero with the bit and
blind every WOB check. :class:`TareGuard` refuses such a tare: it is accepted only when

* the LOADCELL and HOIST_STATUS frames are fresh and the load cell does not report ``overload``;
* the filtered hook load **and** the mean raw hook load of the last ``WINDOW_S`` are within
  ``max_tare_drift_kg`` of the configured frame weight (the bit hangs free);
* the filtered WOB with the current tare is not "on bottom";
* the hoist is stopped (``|HOIST_STATUS.velocity|`` below ``STOPPED_M_S``);
* the gateway did not command the hoist down for ``settle_s`` (3 filter time constants: the
  filtered value has caught up with a landing bit) and no lowering command is in force.

Whatever is accepted, the new tare is clamped to ``tare_kg +- max_tare_drift_kg``, so the bound
holds by construction. Pure: rig times are passed in; no clock, no I/O.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from enum import StrEnum

from gateway.config import LoadcellConfig
from gateway.contract.reports import TareReply

logger = logging.getLogger(__name__)


class TareRefusal(StrEnum):
    """Why a tare was refused (counter names in ``state/gateway`` ``counters.tare_refused``)."""

    NO_LOADCELL = "no_loadcell"
    NO_HOIST_STATUS = "no_hoist_status"
    OVERLOAD = "overload"
    HOOKLOAD_BAND = "hookload_band"
    ON_BOTTOM = "on_bottom"
    HOIST_MOVING = "hoist_moving"
    LOWERING = "lowering"


@dataclass(frozen=True, slots=True)
class TareInputs:
    """What the guard looks at when a tare is asked for (rig seconds, kg, m/s)."""

    now_s: float
    loadcell_fresh: bool
    hoist_status_fresh: bool
    overload: bool
    filtered_hookload_kg: float | None
    filtered_wob_kg: float
    hoist_velocity_m_s: float
    lowering_commanded: bool  # the hoist command in force lowers (WOB mode, or velocity > 0)
    tare_kg: float  # the tare in use


@dataclass(frozen=True, slots=True)
class TareDecision:
    """What a tare request leads to: the reply, and (accepted) the new tare and filtered WOB."""

    reply: TareReply
    new_tare_kg: float | None = None  # None: refused, keep the tare
    wob_filter_kg: float | None = None  # the filtered WOB re-expressed with the new tare


class TareGuard:
    """Remembers the raw hook load and the last lowering; judges tare requests."""

    #: Raw hook-load samples averaged for the "raw" band check, rig s (25 samples at 50 Hz: the
    #: simulated load cell's 3 kg noise averages to 0.6 kg, well inside a 3 kg band).
    WINDOW_S = 0.5
    #: |block velocity| below this counts as stopped, m/s.
    STOPPED_M_S = 2e-4

    def __init__(self, cfg: LoadcellConfig) -> None:
        self.cfg = cfg
        self.settle_s = 3.0 * cfg.wob_filter_tau_s
        self._raw: deque[tuple[float, float]] = deque()
        self._last_lowering_s: float | None = None

    def on_sample(self, now_s: float, hookload_kg: float) -> None:
        """One raw hook-load reading (once per cycle)."""
        self._raw.append((now_s, hookload_kg))
        while self._raw and (self._raw[0][0] < now_s - self.WINDOW_S or self._raw[0][0] > now_s):
            self._raw.popleft()  # old, or from before a rig restart (time went back)

    def on_lowering(self, now_s: float | None) -> None:
        """The gateway commanded the hoist down at ``now_s``."""
        if now_s is not None:
            self._last_lowering_s = now_s

    def forget(self) -> None:
        """A rig restart or link outage: old samples say nothing about the rig now."""
        self._raw.clear()
        self._last_lowering_s = None

    def raw_mean_kg(self) -> float | None:
        return sum(v for _, v in self._raw) / len(self._raw) if self._raw else None

    def judge(self, inp: TareInputs) -> tuple[TareRefusal | None, str]:
        """``(None, "")`` if a tare may be taken now, else the refusal and a message naming it."""
        cfg = self.cfg
        band = cfg.max_tare_drift_kg
        if not inp.loadcell_fresh or inp.filtered_hookload_kg is None:
            return TareRefusal.NO_LOADCELL, "no fresh LOADCELL frame"
        if not inp.hoist_status_fresh:
            return TareRefusal.NO_HOIST_STATUS, "no fresh HOIST_STATUS frame: cannot tell whether the hoist is stopped"
        if inp.overload:
            return TareRefusal.OVERLOAD, "the load cell reports overload"
        if inp.filtered_wob_kg > cfg.on_bottom_kg:
            return TareRefusal.ON_BOTTOM, (f"on bottom (filtered WOB {inp.filtered_wob_kg:.2f} kg): "
                                           "lift off before taring")
        raw = self.raw_mean_kg()
        for what, value in (("filtered", inp.filtered_hookload_kg), (f"raw ({self.WINDOW_S:g} s mean)", raw)):
            if value is None or abs(value - cfg.tare_kg) > band:
                shown = "none" if value is None else f"{value:.2f} kg"
                return TareRefusal.HOOKLOAD_BAND, (
                    f"{what} hook load {shown} is not within loadcell.max_tare_drift_kg ({band:g} kg) of the frame "
                    f"weight loadcell.tare_kg ({cfg.tare_kg:g} kg): the bit is not hanging free")
        if abs(inp.hoist_velocity_m_s) > self.STOPPED_M_S:
            return TareRefusal.HOIST_MOVING, f"the hoist is moving ({inp.hoist_velocity_m_s * 1000:.2f} mm/s)"
        if inp.lowering_commanded:
            return TareRefusal.LOWERING, "the hoist command in force lowers the bit"
        last = self._last_lowering_s
        if last is not None and inp.now_s - last < self.settle_s:
            return TareRefusal.LOWERING, (
                f"the bit was lowered {inp.now_s - last:.2f} s ago (wait {self.settle_s:g} s standing still)")
        return None, ""

    def clamp(self, tare_kg: float) -> float:
        """The tare bounded to ``tare_kg +- max_tare_drift_kg`` of the configured frame weight."""
        lo, hi = self.cfg.tare_kg - self.cfg.max_tare_drift_kg, self.cfg.tare_kg + self.cfg.max_tare_drift_kg
        return min(hi, max(lo, tare_kg))

    def decide(self, inp: TareInputs) -> TareDecision:
        """Judge a request; an accepted tare is the clamped filtered hook load (see the module doc)."""
        refusal, message = self.judge(inp)
        if refusal is not None or inp.filtered_hookload_kg is None:
            reason = str(refusal or TareRefusal.NO_LOADCELL)
            return TareDecision(TareReply(ok=False, tare_kg=inp.tare_kg, reason=reason, error=f"{reason}: {message}"))
        # Tare on the filtered hook load, not one raw sample: the load cell's noise (3 kg on the
        # simulated rig) would otherwise become a WOB offset that outlives the tare (and can keep a
        # safe stop lifting until max_liftoff_s because the filtered WOB never drops below threshold).
        new = self.clamp(inp.filtered_hookload_kg)
        return TareDecision(
            TareReply(ok=True, tare_kg=new, previous_tare_kg=inp.tare_kg, t=inp.now_s),
            new_tare_kg=new,
            wob_filter_kg=inp.filtered_wob_kg - (new - inp.tare_kg),
        )
