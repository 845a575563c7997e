"""Adaptation-gain schedule for ES after a warm start: Kesten's rule on the base's window moves.

Far from the optimum the least-squares gradient keeps its sign window after window and ES should
move at its full rate; at the optimum the noisy gradient flips sign and the full rate only makes
the base wander (on Article 3's flat MSE optimum by more than the 95 % band). Kesten's rule for
stochastic approximation: per base (WOB, RPM), compare the net move over each window with the
previous window's; a reversal multiplies the gain by ``shrink``; ``recover_after`` repeats in a
row divide it by ``shrink`` (ES still travelling), within ``[min_scale, 1]`` of the configured
gain. At the optimum reversals are as likely as repeats, so the gain sinks to ``min_scale``.
Pure: counts steps.

The gains live in the seeker's frozen config; :func:`apply` replaces the config with one whose
gain fields are scaled (the seekers read them every step).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

#: Gain fields of the seekers' configs, per base.
_GAIN_FIELDS = {"wob": ("gain_wob_kg_s", "gain"), "rpm": ("gain_rpm_s",)}


@dataclass(frozen=True)
class KestenConfig:
    shrink: float = 0.7
    min_scale: float = 0.25
    #: This many repeats in a row (moves in the same direction) divide the gain by ``shrink``
    #: again: far from the optimum a noisy reversal must not slow ES for good.
    recover_after: int = 2
    #: Scale ES starts at after the test (it starts near the fitted optimum; travel restores 1).
    initial_scale: float = 0.5


class KestenGains:
    """``update(seeker)`` once per step after the warm start; rescales the seeker's gains per window."""

    def __init__(self, seeker: Any, window_steps: int, config: KestenConfig | None = None) -> None:
        self.config = config or KestenConfig()
        self._window = max(1, int(window_steps))
        self._base = {name: gain_of(seeker.config, name) for name in _GAIN_FIELDS}
        start = min(1.0, max(self.config.min_scale, self.config.initial_scale))
        self.scale = {name: start for name in _GAIN_FIELDS if self._base[name] is not None}
        self._start = _bases(seeker)
        self._last_move: dict[str, float] = {}
        self._same: dict[str, int] = {}
        self._n = 0
        apply(seeker, {name: self._base[name] * s for name, s in self.scale.items()})  # type: ignore[operator]

    def update(self, seeker: Any) -> None:
        self._n += 1
        if self._n % self._window:
            return
        now = _bases(seeker)
        c = self.config
        for name in self.scale:
            move = now[name] - self._start[name]
            last = self._last_move.get(name)
            if last is not None and move * last < 0.0:
                self.scale[name] = max(c.min_scale, self.scale[name] * c.shrink)
                self._same[name] = 0
            elif last is not None and move * last > 0.0:
                self._same[name] = self._same.get(name, 0) + 1
                if self._same[name] >= c.recover_after:  # still travelling: back toward full gain
                    self.scale[name] = min(1.0, self.scale[name] / c.shrink)
                    self._same[name] = 0
            if move != 0.0:
                self._last_move[name] = move
        self._start = now
        apply(seeker, {name: self._base[name] * s for name, s in self.scale.items()})  # type: ignore[operator]


def apply(seeker: Any, gains: dict[str, float]) -> None:
    """Replace the seeker's config by one with these gains (``wob``/``rpm`` keys)."""
    changes = {}
    for name, value in gains.items():
        field = next(f for f in _GAIN_FIELDS[name] if hasattr(seeker.config, f))
        changes[field] = value
    seeker.config = replace(seeker.config, **changes)


def gain_of(config: Any, name: str) -> float | None:
    """The configured gain of base ``name`` (``wob``/``rpm``), None if the seeker has none."""
    for f in _GAIN_FIELDS[name]:
        if hasattr(config, f):
            return float(getattr(config, f))
    return None


def _bases(seeker: Any) -> dict[str, float]:
    return {"wob": float(seeker.wob0), "rpm": float(getattr(seeker, "rpm0", 0.0))}
