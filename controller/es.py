"""Public face of the extremum-seeking controllers: ``Sample``, ``Setpoint``, ``WobSeeker``, ``WobRpmSeeker``.

Other programs import only this module::

    from controller.es import Sample, WobRpmSeeker
    seeker = WobRpmSeeker.article3(wob0=8000, rpm0=60)
    setpoint = seeker.step(Sample(wob=..., rpm=..., torque=..., rop=...), dt=1.0)
    warm = WarmStart(WobSeeker.article2_lab(15.0), StepTestConfig.lab())  # step test, then ES

See :mod:`controller.wob_seeker` (Articles 1-2) and :mod:`controller.wob_rpm_seeker` (Article 3,
including the exact reference-procedure mapping) for the algorithms.
"""

from __future__ import annotations

from controller.classical import ClassicalEs
from controller.constraints import AprioriLimits, ReactiveReset
from controller.sample import Sample, SeekerState, Setpoint
from controller.seeker_parts import PRODUCT_PARTS, SeekerParts
from controller.warmstart import StepTestConfig, WarmStart
from controller.wob_rpm_seeker import WobRpmSeeker, WobRpmSeekerConfig
from controller.wob_seeker import WobSeeker, WobSeekerConfig

__all__ = [
    "PRODUCT_PARTS",
    "AprioriLimits",
    "ClassicalEs",
    "ReactiveReset",
    "Sample",
    "SeekerParts",
    "SeekerState",
    "Setpoint",
    "StepTestConfig",
    "WarmStart",
    "WobRpmSeeker",
    "WobRpmSeekerConfig",
    "WobSeeker",
    "WobSeekerConfig",
]
