"""Excitation (dither) signals: the square wave of Article 1 Eq. (5) / Article 3 Eq. (8), the sine of Eq. (3.1).

Two square-wave forms exist. The thesis writes ``A*sgn(sin(2*pi*t/P))``, whose signum is 0 exactly
at the switching instants; Article 1 Eq. (5) and the reference implementation use half-open
intervals without zeros: ``+A`` for ``t mod P in [0, P/2)``, ``-A`` otherwise. The seekers use the
latter by default (identical except at isolated instants, and it never commands a zero-dither
sample); ``SquareWave(form="sgn_sin")`` gives the thesis' form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def reference_square(i: int, t0: int, period: int) -> int:
    """The reference procedure's ``sq(i, t0, P)``: +1 when ``(i - t0) mod P < P/2``, else -1 (integers, no zeros)."""
    return 1 if (i - t0) % period < period / 2 else -1


def sgn_sin_square(t_s: float, period_s: float) -> float:
    """The thesis' ``sgn(sin(2*pi*t/P))`` (Eq. 3.7 / Article 3 Eq. 8): 0 where the sine is exactly 0."""
    value = math.sin(2.0 * math.pi * t_s / period_s)
    if value == 0.0:
        return 0.0
    return math.copysign(1.0, value)


#: The two square-wave forms :class:`SquareWave` can produce.
SQUARE_FORMS = ("half_open", "sgn_sin")


@dataclass(frozen=True)
class SquareWave:
    """Square wave ``d(t, A, P)`` of Article 1 Eq. (5): ``+A`` on ``[nP, (n+1/2)P)``, ``-A`` on the rest.

    ``t_s`` is the time since the excitation's own origin. Phases are evaluated with a tolerance of
    ``PHASE_TOL`` periods so that ``t_s`` accumulated from float ``dt`` steps (0.02 s does not have
    an exact binary form) switches at the sample it nominally should.
    """

    amplitude: float
    period_s: float
    #: ``"half_open"`` (Article 1 Eq. 5, no zeros) or ``"sgn_sin"`` (Articles 2-3: 0 at the switching instants).
    form: str = "half_open"

    #: Tolerance on the phase, in periods, that absorbs rounding in accumulated time.
    PHASE_TOL = 1e-9

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError(f"square wave period must be > 0 s, but got {self.period_s!r}")
        if self.form not in SQUARE_FORMS:
            raise ValueError(f"square wave form must be one of {', '.join(SQUARE_FORMS)}, but got {self.form!r}")

    def sign(self, t_s: float) -> int:
        """+1 or -1 (or 0 at a switching instant of the ``sgn_sin`` form): the unit square wave at ``t_s``."""
        if self.form == "sgn_sin":
            raw = (t_s / self.period_s) % 1.0
            if min(raw, 1.0 - raw) < self.PHASE_TOL or abs(raw - 0.5) < self.PHASE_TOL:
                return 0
        phase = (t_s / self.period_s + self.PHASE_TOL) % 1.0
        return 1 if phase < 0.5 else -1

    def __call__(self, t_s: float) -> float:
        return self.amplitude * self.sign(t_s)


@dataclass(frozen=True)
class SineWave:
    """Sinusoidal dither ``A*sin(2*pi*t/P)`` of thesis Eq. (3.1), used by the classical ES baseline."""

    amplitude: float
    period_s: float

    def __post_init__(self) -> None:
        if not self.period_s > 0.0:
            raise ValueError(f"sine wave period must be > 0 s, but got {self.period_s!r}")

    def unit(self, t_s: float) -> float:
        """``sin(2*pi*t/P)`` without the amplitude (the demodulation signal)."""
        return math.sin(2.0 * math.pi * t_s / self.period_s)

    def __call__(self, t_s: float) -> float:
        return self.amplitude * self.unit(t_s)
