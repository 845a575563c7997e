"""Checks both seekers share: positive config values and the time step they are driven at."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

from gateway.contract.errors import ConfigError

logger = logging.getLogger(__name__)


def require_positive(owner: str, config: object, names: Iterable[str]) -> None:
    """Raise :class:`ConfigError` unless every field ``names`` of ``config`` is finite and > 0."""
    for name in names:
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f'Expected {owner} "{name}" to be a finite value > 0, but got {value!r}.')


def require_window_periods(owner: str, n: object) -> None:
    """Raise :class:`ConfigError` unless ``n`` (the least-squares window in periods) is an integer >= 1."""
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not float(n).is_integer() or n < 1:
        raise ConfigError(f'Expected {owner} "window_periods" to be an integer >= 1, but got {n!r}.')


def require_choice(owner: str, name: str, value: object, choices: tuple[str, ...]) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f'Expected {owner} "{name}" to be one of {", ".join(choices)}, but got {value!r}.')


#: Fewest samples a least-squares window may hold (one excitation period must show both levels).
MIN_WINDOW_SAMPLES = 4


def window_samples(what: str, period_s: float, dt_s: float) -> int:
    """Samples in one ``period_s`` at ``dt_s``; :class:`ConfigError` below :data:`MIN_WINDOW_SAMPLES`."""
    n = int(round(period_s / dt_s))
    if n < MIN_WINDOW_SAMPLES:
        raise ConfigError(f"{what} {period_s} s is shorter than {MIN_WINDOW_SAMPLES} samples of {dt_s} s")
    return n


class DtMonitor:
    """Validates each step's ``dt`` and warns once when it is far from the tuned ``dt_s``.

    The least-squares window is ``P/dt_s`` samples long whatever ``dt`` is, so a seeker driven at
    another rate still works in seconds but looks at a shorter or longer time span: worth a warning.
    """

    #: Relative deviation of ``dt`` from ``dt_s`` above which a warning is logged (once).
    DT_WARN_RTOL = 0.05

    def __init__(self, nominal_dt_s: float, window_samples: int) -> None:
        self.nominal_dt_s = nominal_dt_s
        self.window_samples = window_samples
        self.warned = False

    def check(self, dt: float) -> None:
        """Raise :class:`ConfigError` for a non-finite or non-positive ``dt``; warn once if off-nominal."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"Expected seeker dt to be a finite value > 0 s, but got {dt!r}.")
        if not self.warned and abs(dt - self.nominal_dt_s) > self.DT_WARN_RTOL * self.nominal_dt_s:
            self.warned = True
            logger.warning(
                "seeker driven at dt=%.4g s but tuned for dt_s=%.4g s; window stays %d samples",
                dt, self.nominal_dt_s, self.window_samples,
            )
