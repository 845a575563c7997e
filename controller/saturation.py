"""Bounded shaping functions used by the seekers: the sliding-mode saturation (Article 3 Eq. 12) and smoothstep."""

from __future__ import annotations

import math


def sat(x: float, width: float) -> float:
    """Saturation of Article 3 Eq. (12): ``x / width`` inside ``(-width, width)``, else ``sign(x)``.

    ``width`` is sigma (same unit as ``x``); at the edges the output is exactly +-1, which is how the
    reference implementation writes it (``sign(s) if |s| >= b else s / b``).
    """
    if not width > 0.0:
        raise ValueError(f"saturation width must be > 0, but got {width!r}")
    if abs(x) >= width:
        return math.copysign(1.0, x)
    return x / width


def smoothstep(x: float) -> float:
    """Cubic smoothstep ``3x^2 - 2x^3`` clamped to [0, 1] (the penalty shape of Article 3 Eq. 4)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)
