"""Value objects of the seekers: measurement :class:`Sample`, :class:`Setpoint`, telemetry :class:`SeekerState`."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from gateway.contract.errors import MeasurementError


@dataclass(frozen=True)
class Sample:
    """One measurement: ``wob`` kg, ``rpm`` rev/min, ``torque`` N*m, ``rop`` m/h (lab 3 cm/min = 1.8 m/h).

    Non-finite values are rejected at construction with :class:`gateway.contract.errors.MeasurementError`
    (a :class:`~gateway.contract.errors.PayloadError`), so a seeker never integrates NaN into its windows.
    """

    wob: float
    rpm: float
    torque: float
    rop: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise MeasurementError(f'Expected sample field "{f.name}" to be a finite number, but got {value!r}.')


@dataclass(frozen=True)
class Setpoint:
    """Seeker output: ``wob`` kg and ``rpm`` rev/min to command (base + excitation), and the bases ``wob0``/``rpm0``."""

    wob: float
    rpm: float
    wob0: float
    rpm0: float


@dataclass(frozen=True)
class SeekerState:
    """Telemetry snapshot after a seeker call (gradients in objective units per kg / per rpm).

    ``g_rpm`` is 0 for the single-variable seeker. ``adapt_wob`` / ``adapt_rpm`` are the base
    changes applied this step (kg, rpm; positive = increase), ``penalty_kg`` the reactive lambda.
    """

    steps: int = 0
    objective: float = math.nan
    g_wob: float = 0.0
    g_rpm: float = 0.0
    g_torque: float = 0.0
    t_avg: float = math.nan
    adapt_wob: float = 0.0
    adapt_rpm: float = 0.0
    penalty_kg: float = 0.0
    psi_nm: float = 0.0
    excitation_wob: float = 0.0
    excitation_rpm: float = 0.0
    adapting: bool = False
    predictive_active: bool = False
    reactive_active: bool = False
    rop_limit_active: bool = False
    apriori_active: bool = False
    rejected_samples: int = 0
